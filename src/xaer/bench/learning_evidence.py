"""Evidence that the agents learn: DQN on CartPole-v1, SAC and TD3 on Pendulum-v1, each beside
Stable-Baselines3 with its tuned (rl-baselines3-zoo) settings on the same budget and seeds.

Our runs go through the real training loop (``xaer.training.train``) with a uniform
buffer, the same replay ratio, batch size, learning start and hyperparameters as the zoo
entry; both agents are then scored by the same deterministic evaluation (mean return of 10
episodes on fixed evaluation seeds). Needs the dev extras (stable-baselines3).

    python -m xaer.commands.bench_evidence --tasks dqn-cartpole,sac-pendulum,td3-pendulum --seeds 0

prints a markdown table, one row per task and seed, and exits non-zero if one of our runs
misses its target (CartPole ≥ 475, Pendulum ≥ −200). With ``--speed`` it instead times
gradient steps (uniform sample of 256 + update) at the paper's network sizes against
Stable-Baselines3's ``train`` on the same spaces.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

EVAL_EPISODES = 10
EVAL_SEED = 10_000  # evaluation episodes use seeds EVAL_SEED + i, never a training seed


@dataclass(frozen=True)
class Task:
    """One evidence check: an environment, a budget, our settings and the zoo's."""

    env_id: str
    algo: str
    steps: int
    target: float
    loop: dict[str, Any]  # TrainConfig fields (replay ratio, learning start, batch, buffer)
    agent: dict[str, Any]  # our agent's hyperparameters (overriding the paper's defaults)
    sb3: dict[str, Any] = field(default_factory=dict)  # the zoo's keyword arguments


TASKS: dict[str, Task] = {
    # rl-baselines3-zoo dqn.yml, CartPole-v1 (5e4 steps; 128 gradient steps every 256 steps).
    "dqn-cartpole": Task(
        "CartPole-v1", "dqn", 50_000, 475.0,
        loop={"buffer_size": 100_000, "learning_starts": 1_000, "batch_size": 64,
              "train_every": 256, "gradient_steps": 128},
        agent={"learning_rate": 2.3e-3, "gamma": 0.99, "target_update_interval": 10,
               "epsilon_decay_steps": 8_000, "epsilon_end": 0.04, "max_grad_norm": 10.0,
               "v_min": 0.0, "v_max": 100.0},
        sb3={"learning_rate": 2.3e-3, "batch_size": 64, "buffer_size": 100_000,
             "learning_starts": 1_000, "gamma": 0.99, "target_update_interval": 10,
             "train_freq": 256, "gradient_steps": 128, "exploration_fraction": 0.16,
             "exploration_final_eps": 0.04, "policy_kwargs": {"net_arch": [256, 256]}},
    ),
    # rl-baselines3-zoo sac.yml, Pendulum-v1 (2e4 steps, lr 1e-3, SB3 defaults otherwise).
    "sac-pendulum": Task(
        "Pendulum-v1", "sac", 20_000, -200.0,
        loop={"buffer_size": 20_000, "learning_starts": 256, "batch_size": 256,
              "train_every": 1, "gradient_steps": 1},
        agent={"gamma": 0.99, "actor_learning_rate": 1e-3, "critic_learning_rate": 1e-3,
               "alpha_learning_rate": 1e-3, "tau": 0.005, "random_steps": 100},
        sb3={"learning_rate": 1e-3, "learning_starts": 100},
    ),
    # rl-baselines3-zoo td3.yml, Pendulum-v1 (2e4 steps, 1e4 random steps, net 400-300).
    "td3-pendulum": Task(
        "Pendulum-v1", "td3", 20_000, -200.0,
        loop={"buffer_size": 20_000, "learning_starts": 10_000, "batch_size": 256,
              "train_every": 1, "gradient_steps": 1},
        agent={"gamma": 0.98, "actor_learning_rate": 1e-3, "critic_learning_rate": 1e-3,
               "tau": 0.005, "random_steps": 10_000, "exploration_noise": 0.1,
               "hidden_sizes": (400, 300), "target_update": "delayed"},  # SB3's, with the actor
        sb3={"gamma": 0.98, "buffer_size": 200_000, "learning_starts": 10_000,
             "learning_rate": 1e-3, "train_freq": 1, "gradient_steps": 1,
             "policy_kwargs": {"net_arch": [400, 300]}, "action_noise_std": 0.1},
    ),
}


