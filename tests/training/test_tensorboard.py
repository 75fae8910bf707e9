"""TensorBoard out of the box: a run with tensorboard: true writes tb/ with the scalar tags
CleanRL users look for, and TensorBoard's own reader reads them back."""

import pytest
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

from xaer.training import runs
from xaer.training.config import TrainConfig
from xaer.training.train import train


def test_tensorboard_scalars_read_back(tmp_path):
    config = TrainConfig.from_dict({
        "env_id": "CartPole-v1", "algo": "dqn", "replay": "per", "total_steps": 512,
        "num_envs": 4, "buffer_size": 512, "learning_starts": 128, "batch_size": 32,
        "train_every": 16, "log_interval": 128, "checkpoint_interval": 512,
        "tensorboard": True, "progress": False, "threads": 1,
        "agent": {"hidden_sizes": [16], "target_update_interval": 100}})
    run_dir = train(config, tmp_path / "run")
    events = EventAccumulator(str(run_dir / runs.TENSORBOARD))
    events.Reload()
    tags = set(events.Tags()["scalars"])
    assert {"charts/episodic_return", "charts/episodic_length", "charts/SPS",
            "charts/gradient_steps", "replay/clusters",
            "losses/loss", "losses/q_mean", "losses/td_error_mean"} <= tags
    assert not {"agent/loss", "charts/episode_return"} & tags  # the old names are gone
    metrics = runs.read_metrics(run_dir)
    assert [e.step for e in events.Scalars("charts/SPS")] == metrics["step"].tolist()
    # the same figures as metrics.csv (7 significant digits there, float32 here)
    returns = events.Scalars("charts/episodic_return")
    rows = {int(s): r for s, r in zip(metrics["step"], metrics["episode_return"], strict=True)}
    for event in returns:
        assert abs(event.value - rows[event.step]) <= 1e-5 * max(1.0, abs(rows[event.step]))
    losses = events.Scalars("losses/loss")
    assert losses and losses[-1].step == 512
    assert abs(losses[-1].value - metrics["loss"][-1]) <= 1e-5 * max(1.0, abs(metrics["loss"][-1]))


def test_sb3_tensorboard_log_works(tmp_path):
    pytest.importorskip("stable_baselines3")
    from xaer.integrations.sb3 import XADQN, XAReplayBuffer

    model = XADQN("MlpPolicy", "CartPole-v1", learning_starts=64, batch_size=16,
                  buffer_size=256, policy_kwargs={"net_arch": [8]}, seed=0, device="cpu",
                  replay_buffer_class=XAReplayBuffer, replay_buffer_kwargs={"scheme": "per"},
                  tensorboard_log=str(tmp_path / "tb"))
    model.learn(128)  # SB3 raises ImportError here when tensorboard is missing
    assert list((tmp_path / "tb").rglob("events.out.tfevents.*"))
