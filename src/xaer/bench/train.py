"""``xaer bench train``: training throughput, the learners against the matmul roofline, and
Stable-Baselines3 at the same replay ratio.

Per case (algorithm × preset, HOW+WHY on GridDrive-Medium for DQN, GraphDrive-Medium for SAC
and TD3), in one run: the environment steps per second of a whole ``xaer train`` loop
(collection, inference, buffer, gradient steps) once learning has started; the gradient
steps per second of the learner alone on a fixed batch; the FLOPs of one gradient step,
counted from the networks' shapes (``xaer.bench.roofline``); the rate of bare matrix
products of exactly those shapes in the same thread count; their ratio, the learner's
efficiency; a paper-budget (4·10⁷ steps) run's projected wall time; and the ratio to
Stable-Baselines3's DQN, SAC or TD3 at one gradient step of 256 per 64 env steps. Each case
names its precision (fp32 or bf16), and the output starts with the CPU it ran on: its model,
instruction-set levels, whether it runs bf16 natively, torch's kernel level and threads.
"""

from __future__ import annotations

import tempfile
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

PAPER_STEPS = 40_000_000
TASKS = {"dqn": "xaer/GridDrive-Medium-v0", "sac": "xaer/GraphDrive-Medium-v0",
         "td3": "xaer/GraphDrive-Medium-v0"}
NAMES = {"dqn": "XADQN", "sac": "XASAC", "td3": "XATD3"}
SB3_NAMES = {"dqn": "SB3 DQN", "sac": "SB3 SAC", "td3": "SB3 TD3"}
PRESETS = ("modern", "paper")
# Further cases over a preset's network, by --extra name: (label, agent options, algorithms).
EXTRAS: dict[str, tuple[str, dict[str, Any], tuple[str, ...]]] = {
    "bf16": ("bf16", {"precision": "bf16"}, ("dqn", "sac", "td3")),
    "expected": ("expected-value head", {"distributional": False}, ("dqn",))}


@dataclass(frozen=True)
class Case:
    """One xaer case: ``algo`` under ``preset``, with ``agent`` options over the preset's."""

    algo: str
    preset: str
    label: str = ""
    agent: tuple[tuple[str, Any], ...] = ()

    @property
    def precision(self) -> str:
        return dict(self.agent).get("precision", "fp32")

    @property
    def name(self) -> str:
        extra = f", {self.label}" if self.label else ""
        return f"{NAMES[self.algo]} HOW+WHY, {self.preset}{extra}"

    def config(self, steps: int, learning_starts: int, num_envs: int | None,
               threads: int | None, seed: int = 0) -> Any:
        """The resolved ``TrainConfig`` of a run of this case."""
        from xaer.training.config import TrainConfig, resolve

        return resolve(TrainConfig(
            env_id=TASKS[self.algo], algo=self.algo, variant="how+why", seed=seed,
            preset=self.preset, num_envs=num_envs, total_steps=steps,
            learning_starts=learning_starts, threads=threads, tensorboard=False,
            progress=False, agent=dict(self.agent), checkpoint_interval=10 * steps,
        ), self.algo, warn=False)


MATMUL_OPS = frozenset({"aten::mm", "aten::addmm", "aten::bmm", "aten::baddbmm"})


@dataclass(frozen=True)
class LearnerProfile:
    """Where a learner step's time goes (torch profiler, self CPU time of each operator):
    the share in matrix products and their GFLOP/s inside the step, and the top operators."""

    matmul_share: float
    matmul_gflops_in_step: float
    top_ops: tuple[tuple[str, float], ...]