def evaluate(policy: Callable[[np.ndarray], np.ndarray], env_id: str,
             episodes: int = EVAL_EPISODES) -> np.ndarray:
    """Returns of ``episodes`` episodes of a deterministic ``policy`` (batch of 1 obs → action)."""
    env = gym.make(env_id)
    returns = np.zeros(episodes)
    for i in range(episodes):
        obs, _ = env.reset(seed=EVAL_SEED + i)
        done = False
        while not done:
            action = policy(obs[None])[0]
            obs, reward, terminated, truncated, _ = env.step(action)
            returns[i] += float(reward)
            done = terminated or truncated
    env.close()
    return returns


def run_ours(name: str, seed: int, run_root: Path, threads: int | None = 1,
             precision: str = "fp32") -> dict[str, float]:
    """Train our agent on task ``name`` through ``xaer.training.train``; evaluate it.
    ``precision`` is the DQN learner's (ignored by TD3 and SAC)."""
    from xaer.agents import make_agent
    from xaer.training import checkpoints, runs
    from xaer.training.config import TrainConfig, resolved_field
    from xaer.training.train import train

    task = TASKS[name]
    config = TrainConfig(
        env_id=task.env_id, algo=task.algo, variant="uniform", seed=seed,
        total_steps=task.steps, num_envs=1, threads=threads, tensorboard=False, progress=False,
        log_interval=task.steps, checkpoint_interval=10 * task.steps,
        agent={**task.agent, **({"precision": precision} if task.algo == "dqn" else {})},
        **task.loop,
    )
    start = time.perf_counter()
    run_dir = train(config, run_root / f"{name}-seed{seed}")
    seconds = time.perf_counter() - start
    checkpoint = checkpoints.load_checkpoint(run_dir)
    resolved = TrainConfig.from_dict(checkpoint["config"])
    env = gym.make(task.env_id)
    agent = make_agent(resolved_field(resolved.algo, "algo"), env.observation_space,
                       env.action_space, seed=seed, **resolved.agent)
    agent.load_state_dict(checkpoint["agent"])
    returns = evaluate(lambda obs: agent.act(obs, task.steps, deterministic=True), task.env_id)
    episodes = runs.read_episodes(run_dir, labels=False).returns
    return {"eval_mean": float(returns.mean()), "eval_std": float(returns.std()),
            "train_last10": float(np.mean(episodes[-10:])), "seconds": seconds}


def run_sb3(name: str, seed: int, threads: int | None = 1) -> dict[str, float]:
    """Train Stable-Baselines3's agent with the zoo's settings for the same budget and seed."""
    import stable_baselines3 as sb3
    import torch

    if threads is not None:
        torch.set_num_threads(threads)
    task = TASKS[name]
    kwargs = dict(task.sb3)
    env = gym.make(task.env_id)
    noise_std = kwargs.pop("action_noise_std", None)
    if noise_std is not None:
        space = env.action_space
        if not isinstance(space, gym.spaces.Box):
            raise TypeError(f"{name}: action noise needs a Box action space, got {space}")
        dim = space.shape[0]
        kwargs["action_noise"] = sb3.common.noise.NormalActionNoise(
            np.zeros(dim), noise_std * np.ones(dim))
    model_class = {"dqn": sb3.DQN, "sac": sb3.SAC, "td3": sb3.TD3}[task.algo]
    model = model_class("MlpPolicy", env, seed=seed, device="cpu", verbose=0, **kwargs)
    start = time.perf_counter()
    model.learn(task.steps)
    seconds = time.perf_counter() - start
    episodes = [info["r"] for info in model.ep_info_buffer]
    returns = evaluate(lambda obs: model.predict(obs, deterministic=True)[0], task.env_id)
    return {"eval_mean": float(returns.mean()), "eval_std": float(returns.std()),
            "train_last10": float(np.mean(episodes[-10:])), "seconds": seconds}


def compare(name: str, seed: int, run_root: Path, threads: int | None = 1,
            precision: str = "fp32") -> dict[str, Any]:
    """Ours and Stable-Baselines3 on one task and seed, in the same process."""
    return {"task": name, "seed": seed, "steps": TASKS[name].steps,
            "target": TASKS[name].target,
            "xaer": run_ours(name, seed, run_root, threads, precision),
            "sb3": run_sb3(name, seed, threads)}


