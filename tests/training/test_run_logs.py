"""Weights & Biases beside TensorBoard and the CSVs: ``track: true`` (``xaer train --track``)
logs every row under TensorBoard's tags, with a fake ``wandb`` module (always) and with the
real one offline (where the wandb extra is installed); without wandb, a clear error naming
the extra, before any file is written."""

import sys
import types
from pathlib import Path

import pytest
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

from xaer.commands.train import build_parser, config_from_args
from xaer.commands.train import main as train_main
from xaer.training import run_logs, runs
from xaer.training.builders import TrainError
from xaer.training.config import BOOKKEEPING_FIELDS, ConfigError, TrainConfig
from xaer.training.train import resume, train


def cartpole(**fields):
    values = {"env_id": "CartPole-v1", "algo": "dqn", "replay": "per", "total_steps": 512,
              "num_envs": 4, "buffer_size": 512, "learning_starts": 128, "batch_size": 32,
              "train_every": 16, "log_interval": 128, "checkpoint_interval": 256,
              "tensorboard": False, "progress": False, "threads": 1,
              "agent": {"hidden_sizes": [16], "target_update_interval": 100}}
    values.update(fields)
    return TrainConfig.from_dict(values)


class FakeRun:
    def __init__(self, **kwargs):
        self.init = kwargs
        self.logged: list[tuple[int, dict]] = []
        self.finished = 0

    def log(self, data, step=None):
        self.logged.append((step, dict(data)))

    def finish(self):
        self.finished += 1


@pytest.fixture
def fake_wandb(monkeypatch):
    """A ``wandb`` module whose ``init`` records its arguments and returns a run that records
    what it is given."""
    module = types.ModuleType("wandb")
    module.runs = []

    def init(**kwargs):
        run = FakeRun(**kwargs)
        module.runs.append(run)
        return run

    module.init = init
    monkeypatch.setitem(sys.modules, "wandb", module)
    return module


def test_a_tracked_run_logs_tensorboards_tags_at_each_row(tmp_path, fake_wandb):
    run_dir = train(cartpole(track=True, tensorboard=True, wandb_project="proj",
                             wandb_entity="team"), tmp_path / "runs" / "cart")
    (run,) = fake_wandb.runs
    assert run.finished == 1
    assert run.init["project"] == "proj" and run.init["entity"] == "team"
    assert run.init["name"] == "cart" and run.init["group"] == "CartPole-v1__dqn__baseline"
    assert run.init["config"]["env_id"] == "CartPole-v1" and run.init["config"]["track"] is True
    assert run.init["config"]["run_dir"] == str(run_dir)
    assert run.init["config"]["resumed_at_step"] is None
    metrics = runs.read_metrics(run_dir)
    assert [step for step, _ in run.logged] == metrics["step"].tolist() == [128, 256, 384, 512]
    events = EventAccumulator(str(run_dir / runs.TENSORBOARD))
    events.Reload()
    for step, data in run.logged:  # the same tags and figures as TensorBoard's, row by row
        assert data["global_step"] == step
        board = {tag for tag in events.Tags()["scalars"]
                 if any(e.step == step for e in events.Scalars(tag))}
        assert set(data) - {"global_step"} == board
    last = dict(run.logged[-1][1])
    assert {"charts/episodic_return", "charts/SPS", "losses/loss", "losses/q_mean"} <= set(last)
    assert abs(last["losses/loss"] - metrics["loss"][-1]) <= 1e-5 * max(1, abs(last["losses/loss"]))
    assert not (run_dir / "wandb").exists()  # W&B's files never go into the run folder


def test_a_resume_can_start_tracking_and_logs_from_where_it_resumed(tmp_path, fake_wandb):
    run_dir = train(cartpole(), tmp_path / "run", stop_at=256)
    assert fake_wandb.runs == []  # not tracked
    resume(run_dir, settings={"track": True, "wandb_project": "later"})
    (run,) = fake_wandb.runs
    assert run.init["project"] == "later" and run.init["config"]["resumed_at_step"] == 256
    assert [step for step, _ in run.logged] == [384, 512] and run.finished == 1
    assert runs.read_config(run_dir).track is True  # recorded in config.yaml


def test_without_wandb_a_tracked_run_is_refused_naming_the_extra(tmp_path, monkeypatch,
                                                                 capsys):
    monkeypatch.setitem(sys.modules, "wandb", None)  # import wandb fails
    with pytest.raises(TrainError, match=r"install xaer's wandb extra \(pip install "
                                         r"'xaer\[wandb\]'\)"):
        train(cartpole(track=True), tmp_path / "run")
    assert not (tmp_path / "run" / runs.CONFIG).exists()  # before any file
    argv = ["--env", "CartPole-v1", "--algo", "dqn", "--steps", "512", "--learning-starts",
            "128", "--batch-size", "32", "--buffer-size", "512", "--progress", "false",
            "--tensorboard", "false", "--run-dir", str(tmp_path / "cli"), "--track"]
    assert train_main(argv) == 2
    err = capsys.readouterr().err
    assert "wandb is not installed" in err and "pip install 'xaer[wandb]'" in err
    assert not (tmp_path / "cli" / runs.CONFIG).exists()
    train(cartpole(track=False), tmp_path / "untracked")  # tracking off needs no wandb
    with pytest.raises(ImportError, match="wandb extra"):
        run_logs.wandb_module()


def test_track_is_cleanrls_flag_and_a_bookkeeping_setting():
    parse = build_parser().parse_args
    base = ["--env", "CartPole-v1"]
    assert config_from_args(parse(base)).track is False
    assert config_from_args(parse([*base, "--track"])).track is True
    assert config_from_args(parse([*base, "--track", "false"])).track is False
    config = config_from_args(parse([*base, "--track", "--wandb-project", "123",
                                     "--wandb-entity", "me"]))
    assert (config.track, config.wandb_project, config.wandb_entity) == (True, "123", "me")
    assert config_from_args(parse([*base, "--wandb-project-name", "p"])).wandb_project == "p"
    assert config_from_args(parse([*base, "--wandb-entity", "null"])).wandb_entity is None
    assert TrainConfig.from_dict(config.to_dict()) == config
    # tracking changes no result: runs that differ in it are one cell of a table
    assert {"track", "wandb_project", "wandb_entity"} <= BOOKKEEPING_FIELDS
    for bad in ({"track": "yes"}, {"wandb_project": ""}, {"wandb_entity": 3}):
        with pytest.raises(ConfigError):
            TrainConfig(env_id="CartPole-v1", **bad)


def test_the_real_wandb_offline(tmp_path, monkeypatch):
    wandb = pytest.importorskip("wandb")  # the wandb extra; not in the dev venv
    monkeypatch.setenv("WANDB_MODE", "offline")
    monkeypatch.setenv("WANDB_DIR", str(tmp_path / "wb"))
    monkeypatch.setenv("WANDB_SILENT", "true")
    monkeypatch.chdir(tmp_path)
    (tmp_path / "wb").mkdir()
    run_dir = train(cartpole(track=True, wandb_project="xaer-test"), tmp_path / "run")
    assert wandb.run is None  # finished
    (offline,) = (tmp_path / "wb" / "wandb").glob("offline-run-*")
    (log,) = offline.glob("run-*.wandb")
    data = log.read_bytes()
    for text in (b"xaer-test", b"charts/episodic_return", b"charts/SPS", b"losses/loss",
                 b"replay/clusters", b"global_step"):
        assert text in data, text
    assert not (run_dir / "wandb").exists() and not Path("wandb").exists()