@dataclass(frozen=True)
class Measurement:
    """One case's figures (the peer's have no learner or roofline figures: None), in
    ``precision``, the learner's (SB3 runs fp32)."""

    name: str
    algo: str
    preset: str | None
    env_id: str
    threads: int | None
    env_steps_per_s: float
    grad_steps_per_s: float
    learner_grad_steps_per_s: float | None = None
    gflop_per_grad_step: float | None = None
    learner_gflops: float | None = None
    matmul_gflops: float | None = None
    efficiency: float | None = None
    vs_sb3: float | None = None
    profile: LearnerProfile | None = None
    precision: str = "fp32"

    @property
    def hours_per_4e7(self) -> float:
        """A paper-budget run's projected wall time at ``env_steps_per_s``."""
        return PAPER_STEPS / self.env_steps_per_s / 3600

    def as_dict(self) -> dict[str, Any]:
        return {**asdict(self), "hours_per_4e7": self.hours_per_4e7}


def time_loop(config: Any) -> tuple[int, float]:
    """Env steps and seconds of ``xaer train`` on ``config`` once learning has started: the
    clock runs from the first loop step at or past ``learning_starts`` to the last, so
    start-up and the final checkpoint are not timed."""
    from xaer.training.train import train

    marks: list[tuple[int, float]] = []

    def clock(record: Any) -> None:
        if record.steps >= config.learning_starts:
            marks.append((record.steps, time.perf_counter()))

    with tempfile.TemporaryDirectory() as tmp:
        train(config, Path(tmp) / "run", callback=clock)
    (s0, t0), (s1, t1) = marks[0], marks[-1]
    return s1 - s0, t1 - t0


def profile_learner(agent: Any, batch: dict[str, Any], gflop: float, steps: int = 20,
                    top: int = 8) -> LearnerProfile:
    """Profile ``steps`` gradient steps of ``agent`` on ``batch`` (``gflop`` each)."""
    from torch.profiler import ProfilerActivity, profile

    with profile(activities=[ProfilerActivity.CPU]) as prof:
        for _ in range(steps):
            agent.learn(batch, 10**6)
    times = {e.key: e.self_cpu_time_total for e in prof.key_averages()}  # microseconds
    total = sum(times.values())
    matmul = sum(t for key, t in times.items() if key in MATMUL_OPS)
    ranked = sorted(times.items(), key=lambda item: -item[1])[:top]
    return LearnerProfile(matmul / total, gflop * steps / (matmul * 1e-6),
                          tuple((key, t / total) for key, t in ranked))


def learner_figures(config: Any, repeats: int = 30, profile: bool = False
                    ) -> tuple[float, float, float, float, LearnerProfile | None]:
    """Gradient steps/s of the learner alone on a fixed batch (the loop's flush of denormals
    on), GFLOP of one step, and the GFLOP/s of bare products of its shapes in the same
    precision and threads; with ``profile``, where the step's time goes."""
    import gymnasium as gym
    import numpy as np
    import torch

    import xaer  # noqa: F401 - registers the xaer/ ids
    from xaer.agents import make_agent
    from xaer.bench.roofline import gflop_per_step, matmul_rate, step_products
    from xaer.training.loop import flush_denormals

    if config.threads is not None:
        torch.set_num_threads(config.threads)
    env = gym.make(config.env_id)
    agent = make_agent(config.algo, env.observation_space, env.action_space, seed=0,
                       **config.agent)
    size = config.batch_size
    rng = np.random.default_rng(0)
    obs = np.stack([env.observation_space.sample() for _ in range(2 * size)])
    batch = {"obs": obs[:size], "next_obs": obs[size:],
             "action": np.stack([env.action_space.sample() for _ in range(size)]),
             "reward": rng.random(size).astype(np.float32),
             "terminated": np.zeros(size, np.float32), "weights": np.ones(size, np.float32)}
    env.close()
    step = 10**6  # past every exploration warm-up
    with flush_denormals():
        for _ in range(3):
            agent.learn(batch, step)
        start = time.perf_counter()
        for _ in range(repeats):
            agent.learn(batch, step)
        rate = repeats / (time.perf_counter() - start)
        products = step_products(agent)
        gflop = gflop_per_step(products)
        found = profile_learner(agent, batch, gflop) if profile else None
        bf16 = agent.config.get("precision") == "bf16"
        roof = matmul_rate(products, torch.bfloat16 if bf16 else torch.float32)
    return rate, gflop, rate * gflop, roof, found