def table(rows: Sequence[dict[str, Any]]) -> str:
    """Markdown: evaluation return (mean ± std over 10 episodes), last 10 training episodes,
    wall time, for xaer and Stable-Baselines3."""
    lines = [
        "| task | seed | steps | target | xaer eval | SB3 eval | xaer last 10 train | "
        "SB3 last 10 train | xaer s | SB3 s |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        x, s = r["xaer"], r["sb3"]
        lines.append(
            f"| {r['task']} | {r['seed']} | {r['steps']:,} | {r['target']:g} | "
            f"{x['eval_mean']:.1f} ± {x['eval_std']:.1f} | {s['eval_mean']:.1f} ± "
            f"{s['eval_std']:.1f} | {x['train_last10']:.1f} | {s['train_last10']:.1f} | "
            f"{x['seconds']:.0f} | {s['seconds']:.0f} |"
        )
    return "\n".join(lines)


class _SpacesOnly(gym.Env):
    """An environment that only declares spaces: Stable-Baselines3 needs one to build a model."""

    def __init__(self, observation_space: gym.Space, action_space: gym.Space) -> None:
        self.observation_space, self.action_space = observation_space, action_space

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        return self.observation_space.sample(), {}

    def step(self, action):
        return self.observation_space.sample(), 0.0, False, False, {}


SPEED_CASES: dict[str, tuple[str, dict[str, Any], dict[str, Any] | None]] = {
    # name: (algo, our options, Stable-Baselines3 options or None for no SB3 row); spaces of
    # GridDrive / GraphDrive.
    "dqn (dueling, double, C51)": ("dqn", {}, {}),
    "dqn (dueling, double, C51), bf16": ("dqn", {"precision": "bf16"}, None),
    "dqn (plain)": ("dqn", {"dueling": False, "double_q": False, "distributional": False,
                            "max_grad_norm": 10.0}, None),
    "td3": ("td3", {}, {}),
    "sac": ("sac", {}, {}),
}


def learner_speed(steps: int = 50, repeats: int = 3, threads: int = 1) -> list[dict[str, Any]]:
    """Gradient steps per second (uniform sample of 256 + one update) at the paper's network
    sizes, ours against Stable-Baselines3's ``train`` on the same spaces, interleaved; the
    median of ``repeats`` timings of ``steps`` steps each."""
    import stable_baselines3 as sb3
    import torch
    from stable_baselines3.common.logger import configure

    from xaer.agents import make_agent
    from xaer.replay import ReplayBuffer

    torch.set_num_threads(threads)
    grid = (gym.spaces.Box(0.0, 1.0, (494,), np.float32), gym.spaces.Discrete(48))
    graph = (gym.spaces.Box(-1.0, 1.0, (136,), np.float32),
             gym.spaces.Box(-1.0, 1.0, (2,), np.float32))
    nets = {"dqn": [256, 256], "td3": [400, 300], "sac": [256, 256]}
    rng = np.random.default_rng(0)
    size = 2**14
    timers: dict[str, Callable[[], None]] = {}
    for name, (algo, ours, theirs) in SPEED_CASES.items():
        obs_space, act_space = grid if algo == "dqn" else graph
        obs = rng.random((size, obs_space.shape[0]), dtype=np.float32)
        if isinstance(act_space, gym.spaces.Discrete):  # dqn's, on GridDrive
            actions = rng.integers(0, act_space.n, size)
        else:
            actions = rng.uniform(-1, 1, (size, 2)).astype(np.float32)
        rewards = rng.random(size, dtype=np.float32)
        dones = rng.random(size) < 0.05
        agent = make_agent(algo, obs_space, act_space, **ours)
        buffer = ReplayBuffer(obs_space, act_space, size, seed=0)
        buffer.add(obs, actions, rewards, obs[::-1], dones)

        def ours_step(agent=agent, buffer=buffer) -> None:
            for _ in range(steps):
                agent.learn(buffer.sample(256), 10**6)

        timers[f"xaer {name}"] = ours_step
        if theirs is None:
            continue
        model_class = {"dqn": sb3.DQN, "td3": sb3.TD3, "sac": sb3.SAC}[algo]
        model = model_class("MlpPolicy", _SpacesOnly(obs_space, act_space), buffer_size=size,
                            batch_size=256, device="cpu", seed=0,
                            policy_kwargs={"net_arch": nets[algo]}, **theirs)
        model.set_logger(configure(None, [""]))
        rb = model.replay_buffer
        rb.observations[:, 0] = obs
        rb.next_observations[:, 0] = obs[::-1]
        rb.actions[:, 0] = actions.reshape(size, -1)
        rb.rewards[:, 0], rb.dones[:, 0], rb.full = rewards, dones, True

        def sb3_step(model=model) -> None:
            model.train(gradient_steps=steps, batch_size=256)

        timers[f"SB3 {algo}"] = sb3_step
    timings: dict[str, list[float]] = {k: [] for k in timers}
    for fn in timers.values():
        fn()  # warm-up
    for _ in range(repeats):
        for key, fn in timers.items():
            start = time.perf_counter()
            fn()
            timings[key].append(steps / (time.perf_counter() - start))
    return [{"case": k, "steps_per_s": float(np.median(v))} for k, v in timings.items()]
