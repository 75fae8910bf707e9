"""``xaer bench train``: end-to-end training throughput against Stable-Baselines3.

Environment steps per second of a whole training loop (collection, inference, buffer,
gradient updates) at the paper's replay ratio — one gradient step of batch 256 per 64 env
steps — for XADQN HOW+WHY on GridDrive-Hard and XASAC HOW+WHY on GraphDrive-Hard, against
Stable-Baselines3's DQN and SAC on the same environments (one env, ``train_freq=64,
gradient_steps=1, batch_size=256``), in the same run. Both start learning early
(``--learning-starts``) and are timed over a fixed number of steps after learning started.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

PAPER_STEPS = 40_000_000
CASES = {
    "dqn": ("xaer/GridDrive-Hard-v0", "XADQN HOW+WHY", "SB3 DQN"),
    "sac": ("xaer/GraphDrive-Hard-v0", "XASAC HOW+WHY", "SB3 SAC"),
}


@dataclass(frozen=True)
class Measurement:
    """One timed stretch of training: ``steps`` env steps in ``seconds``."""

    name: str
    env_id: str
    steps: int
    seconds: float

    @property
    def rate(self) -> float:
        """Environment steps per second."""
        return self.steps / self.seconds


def time_xaer(algo: str, env_id: str, steps: int, learning_starts: int, num_envs: int,
              threads: int | None, seed: int = 0) -> Measurement:
    """Time ``steps`` env steps of xaer's loop (HOW+WHY) after ``learning_starts``.

    The run is trained up to ``learning_starts`` and stopped with a checkpoint; the timed
    part is :func:`xaer.experiments.train.resume` of it to the end (checkpoint load and
    final save included).
    """
    from xaer.experiments.config import TrainConfig
    from xaer.experiments.train import resume, train

    config = TrainConfig(
        env_id=env_id, algo=algo, variant="how+why", seed=seed, num_envs=num_envs,
        total_steps=learning_starts + steps, learning_starts=learning_starts,
        threads=threads, tensorboard=False, progress=False,
        checkpoint_interval=10 * (learning_starts + steps),
    )
    with tempfile.TemporaryDirectory() as tmp:
        run_dir = Path(tmp) / "run"
        train(config, run_dir, stop_at=learning_starts)
        start = time.perf_counter()
        resume(run_dir)
        seconds = time.perf_counter() - start
        done = _steps_done(run_dir) - _steps_at_stop(learning_starts, num_envs)
    return Measurement(CASES[algo][1], env_id, done, seconds)


def _steps_done(run_dir: Path) -> int:
    from xaer.experiments.runs import read_status

    return int(read_status(run_dir)["steps_done"])


def _steps_at_stop(learning_starts: int, num_envs: int) -> int:
    return -(-learning_starts // num_envs) * num_envs


def time_sb3(algo: str, env_id: str, steps: int, learning_starts: int,
             threads: int | None, seed: int = 0) -> Measurement:
    """Time ``steps`` env steps of Stable-Baselines3 after ``learning_starts`` (same ratio)."""
    import gymnasium as gym
    import torch
    from stable_baselines3 import DQN, SAC

    import xaer  # noqa: F401 - registers the xaer/ ids

    if threads is not None:
        torch.set_num_threads(threads)
    env = gym.make(env_id)
    common = {"buffer_size": 2**14, "learning_starts": learning_starts, "batch_size": 256,
              "train_freq": 64, "gradient_steps": 1, "seed": seed, "device": "cpu",
              "verbose": 0}
    if algo == "dqn":
        model = DQN("MlpPolicy", env, learning_rate=5e-4, gamma=0.99,
                    target_update_interval=500, exploration_initial_eps=1.0,
                    exploration_final_eps=0.02,
                    exploration_fraction=min(1.0, 10_000 / (learning_starts + steps)),
                    policy_kwargs={"net_arch": [256, 256]}, **common)
    else:
        model = SAC("MlpPolicy", env, learning_rate=3e-4, gamma=0.999, tau=1e-4,
                    policy_kwargs={"net_arch": [256, 256]}, **common)
    model.learn(total_timesteps=learning_starts)
    start = time.perf_counter()
    model.learn(total_timesteps=steps, reset_num_timesteps=False)
    seconds = time.perf_counter() - start
    env.close()
    return Measurement(CASES[algo][2], env_id, steps, seconds)


def run(algos: Sequence[str], xaer_steps: int, sb3_steps: int, learning_starts: int,
        num_envs: int, threads: int | None) -> list[tuple[Measurement, Measurement]]:
    """Measure each algorithm's (xaer, SB3) pair in this process, one after the other."""
    pairs = []
    for algo in algos:
        env_id = CASES[algo][0]
        ours = time_xaer(algo, env_id, xaer_steps, learning_starts, num_envs, threads)
        peer = time_sb3(algo, env_id, sb3_steps, learning_starts, threads)
        pairs.append((ours, peer))
    return pairs


def report(pairs: Sequence[tuple[Measurement, Measurement]]) -> str:
    """A markdown table: steps/s of each, the ratio, and a paper-budget run's wall time."""
    lines = ["| task | implementation | env steps/s | ratio | 4e7-step run |",
             "|---|---|---|---|---|"]
    for ours, peer in pairs:
        task = ours.env_id.split("/")[-1]
        for m in (ours, peer):
            ratio = f"{ours.rate / peer.rate:.1f}x" if m is ours else "1.0x"
            lines.append(f"| {task} | {m.name} | {m.rate:,.0f} | {ratio} | "
                         f"{_duration(PAPER_STEPS / m.rate)} |")
    return "\n".join(lines)


def _duration(seconds: float) -> str:
    hours = seconds / 3600
    return f"{hours:.1f} h" if hours < 48 else f"{hours / 24:.1f} days"


def main(argv: list[str] | None = None, prog: str = "xaer bench train") -> int:
    """``xaer bench train [--algos dqn,sac] [--xaer-steps N] [--sb3-steps N] ...``."""
    parser = argparse.ArgumentParser(prog=prog, description=__doc__.split("\n\n")[0])
    parser.add_argument("--algos", default="dqn,sac", help="dqn and/or sac (default both)")
    parser.add_argument("--xaer-steps", type=float, default=3e5,
                        help="env steps timed for xaer (default 3e5)")
    parser.add_argument("--sb3-steps", type=float, default=2e4,
                        help="env steps timed for Stable-Baselines3 (default 2e4)")
    parser.add_argument("--learning-starts", type=float, default=4096,
                        help="env steps before learning, for both (default 4096)")
    parser.add_argument("--num-envs", type=int, default=256,
                        help="envs in xaer's vector env (default 256)")
    parser.add_argument("--threads", type=int, default=None, help="torch threads for both")
    args = parser.parse_args(argv)
    algos = [a.strip() for a in args.algos.split(",") if a.strip()]
    unknown = [a for a in algos if a not in CASES]
    if unknown or not algos:
        parser.error(f"--algos takes {', '.join(CASES)}; got {args.algos!r}")
    pairs = run(algos, int(args.xaer_steps), int(args.sb3_steps), int(args.learning_starts),
                args.num_envs, args.threads)
    print(report(pairs))
    return 0