def measure_case(case: Case, steps: int, learning_starts: int, num_envs: int | None,
                 threads: int | None, profile: bool = False) -> Measurement:
    """The loop's and the learner's figures of one case."""
    config = case.config(learning_starts + steps, learning_starts, num_envs, threads)
    env_steps, seconds = time_loop(config)
    rate = env_steps / seconds
    learner_rate, gflop, learner_gflops, roof, found = learner_figures(config, profile=profile)
    return Measurement(case.name, case.algo, case.preset, config.env_id, threads, rate,
                       rate * config.gradient_steps / config.train_every, learner_rate,
                       gflop, learner_gflops, roof, learner_gflops / roof, profile=found,
                       precision=config.agent.get("precision", "fp32"))


def time_sb3(algo: str, steps: int, learning_starts: int, threads: int | None,
             seed: int = 0) -> Measurement:
    """Stable-Baselines3's ``algo`` on the same task and replay ratio, ``steps`` env steps
    timed after ``learning_starts``."""
    import gymnasium as gym
    import torch
    from stable_baselines3 import DQN, SAC, TD3
    from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm

    import xaer  # noqa: F401 - registers the xaer/ ids

    if threads is not None:
        torch.set_num_threads(threads)
    env_id = TASKS[algo]
    env = gym.make(env_id)
    common: dict[str, Any] = {"buffer_size": 2**14, "learning_starts": learning_starts,
                              "batch_size": 256, "train_freq": 64, "gradient_steps": 1,
                              "seed": seed, "device": "cpu", "verbose": 0}
    model: OffPolicyAlgorithm
    if algo == "dqn":
        model = DQN("MlpPolicy", env, learning_rate=5e-4, gamma=0.99,
                    target_update_interval=500, exploration_initial_eps=1.0,
                    exploration_final_eps=0.02,
                    exploration_fraction=min(1.0, 10_000 / (learning_starts + steps)),
                    policy_kwargs={"net_arch": [256, 256]}, **common)
    elif algo == "sac":
        model = SAC("MlpPolicy", env, learning_rate=3e-4, gamma=0.999, tau=1e-4,
                    policy_kwargs={"net_arch": [256, 256]}, **common)
    else:
        model = TD3("MlpPolicy", env, learning_rate=1e-3, gamma=0.999, tau=1e-4,
                    policy_kwargs={"net_arch": [400, 300]}, **common)
    model.learn(total_timesteps=learning_starts)
    start = time.perf_counter()
    model.learn(total_timesteps=steps, reset_num_timesteps=False)
    seconds = time.perf_counter() - start
    env.close()
    return Measurement(SB3_NAMES[algo], algo, None, env_id, threads, steps / seconds,
                       steps / seconds / 64)


def cases_of(algos: Sequence[str], presets: Sequence[str], extras: Sequence[str]
             ) -> list[Case]:
    """Every algorithm under every preset, and under each preset the ``extras`` cases that
    apply to the algorithm."""
    cases = []
    for algo in algos:
        for preset in presets:
            cases.append(Case(algo, preset))
            cases += [Case(algo, preset, EXTRAS[e][0], tuple(EXTRAS[e][1].items()))
                      for e in extras if algo in EXTRAS[e][2]]
    return cases


