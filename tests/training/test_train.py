"""The training loop: run folder contents, exact resume, Ctrl-C, and clear errors."""

import dataclasses
import logging
import signal
import sys
from pathlib import Path

import numpy as np
import pytest

from xaer.commands.train import build_parser, main
from xaer.training import checkpoints, runs
from xaer.training.builders import TrainError
from xaer.training.config import (
    FIELD_HELP,
    REPLAY_KEYS,
    ConfigError,
    TrainConfig,
    config_keys,
    key_help,
    learning_budget_error,
    resolve,
)
from xaer.training.loop import denormals_flushed
from xaer.training.train import resume, train

SMALL = {"hidden_sizes": [32, 32]}


def cartpole(**fields):
    values = {"env_id": "CartPole-v1", "algo": "dqn", "replay": "per", "total_steps": 1200,
              "num_envs": 4, "buffer_size": 1024, "learning_starts": 128, "batch_size": 32,
              "train_every": 16, "log_interval": 200, "checkpoint_interval": 400,
              "tensorboard": False, "progress": False, "threads": 1,
              "agent": {**SMALL, "target_update_interval": 100, "epsilon_decay_steps": 500}}
    values.update(fields)
    return TrainConfig.from_dict(values)


def griddrive(**fields):
    values = {"env_id": "xaer/GridDrive-Hard-v0", "algo": "dqn", "replay": "how+why",
              "total_steps": 1536, "num_envs": 32, "buffer_size": 1024, "learning_starts": 256,
              "batch_size": 64, "train_every": 64, "log_interval": 256,
              "checkpoint_interval": 512, "tensorboard": False, "progress": False, "threads": 1,
              "agent": {**SMALL, "distributional": False}}
    values.update(fields)
    return TrainConfig.from_dict(values)


