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
import dataclasses
import tempfile
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

PAPER_STEPS = 40_000_000
TASKS = {"dqn": "xaer/GridDrive-Hard-v0", "sac": "xaer/GraphDrive-Hard-v0"}
# (name, algo, agent hyperparameters over the paper's defaults)
XAER_CASES = {
    "dqn": [("XADQN HOW+WHY", {}),
            ("XADQN HOW+WHY, bf16", {"precision": "bf16"}),
            ("XADQN HOW+WHY, expected-value head", {"distributional": False}),
            ("XADQN HOW+WHY, SB3's network (plain 256-256)",
             {"dueling": False, "double_q": False, "distributional": False})],
    "sac": [("XASAC HOW+WHY", {})],
}
SB3_NAMES = {"dqn": "SB3 DQN", "sac": "SB3 SAC"}


@dataclass(frozen=True)
class Measurement:
    """One timed stretch of training: ``steps`` env steps in ``seconds``; ``learner_cap`` is
    the env steps/s the gradient steps alone would allow (None for the peer)."""

    name: str
    algo: str
    env_id: str
    steps: int
    seconds: float
    learner_cap: float | None = None

    @property
    def rate(self) -> float:
        """Environment steps per second."""
        return self.steps / self.seconds


def time_xaer(name: str, algo: str, env_id: str, steps: int, learning_starts: int,
              num_envs: int, threads: int | None, agent: dict | None = None,
              seed: int = 0) -> Measurement:
    """Time ``steps`` env steps of ``xaer train`` (HOW+WHY) once learning has started.

    The clock starts after the first vector step at or past ``learning_starts`` and stops
    after the last one, so start-up and the final checkpoint are not timed.
    """
    from xaer.experiments.config import TrainConfig
    from xaer.experiments.train import train

    config = TrainConfig(
        env_id=env_id, algo=algo, variant="how+why", seed=seed, num_envs=num_envs,
        total_steps=learning_starts + num_envs + steps, learning_starts=learning_starts,
        threads=threads, tensorboard=False, progress=False, agent=dict(agent or {}),
        checkpoint_interval=10 * (learning_starts + num_envs + steps),
    )
    marks: list[tuple[int, float]] = []

    def clock(steps_done: int) -> None:
        if steps_done >= learning_starts:
            marks.append((steps_done, time.perf_counter()))

    with tempfile.TemporaryDirectory() as tmp:
        train(config, Path(tmp) / "run", callback=clock)
    (s0, t0), (s1, t1) = marks[0], marks[-1]
    return Measurement(name, algo, env_id, s1 - s0, t1 - t0,
                       learner_cap(algo, env_id, threads, agent))


def learner_cap(algo: str, env_id: str, threads: int | None, agent: dict | None = None,
                repeats: int = 30, train_every: int = 64, batch_size: int = 256) -> float:
    """Env steps/s allowed by the gradient steps alone at one step per ``train_every``."""
    import gymnasium as gym
    import numpy as np
    import torch

    import xaer  # noqa: F401 - registers the xaer/ ids
    from xaer.agents import make_agent
    from xaer.experiments.train import flush_denormals

    if threads is not None:
        torch.set_num_threads(threads)
    env = gym.make(env_id)
    model = make_agent(algo, env.observation_space, env.action_space, seed=0, **(agent or {}))
    rng = np.random.default_rng(0)
    obs = np.stack([env.observation_space.sample() for _ in range(2 * batch_size)])
    actions = np.stack([env.action_space.sample() for _ in range(batch_size)])
    batch = {"obs": obs[:batch_size], "next_obs": obs[batch_size:], "action": actions,
             "reward": rng.random(batch_size).astype(np.float32),
             "terminated": np.zeros(batch_size, np.float32),
             "weights": np.ones(batch_size, np.float32)}
    step = 20_000  # past every exploration warm-up
    with flush_denormals():  # as xaer's training loop does
        for _ in range(3):
            model.learn(batch, step)
        start = time.perf_counter()
        for _ in range(repeats):
            model.learn(batch, step)
        seconds = time.perf_counter() - start
    env.close()
    return train_every * repeats / seconds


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
    return Measurement(SB3_NAMES[algo], algo, env_id, steps, seconds)