def run(algos: Sequence[str], presets: Sequence[str], xaer_steps: int, sb3_steps: int,
        learning_starts: int, num_envs: int | None, threads: int | None, repeats: int = 1,
        extras: Sequence[str] = (), sb3: bool = True, profile: bool = False
        ) -> list[Measurement]:
    """Measure every case and its Stable-Baselines3 peer in this process, ``repeats`` times
    in turn (so a burst of load from other processes hits all alike); each keeps its fastest
    repeat, and its ratio to its peer's fastest."""
    cases = cases_of(algos, presets, extras)
    seen: dict[str, list[Measurement]] = {}
    for _ in range(repeats):
        for case in cases:
            m = measure_case(case, xaer_steps, learning_starts, num_envs, threads, profile)
            seen.setdefault(m.name, []).append(m)
        if sb3:
            for algo in algos:
                m = time_sb3(algo, sb3_steps, learning_starts, threads)
                seen.setdefault(m.name, []).append(m)
    best = {name: max(ms, key=lambda m: m.env_steps_per_s) for name, ms in seen.items()}
    out = []
    for m in best.values():
        peer = best.get(SB3_NAMES[m.algo])
        ratio = None if peer is None else m.env_steps_per_s / peer.env_steps_per_s
        out.append(replace(m, vs_sb3=ratio))
    return out


BF16_EMULATED = ("warning: this CPU has no native bf16 (neither AVX512_BF16 nor AMX), so torch "
                 "emulates it: the bf16 cases run many times slower than fp32, not as they "
                 "would on a bf16-capable CPU")


def cpu_record(threads: int | None) -> dict[str, Any]:
    """The CPU the cases run on: model, instruction-set levels, whether bf16 is native,
    torch's kernel level and the torch threads of the cases (``threads``, else torch's)."""
    import torch

    from xaer.training import provenance

    return {"model": provenance.cpu_model(), "isa": list(provenance.cpu_isa()),
            "native_bf16": provenance.native_bf16(),
            "torch_capability": torch.backends.cpu.get_cpu_capability(),
            "torch_threads": threads if threads is not None else torch.get_num_threads()}


def cpu_line(cpu: dict[str, Any]) -> str:
    """``cpu_record``'s facts in one line."""
    bf16 = "native" if cpu["native_bf16"] else "emulated (no AVX512_BF16 or AMX)"
    return (f"CPU: {cpu['model']}; ISA: {', '.join(cpu['isa']) or 'none known'}; bf16: {bf16}; "
            f"torch kernels: {cpu['torch_capability']}; torch threads: {cpu['torch_threads']}")


def report(measurements: Sequence[Measurement]) -> str:
    """A markdown table of the measurements."""
    def number(value: float | None, digits: int = 0, suffix: str = "") -> str:
        return "-" if value is None else f"{value:,.{digits}f}{suffix}"

    lines = ["| task | implementation | threads | precision | env steps/s | grad steps/s | "
             "learner grad steps/s | GFLOP/step | learner GFLOP/s | matmul GFLOP/s | "
             "efficiency | × SB3 | projected wall time of a 4·10⁷-step run |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for m in measurements:
        lines.append(
            f"| {m.env_id.split('/')[-1]} | {m.name} | {m.threads or 'default'} | "
            f"{m.precision} | "
            f"{number(m.env_steps_per_s)} | {number(m.grad_steps_per_s, 1)} | "
            f"{number(m.learner_grad_steps_per_s, 1)} | {number(m.gflop_per_grad_step, 3)} | "
            f"{number(m.learner_gflops, 1)} | {number(m.matmul_gflops, 1)} | "
            f"{number(None if m.efficiency is None else 100 * m.efficiency, 0, '%')} | "
            f"{number(m.vs_sb3, 2, '×')} | {_duration(m.hours_per_4e7)} |")
    for m in measurements:
        if m.profile is not None:
            ops = ", ".join(f"{name.removeprefix('aten::')} {100 * share:.0f}%"
                            for name, share in m.profile.top_ops)
            lines.append(f"\n{m.name}: matrix products {100 * m.profile.matmul_share:.0f}% of "
                         f"the learner's time at {m.profile.matmul_gflops_in_step:.1f} GFLOP/s; "
                         f"top operators: {ops}")
    return "\n".join(lines)


def _duration(hours: float) -> str:
    return f"{hours:.1f} h" if hours < 48 else f"{hours / 24:.1f} days"
