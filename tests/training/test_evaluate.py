"""Using a trained run: load_agent, greedy evaluation episodes with label rates and a CSV,
xaer evaluate, and xaer render --policy RUN_DIR, for DQN, SAC and TD3."""

import csv

import numpy as np
import pytest

import xaer
from xaer import commands as cli
from xaer.training import runs
from xaer.training.config import TrainConfig, resolve
from xaer.training.evaluate import default_out, evaluate, load_agent
from xaer.training.runs import EVALUATION
from xaer.training.train import train

TASKS = {"dqn": "xaer/GridDrive-Easy-v0", "sac": "xaer/GraphDrive-Easy-v0",
         "td3": "xaer/GraphDrive-Easy-v0"}


def tiny(algo, env_id=None, **fields):
    values = {"env_id": env_id or TASKS[algo], "algo": algo, "total_steps": 512,
              "num_envs": 16, "buffer_size": 512, "learning_starts": 256, "batch_size": 32,
              "log_interval": 256, "checkpoint_interval": 512, "tensorboard": False,
              "progress": False, "threads": 1, "agent": {"hidden_sizes": [16]}}
    values.update(fields)
    return TrainConfig.from_dict(values)


@pytest.fixture(scope="module", params=["dqn", "sac", "td3"])
def run_dir(request, tmp_path_factory):
    return train(tiny(request.param), tmp_path_factory.mktemp(request.param) / "run")


def test_load_agent_acts_like_the_checkpointed_agent(run_dir):
    trained = xaer.load_agent(run_dir)
    assert trained.steps_done == 512 and trained.config == runs.read_config(run_dir)
    obs_shape = trained.agent.obs_shape
    obs = np.random.default_rng(0).uniform(-1, 1, (4, *obs_shape)).astype(np.float32)
    batch = trained.act(obs)
    single = trained.act(obs[0])
    assert batch.shape[0] == 4
    # A batch of one and a batch of four are different matrix shapes, for which the CPU's
    # kernels may sum in another order (they do on AMD Zen 4): equal only to float32
    # rounding. Actions lie in [-1, 1] and pass a few small layers, so 1e-5 is hundreds of
    # units in the last place, and far below any difference that would change a step.
    # A discrete action is an argmax, stable unless two Q-values tie within that rounding.
    if trained.config.algo == "dqn":
        q_single, q_batch = trained.agent.q_values(obs[:1])[0], trained.agent.q_values(obs)[0]
        np.testing.assert_allclose(q_single, q_batch, rtol=0, atol=1e-5)
        top_two = np.sort(q_batch)[-2:]
        assert top_two[1] - top_two[0] > 1e-5, "a near tie: draw another observation"
        assert single == batch[0]
    else:
        np.testing.assert_allclose(single, batch[0], rtol=0, atol=1e-5)
    np.testing.assert_array_equal(trained.act(obs), batch)  # greedy: no randomness
    again = load_agent(run_dir)
    np.testing.assert_array_equal(again.act(obs), batch)


def test_evaluation_is_reproducible_and_counts_labels(run_dir):
    trained = load_agent(run_dir)
    first = evaluate(trained, episodes=5, seed=3)
    assert len(first.returns) == 5 and sorted(first.envs.tolist()) == [0, 1, 2, 3, 4]
    second = evaluate(trained, episodes=5, seed=3)
    np.testing.assert_array_equal(first.returns, second.returns)
    assert first.labels and first.label_counts.shape == (5, len(first.labels))
    # every step of an xaer task carries at least one label
    assert np.all(first.label_counts.sum(axis=1) >= first.lengths)
    assert sum(first.label_rates().values()) == pytest.approx(1000.0) or \
        sum(first.label_rates().values()) > 1000.0
    more = evaluate(trained, episodes=7, seed=3, max_envs=3)  # copies play 3, 2, 2 episodes
    assert sorted(more.envs.tolist()) == [0, 0, 0, 1, 1, 2, 2]


def test_xaer_evaluate_and_render(run_dir, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    before = sorted(p.name for p in run_dir.iterdir())
    assert cli.main(["evaluate", str(run_dir), "--episodes", "3", "--seed", "1"]) == 0
    out = capsys.readouterr().out
    assert "3 greedy episode(s) from seed 1" in out and "return: mean" in out
    # by default into the working directory, named after the run; the run folder untouched
    written = tmp_path / f"evaluation-{run_dir.name}.csv"
    assert default_out(run_dir) == written.relative_to(tmp_path)
    assert f"episodes written to evaluation-{run_dir.name}.csv" in out
    assert sorted(p.name for p in run_dir.iterdir()) == before
    assert not (run_dir / EVALUATION).exists()
    with open(written, newline="") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 3 and {"env", "return", "length"} <= set(rows[0])
    elsewhere = tmp_path / "out" / "mine.csv"
    elsewhere.parent.mkdir()
    assert cli.main(["evaluate", str(run_dir), "--episodes", "2", "--out", str(elsewhere)]) == 0
    assert len(elsewhere.read_text().splitlines()) == 3  # a header and two episodes
    capsys.readouterr()
    gif = tmp_path / "episode.gif"
    assert cli.main(["render", "--policy", str(run_dir), "--out", str(gif),
                     "--max-steps", "20"]) == 0
    assert gif.is_file() and "wrote" in capsys.readouterr().out
    with pytest.raises(SystemExit):
        cli.main(["render", "--policy", str(run_dir), "--env", "xaer/GridDrive-Hard-v0",
                  "--out", str(gif)])
    assert "was trained on" in capsys.readouterr().err


def test_a_foreign_env_run(tmp_path):
    run_dir = train(tiny("dqn", "CartPole-v1", replay="per"), tmp_path / "cartpole")
    result = evaluate(load_agent(run_dir), episodes=2)
    assert result.labels == () and result.label_counts.shape == (2, 0)
    assert np.all(result.returns == result.lengths)  # CartPole: +1 a step


def test_errors(tmp_path, capsys):
    assert cli.main(["evaluate", str(tmp_path)]) == 2  # not a run folder: one line
    assert "is not a run folder" in capsys.readouterr().err
    config = tiny("dqn")
    run = tmp_path / "run"
    run.mkdir()
    runs.write_config(run, resolve(config, "dqn"))
    with pytest.raises(SystemExit):
        cli.main(["evaluate", str(run)])
    assert "no checkpoint" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        cli.main(["render", "--out", str(tmp_path / "x.gif")])
    assert "--env is required unless --policy is a run folder" in capsys.readouterr().err