def run(algos: Sequence[str], xaer_steps: int, sb3_steps: int, learning_starts: int,
        num_envs: int, threads: int | None, repeats: int = 1) -> list[Measurement]:
    """Measure every xaer case and its Stable-Baselines3 peer, in this process.

    With ``repeats`` > 1 the cases are measured in turn that many times (so a burst of load
    from other processes hits all of them alike) and each keeps its fastest repeat.
    """
    cases = []
    for algo in algos:
        cases += [("xaer", algo, name, agent) for name, agent in XAER_CASES[algo]]
        cases.append(("sb3", algo, SB3_NAMES[algo], None))
    seen: dict[str, list[Measurement]] = {name: [] for _, _, name, _ in cases}
    for _ in range(repeats):
        for kind, algo, name, agent in cases:
            if kind == "xaer":
                m = time_xaer(name, algo, TASKS[algo], xaer_steps, learning_starts, num_envs,
                              threads, agent)
            else:
                m = time_sb3(algo, TASKS[algo], sb3_steps, learning_starts, threads)
            seen[name].append(m)
    out = []
    for ms in seen.values():
        fastest = max(ms, key=lambda m: m.rate)
        caps = [m.learner_cap for m in ms if m.learner_cap is not None]
        out.append(dataclasses.replace(fastest, learner_cap=max(caps) if caps else None))
    return out


def report(measurements: Sequence[Measurement]) -> str:
    """A markdown table: steps/s, ratio to the SB3 peer, learner cap, paper-budget time."""
    peers = {m.algo: m for m in measurements if m.learner_cap is None}
    lines = ["| task | implementation | env steps/s | vs SB3 | learner cap | 4e7-step run |",
             "|---|---|---|---|---|---|"]
    for m in measurements:
        peer = peers.get(m.algo)
        ratio = f"{m.rate / peer.rate:.1f}x" if peer is not None else "-"
        cap = "-" if m.learner_cap is None else f"{m.learner_cap:,.0f}"
        lines.append(f"| {m.env_id.split('/')[-1]} | {m.name} | {m.rate:,.0f} | {ratio} | "
                     f"{cap} | {_duration(PAPER_STEPS / m.rate)} |")
    return "\n".join(lines)


def _duration(seconds: float) -> str:
    hours = seconds / 3600
    return f"{hours:.1f} h" if hours < 48 else f"{hours / 24:.1f} days"


def main(argv: list[str] | None = None, prog: str = "xaer bench train") -> int:
    """``xaer bench train [--algos dqn,sac] [--xaer-steps N] [--sb3-steps N] ...``."""
    parser = argparse.ArgumentParser(prog=prog, description=__doc__.split("\n\n")[0])
    parser.add_argument("--algos", default="dqn,sac", help="dqn and/or sac (default both)")
    parser.add_argument("--xaer-steps", type=float, default=1e5,
                        help="env steps timed for xaer (default 1e5)")
    parser.add_argument("--sb3-steps", type=float, default=1e4,
                        help="env steps timed for Stable-Baselines3 (default 1e4)")
    parser.add_argument("--learning-starts", type=float, default=4096,
                        help="env steps before learning, for both (default 4096)")
    parser.add_argument("--num-envs", type=int, default=256,
                        help="envs in xaer's vector env (default 256)")
    parser.add_argument("--threads", type=int, default=None, help="torch threads for both")
    parser.add_argument("--repeats", type=int, default=1,
                        help="measure every case this many times in turn, keep the fastest")
    args = parser.parse_args(argv)
    if args.repeats < 1:
        parser.error(f"--repeats must be >= 1, got {args.repeats}")
    algos = [a.strip() for a in args.algos.split(",") if a.strip()]
    unknown = [a for a in algos if a not in TASKS]
    if unknown or not algos:
        parser.error(f"--algos takes {', '.join(TASKS)}; got {args.algos!r}")
    measurements = run(algos, int(args.xaer_steps), int(args.sb3_steps),
                       int(args.learning_starts), args.num_envs, args.threads, args.repeats)
    print(report(measurements))
    return 0