def test_run_folder(tmp_path):
    run_dir = train(cartpole(), tmp_path / "run")
    config = runs.read_config(run_dir)
    assert (config.algo, config.replay_options.scheme, config.variant) == ("dqn", "per", "baseline")
    assert config.replay_options.xi == 1.0
    assert config.agent["hidden_sizes"] == [32, 32] and config.agent["gamma"] == 0.99
    status = runs.read_status(run_dir)
    assert (status.steps_done, status.total_steps, status.complete) == (1200, 1200, True)
    assert [entry["from_step"] for entry in status.provenance] == [0]
    header = (run_dir / runs.EPISODES).read_text().splitlines()[0]
    assert header == "step,return,length"
    ep = runs.read_episodes(run_dir)
    assert len(ep.steps) > 10
    assert np.all(ep.steps % 4 == 0) and np.all(np.diff(ep.steps) >= 0)
    assert np.array_equal(ep.returns, ep.lengths)  # CartPole pays 1 per step
    # every finished episode's steps were counted once: 4 envs, each at most 1200/4 steps
    assert ep.lengths.sum() <= 1200
    cl = runs.read_clusters(run_dir)
    assert cl.steps.tolist() == [200, 400, 600, 800, 1000, 1200]
    assert set(cl.clusters.tolist()) == {"all"}
    # stored once per rollout fragment of train_every = 16 env steps (4 vector steps)
    assert cl.sizes.tolist() == [192, 400, 592, 800, 992, 1024]
    assert checkpoints.has_checkpoint(run_dir)
    header = (run_dir / runs.METRICS).read_text().splitlines()[0]
    assert tuple(header.split(",")) == runs.METRIC_COLUMNS
    m = runs.read_metrics(run_dir)
    assert m["step"].tolist() == [200, 400, 600, 800, 1000, 1200]
    assert m["buffer_fill"].tolist() == [s / 1024 for s in cl.sizes.tolist()]
    assert m["clusters"].tolist() == [1] * 6 and np.all(m["steps_per_second"] > 0)
    # gradient steps from learning_starts = 128 on: one per train_every = 16 env steps
    assert m["gradient_steps"].tolist() == [(s - 128) // 16 + 1 for s in m["step"].tolist()]
    for name in ("loss", "q_mean", "td_error_mean", "td_error_max", "importance_weight_mean"):
        assert np.all(np.isfinite(m[name])), name
    assert np.all(m["td_error_max"] >= m["td_error_mean"])
    assert np.all((m["importance_weight_mean"] > 0) & (m["importance_weight_mean"] <= 1))
    # episode means since the previous row, from the same episodes as episodes.csv
    first = ep.steps <= 200
    assert m["episode_return"][0] == pytest.approx(ep.returns[first].mean(), rel=1e-6)


def test_metrics_before_learning_and_without_episodes(tmp_path):
    run_dir = train(cartpole(total_steps=400, learning_starts=256, log_interval=8),
                    tmp_path / "run")
    m = runs.read_metrics(run_dir)
    early = m["step"] < 256
    assert early.any() and np.all(m["gradient_steps"][early] == 0)
    assert np.all(np.isnan(m["loss"][early])) and np.all(np.isfinite(m["loss"][~early]))
    assert np.isnan(m["episode_return"][0])  # no episode ends within the first 8 steps


def _without_rate(path):
    """metrics.csv without its last column (steps_per_second, a clock reading)."""
    return [line.rsplit(",", 1)[0] for line in path.read_text().splitlines()]


def test_resume_reproduces_the_uninterrupted_run(tmp_path):
    full = train(cartpole(), tmp_path / "full")
    part = train(cartpole(), tmp_path / "part", stop_at=600)
    status = runs.read_status(part)
    assert (status.steps_done, status.total_steps, status.complete) == (600, 1200, False)
    resume(part)
    for name in (runs.EPISODES, runs.CLUSTERS):
        assert (part / name).read_text() == (full / name).read_text(), name
    resumed, whole = runs.read_status(part), runs.read_status(full)
    assert resumed.provenance[1:] == [{**whole.provenance[0], "from_step": 600,
                                       "changed": []}]  # the interruption shows
    assert dataclasses.replace(resumed, provenance=[]) == dataclasses.replace(
        whole, provenance=[])
    assert _without_rate(part / runs.METRICS) == _without_rate(full / runs.METRICS)
    a, b = checkpoints.load_checkpoint(full), checkpoints.load_checkpoint(part)
    for net, params in a["agent"]["networks"].items():
        for key, value in params.items():
            assert value.equal(b["agent"]["networks"][net][key]), (net, key)


def test_denormals_flushed_during_training_only(tmp_path):
    """The loop flushes denormals (Adam slows 4× on them) and leaves the process as it was."""
    seen = []
    assert not denormals_flushed()
    part = train(cartpole(), tmp_path / "run", stop_at=400,
                 callback=lambda record: seen.append(denormals_flushed()))
    assert seen and all(seen) and not denormals_flushed()
    resume(part, callback=lambda record: seen.append(denormals_flushed()))
    assert all(seen) and not denormals_flushed()
    assert np.float32(1e-40) * np.float32(1.0) > 0  # subnormals are back for everyone else


def test_resume_after_rows_written_past_the_checkpoint(tmp_path):
    # The checkpoint at step 400 is the last; the run dies later (rows already written).
    full = train(cartpole(checkpoint_interval=400), tmp_path / "full")
    part = train(cartpole(checkpoint_interval=400), tmp_path / "part", stop_at=400)
    with open(part / runs.EPISODES, "a") as f:
        f.write("999,1,1\n")
    with open(part / runs.METRICS, "a") as f:
        f.write("999,1,,,,,,,,,,1\n")
    resume(part)
    assert (part / runs.EPISODES).read_text() == (full / runs.EPISODES).read_text()
    assert _without_rate(part / runs.METRICS) == _without_rate(full / runs.METRICS)


def test_sigint_checkpoints_and_stops(tmp_path, monkeypatch):
    import xaer.agents

    make_agent = xaer.agents.make_agent
    calls = []
    handler = signal.getsignal(signal.SIGINT)  # SIG_IGN where pytest runs in the background

    def interrupting_agent(*args, **kwargs):
        agent = make_agent(*args, **kwargs)
        learn = agent.learn

        def learn_then_interrupt(batch, step):
            if not calls:
                calls.append(step)
                signal.raise_signal(signal.SIGINT)  # as Ctrl-C would, mid-iteration
            return learn(batch, step)

        agent.learn = learn_then_interrupt
        return agent

    full = train(cartpole(), tmp_path / "full")
    monkeypatch.setattr(xaer.agents, "make_agent", interrupting_agent)
    part = train(cartpole(), tmp_path / "part")
    monkeypatch.setattr(xaer.agents, "make_agent", make_agent)
    status = runs.read_status(part)
    assert calls == [128] and status.steps_done == 128 and not status.complete
    assert signal.getsignal(signal.SIGINT) is handler  # the run put it back
    resume(part)
    assert (part / runs.EPISODES).read_text() == (full / runs.EPISODES).read_text()


def test_griddrive_labels_and_exact_resume(tmp_path):
    full = train(griddrive(), tmp_path / "full")
    header = (full / runs.EPISODES).read_text().splitlines()[0].split(",")
    assert header[:5] == ["step", "return", "length", "moving_forward",
                          "not_visiting_new_roads"]
    assert all(h.startswith("not_following_regulation:") for h in header[5:])
    ep = runs.read_episodes(full)
    moving, revisit = ep.label("moving_forward"), ep.label("not_visiting_new_roads")
    tickets = sum(ep.label(h) for h in header[5:])
    assert np.all(moving + revisit <= ep.lengths)
    # an episode ends on its only ticket or after 32 steps without one
    assert np.all((moving + revisit == ep.lengths - 1) | (ep.lengths == 32))
    assert np.all((tickets > 0) == (moving + revisit < ep.lengths))
    assert np.all(ep.lengths <= 32)
    clusters = set(runs.read_clusters(full).clusters.tolist())
    assert len(clusters) > 2
    part = train(griddrive(), tmp_path / "part", stop_at=768)
    resume(part)
    for name in (runs.EPISODES, runs.CLUSTERS):
        assert (part / name).read_text() == (full / name).read_text(), name
    assert _without_rate(part / runs.METRICS) == _without_rate(full / runs.METRICS)


def test_tensorboard_scalars(tmp_path):
    pytest.importorskip("tensorboard")
    run_dir = train(cartpole(tensorboard=True, total_steps=400), tmp_path / "run")
    assert list((run_dir / runs.TENSORBOARD).glob("events.out.tfevents.*"))


def test_without_tensorboard_one_warning_and_metrics_csv(tmp_path, monkeypatch, caplog):
    monkeypatch.setitem(sys.modules, "torch.utils.tensorboard", None)  # import fails
    with caplog.at_level(logging.WARNING, logger="xaer.train"):
        run_dir = train(cartpole(tensorboard=True, total_steps=400), tmp_path / "run")
    warnings = [r for r in caplog.records if "tensorboard" in r.getMessage()]
    assert len(warnings) == 1 and "pip install tensorboard" in warnings[0].getMessage()
    assert not (run_dir / runs.TENSORBOARD).exists()
    assert runs.read_metrics(run_dir)["step"].tolist() == [200, 400]


def test_every_option_of_xaer_train_has_help():
    names = config_keys()
    fields = [f.name for f in dataclasses.fields(TrainConfig) if f.name != "replay_options"]
    assert sorted(FIELD_HELP) == sorted(fields)
    assert sorted(names) == sorted([*fields, *REPLAY_KEYS])
    actions = {a.dest: a for a in build_parser()._actions}
    for name in names:
        text = actions[name].help
        assert text.startswith(key_help(name)) and len(key_help(name)) > 10, name
        assert "default: " in text or "repeatable" in text or "required" in text, name
    assert actions["buffer_size"].help.endswith("(default: 16384)")
    assert actions["tensorboard"].help.endswith("(default: true)")
    assert actions["algo"].help.endswith("(default: null)")


@pytest.mark.parametrize(
    ("fields", "error", "message"),
    [({"env_id": "Pendulum-v1", "algo": "dqn"}, TrainError, "needs a Discrete action space"),
     ({"algo": "sac"}, TrainError, r"needs a continuous \(Box\) action space"),
     ({"replay": "why"}, TrainError, "emits none"),
     ({"replay": "how+why"}, TrainError, "emits none"),
     ({"env_id": "NoSuchEnv-v0"}, ConfigError, "unknown env_id"),
     ({"agent": {"lr": 1.0}}, ConfigError, "unknown dqn hyperparameter")],
)
def test_bad_runs_write_nothing(tmp_path, fields, error, message):
    with pytest.raises(error, match=message):
        train(cartpole(**fields), tmp_path / "run")
    assert not (tmp_path / "run").exists()


def test_run_folder_in_use(tmp_path):
    run_dir = train(cartpole(total_steps=200), tmp_path / "run")
    with pytest.raises(TrainError, match="already holds a run, complete"):
        train(cartpole(), run_dir)


def test_the_default_folder_is_refused_like_any_other(tmp_path, monkeypatch, capsys):
    """Python's train() and xaer train both refuse a folder that holds a run, the default
    one included (no -2 beside it), naming the command that continues it."""
    monkeypatch.chdir(tmp_path)
    run_dir = train(cartpole(), stop_at=400)
    assert run_dir == Path("runs/CartPole-v1__dqn__baseline__seed0")
    continue_it = f"continue it with xaer train --resume {run_dir}"
    with pytest.raises(TrainError, match="already holds a run; " + continue_it):
        train(cartpole())
    argv = ["--env", "CartPole-v1", "--algo", "dqn", "--replay", "per", "--steps", "1200",
            "--num-envs", "4", "--buffer-size", "1024", "--learning-starts", "128",
            "--batch-size", "32", "--progress", "false", "--tensorboard", "false"]
    assert main(argv) == 2
    assert continue_it in capsys.readouterr().err
    assert sorted(p.name for p in Path("runs").iterdir()) == [run_dir.name]


@pytest.mark.parametrize("num_envs", [4, 64])
def test_a_budget_that_ends_before_learning_starts_is_refused(tmp_path, capsys, num_envs):
    # 1,000 steps: with 4 envs the run ends at 1,000, with 64 at 1,024 (a whole vector step)
    config = cartpole(total_steps=1000, learning_starts=1024, num_envs=num_envs)
    argv = ["--env", "CartPole-v1", "--algo", "dqn", "--steps", "1000", "--num-envs",
            str(num_envs), "--learning-starts", "1024", "--progress", "false",
            "--tensorboard", "false", "--run-dir", str(tmp_path / "cli")]
    if num_envs == 64:  # the last vector step reaches learning_starts: it learns
        assert learning_budget_error(resolve(config)) is None
        return
    with pytest.raises(ConfigError) as refused:
        train(config, tmp_path / "run")
    message = str(refused.value)
    assert message.startswith("total_steps 1,000 ends before learning_starts 1,024: the run "
                              "would take no gradient step")
    assert "--steps" in message and "--learning-starts" in message
    assert "--allow-no-learning" in message and "allow_no_learning=True" in message
    assert not (tmp_path / "run").exists()
    assert main(argv) == 2
    assert "xaer train: error: total_steps 1,000 ends before learning_starts 1,024" in \
        capsys.readouterr().err
    assert not (tmp_path / "cli").exists()
    assert main([*argv, "--allow-no-learning"]) == 0  # asked for: it only collects
    assert "1,000 of 1,000 steps, complete" in capsys.readouterr().out
    run_dir = train(config, tmp_path / "run", allow_no_learning=True)
    assert runs.read_metrics(run_dir)["gradient_steps"].tolist() == [0] * 5
    # the default budget of 40,000,000 steps is past the default learning_starts
    assert learning_budget_error(resolve(TrainConfig(env_id="CartPole-v1"))) is None
    assert learning_budget_error(resolve(TrainConfig(env_id="CartPole-v1", total_steps=2000)))
    with pytest.raises(ConfigError, match="total_steps 2,000 ends before learning_starts"):
        resolve(TrainConfig(env_id="CartPole-v1", total_steps=2000), learns=True)


def test_a_callback_gets_a_record_and_stops_the_run_early(tmp_path):
    """The callback's record: steps, gradient steps, episodes, the returns that ended at
    the step, the last 100 returns and the learner's metrics; record.stop() (or True)
    stops with a checkpoint at that step, and resume continues it to the end."""
    records = []

    def stop_at_600(record):
        records.append((record.steps, record.updates, record.episodes, record.returns.copy(),
                        record.recent_returns, record.metrics))
        if record.steps >= 600:
            record.stop()

    run_dir = train(cartpole(), tmp_path / "run", callback=stop_at_600)
    status = runs.read_status(run_dir)
    assert (status.steps_done, status.complete) == (600, False)
    assert [r[0] for r in records] == list(range(4, 604, 4))  # after every vector step
    steps, updates, episodes, returns, recent, metrics = records[-1]
    assert updates == (600 - 128) // 16 + 1 and metrics.loss > 0
    assert records[0][5] is None  # no gradient step before learning_starts
    ep = runs.read_episodes(run_dir)
    assert episodes == len(ep.steps) and len(recent) == min(100, episodes)
    np.testing.assert_array_equal(recent, ep.returns[-100:])
    ended = np.concatenate([r[3] for r in records])
    np.testing.assert_array_equal(ended, ep.returns)  # each episode's return, once
    resume(run_dir, callback=lambda record: record.steps >= 800)  # True stops it too
    assert runs.read_status(run_dir).steps_done == 800
    resume(run_dir)
    whole = train(cartpole(), tmp_path / "whole")
    assert (run_dir / runs.EPISODES).read_text() == (whole / runs.EPISODES).read_text()


def test_corrupt_checkpoint(tmp_path):
    run_dir = train(cartpole(), tmp_path / "run", stop_at=400)
    path = checkpoints.checkpoint_path(run_dir)
    path.with_name(runs.PREVIOUS).unlink(missing_ok=True)  # one checkpoint at 400: none
    path.write_bytes(path.read_bytes()[:1000])
    before = (run_dir / runs.EPISODES).read_bytes()
    with pytest.raises(runs.CheckpointError, match="fails its SHA-256 check"):
        resume(run_dir)
    assert (run_dir / runs.EPISODES).read_bytes() == before
    path.write_bytes(b"garbage")  # not even a header: unreadable
    with pytest.raises(runs.CheckpointError, match="corrupt or unreadable"):
        resume(run_dir)


def test_a_flipped_bit_falls_back_to_the_checkpoint_before(tmp_path, caplog):
    whole = train(cartpole(), tmp_path / "whole")
    run_dir = train(cartpole(), tmp_path / "part", stop_at=800)
    path = checkpoints.checkpoint_path(run_dir)
    data = bytearray(path.read_bytes())
    data[len(data) // 2] ^= 0x10  # inside the tensor data
    path.write_bytes(bytes(data))
    with caplog.at_level(logging.WARNING, logger="xaer.train"):
        resume(run_dir)
    assert "fails its SHA-256 check" in caplog.text and "the checkpoint before it" in caplog.text
    assert (run_dir / runs.EPISODES).read_bytes() == (whole / runs.EPISODES).read_bytes()


def test_command_line(tmp_path, capsys):
    run_dir = tmp_path / "run"
    argv = ["--env", "CartPole-v1", "--algo", "dqn", "--replay", "how", "--steps", "600",
            "--num-envs", "4", "--buffer-size", "512", "--learning-starts", "128",
            "--batch-size", "32", "--agent", "hidden_sizes=[16]", "--tensorboard", "false",
            "--progress", "false", "--run-dir", str(run_dir), "--stop-at", "300"]
    assert main(argv) == 0
    assert "300 of 600 steps, stopped" in capsys.readouterr().out
    config = runs.read_config(run_dir)
    assert (config.replay_options.scheme, config.variant, config.agent["hidden_sizes"]) == (
        "how", "how", [16])
    with pytest.raises(SystemExit):
        main(["--resume", str(run_dir), "--seed", "3"])
    assert "drop --seed" in capsys.readouterr().err
    assert main(["--resume", str(run_dir)]) == 0
    assert "600 of 600 steps, complete" in capsys.readouterr().out
    over = ["--env", "CartPole-v1", "--steps", "602", "--num-envs", "4", "--buffer-size", "512",
            "--learning-starts", "128", "--batch-size", "32", "--agent", "hidden_sizes=[16]",
            "--tensorboard", "false", "--progress", "false", "--run-dir", str(tmp_path / "o")]
    assert main(over) == 0
    assert ("604 of 602 steps, complete (2 past the budget: the vector env steps its 4 copies "
            "together") in capsys.readouterr().out
    assert main(["--env", "CartPole-v1", "--algo", "td3", "--run-dir",
                 str(tmp_path / "bad")]) == 2
    assert "needs a continuous" in capsys.readouterr().err


@pytest.mark.parametrize("algo", ["td3", "sac"])
def test_continuous_agents_resume_exactly(tmp_path, algo):
    config = cartpole(env_id="Pendulum-v1", algo=algo, replay="how", total_steps=800,
                      agent={"hidden_sizes": [16, 16]})
    full = train(config, tmp_path / "full")
    assert runs.read_config(full).replay_options.xi == (3.0 if algo == "sac" else 1.0)
    episodes = runs.read_episodes(full)  # 4 envs x 200 steps: each truncated once at the end
    assert episodes.steps.tolist() == [800] * 4 and episodes.lengths.tolist() == [200] * 4
    part = train(config, tmp_path / "part", stop_at=400)
    resume(part)
    for name in (runs.EPISODES, runs.CLUSTERS):
        assert (part / name).read_text() == (full / name).read_text(), name
    assert _without_rate(part / runs.METRICS) == _without_rate(full / runs.METRICS)
    assert set(runs.read_clusters(full).clusters.tolist()) <= {"better", "worse"}
    assert np.all(np.isfinite(runs.read_metrics(full)["loss"][2:]))  # critic_loss


def _as_before_target_update(run_dir):
    """Make a TD3 run folder one written before the option target_update existed: neither its
    config.yaml nor its checkpoint (the run's config, the agent's) has the option."""
    import yaml

    path = run_dir / runs.CONFIG
    record = yaml.safe_load(path.read_text())
    del record["agent"]["target_update"]
    path.write_text(yaml.safe_dump(record, sort_keys=False))
    checkpoint = checkpoints.load_checkpoint(run_dir)
    del checkpoint["config"]["agent"]["target_update"]
    del checkpoint["agent"]["config"]["target_update"]
    checkpoints.save_checkpoint(run_dir, {k: v for k, v in checkpoint.items()
                                   if k not in ("format", "version")})
    checkpoints.checkpoint_path(run_dir).with_name(runs.PREVIOUS).unlink(missing_ok=True)


def test_a_td3_run_from_before_target_update_resumes_as_it_ran(tmp_path):
    """A TD3 run folder written before target_update existed resumes with the targets updated
    with the actor ("delayed", what it did then): exactly the uninterrupted delayed run, and
    not the run today's default ("every_step") gives. A grid asking for "delayed" resumes it;
    one asking for the default reports it as another run."""
    from xaer.training.train import stored_differences

    fields = {"env_id": "Pendulum-v1", "algo": "td3", "replay": "how", "total_steps": 512,
              "gradient_steps": 2}
    agent = {"hidden_sizes": [16], "tau": 0.05, "random_steps": 200}
    delayed = cartpole(**fields, agent={**agent, "target_update": "delayed"})
    default = cartpole(**fields, agent=agent)
    full = train(delayed, tmp_path / "full")
    part = train(delayed, tmp_path / "part", stop_at=256)
    _as_before_target_update(part)
    assert "target_update" not in (part / runs.CONFIG).read_text()
    assert runs.read_config(part).agent["target_update"] == "delayed"
    assert stored_differences(delayed, part) == []
    assert any("'target_update': 'delayed'" in d and "'target_update': 'every_step'" in d
               for d in stored_differences(default, part))
    resume(part)
    for name in (runs.EPISODES, runs.CLUSTERS):
        assert (part / name).read_text() == (full / name).read_text(), name
    assert _without_rate(part / runs.METRICS) == _without_rate(full / runs.METRICS)
    a, b = checkpoints.load_checkpoint(full), checkpoints.load_checkpoint(part)
    for net, params in a["agent"]["networks"].items():
        for key, value in params.items():
            assert value.equal(b["agent"]["networks"][net][key]), (net, key)
    new = train(default, tmp_path / "new", stop_at=256)
    assert runs.read_config(new).agent["target_update"] == "every_step"
    rows = _without_rate(new / runs.METRICS)
    assert rows != _without_rate(full / runs.METRICS)[:len(rows)]


def test_graphdrive_sac_exact_resume(tmp_path):
    config = griddrive(env_id="xaer/GraphDrive-Hard-v0", algo="sac", total_steps=1024,
                       agent={"hidden_sizes": [16, 16]})
    full = train(config, tmp_path / "full")
    header = (full / runs.EPISODES).read_text().splitlines()[0].split(",")
    assert {"is_in_junction", "moving_forward", "not_staying_on_the_road"} <= set(header)
    part = train(config, tmp_path / "part", stop_at=512)
    resume(part)
    for name in (runs.EPISODES, runs.CLUSTERS):
        assert (part / name).read_text() == (full / name).read_text(), name
    assert _without_rate(part / runs.METRICS) == _without_rate(full / runs.METRICS)


def test_an_env_without_explanations_defaults_to_how(tmp_path, caplog):
    with caplog.at_level(logging.WARNING, logger="xaer.config"):
        run_dir = train(cartpole(replay=None, total_steps=256), tmp_path / "run")
    assert "CartPole-v1 emits no explanations (no explainer given): replay defaults to 'how'" \
        in caplog.text
    config = runs.read_config(run_dir)
    assert (config.replay_options.scheme, config.variant) == ("how", "how")


def test_version(capsys):
    from xaer import __version__
    from xaer import commands as cli

    assert cli.main(["--version"]) == 0
    assert capsys.readouterr().out.strip() == f"xaer {__version__}"
