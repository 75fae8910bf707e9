"""``xaer bench env``: environment steps per second under random actions, resets included,
for the single env (``gymnasium.make``) and the vector env (``gymnasium.make_vec``) at
several ``num_envs``, compared with reference figures of docs/design.md."""

from __future__ import annotations

import statistics
import time
from collections.abc import Sequence
from typing import Any, NamedTuple

import gymnasium as gym
import numpy as np

import xaer  # noqa: F401  (registers the xaer/ ids)

#: Steps/s of the paper's public code with resets (docs/design.md; not measured by this command).
REFERENCE = {
    "xaer/GridDrive-Easy-v0": 1_978,
    "xaer/GridDrive-Medium-v0": 2_333,
    "xaer/GridDrive-Hard-v0": 254,
    "xaer/GraphDrive-Easy-v0": 2_290,
    "xaer/GraphDrive-Medium-v0": 1_867,
    "xaer/GraphDrive-Hard-v0": 1_868,
}
# the sparse tasks share the dense ones' dynamics; the reference measured only the dense
REFERENCE.update({k.replace("-v0", "-Sparse-v0"): v for k, v in REFERENCE.items()
                  if k.startswith("xaer/GraphDrive")})
#: Acceptance targets: single env >= this multiple of the reference, per family (issues 2, 3).
SINGLE_TARGETS = {"xaer/GridDrive": 10.0, "xaer/GraphDrive": 5.0}
#: (env id, num_envs, steps/s) the vector env must reach.
VECTOR_TARGETS = (("xaer/GridDrive-Hard-v0", 1024, 1_000_000),
                  ("xaer/GraphDrive-Hard-v0", 1024, 200_000))
ACTION_BLOCK = 4096


def _random_actions(space: gym.Space, count: int, rng: np.random.Generator) -> np.ndarray:
    """``count`` uniform random actions of a (single or batched) action space, stacked."""
    if isinstance(space, gym.spaces.Discrete):
        return space.start + rng.integers(space.n, size=count)
    if isinstance(space, gym.spaces.MultiDiscrete):
        return space.start + rng.integers(space.nvec, size=(count, *space.shape))
    if isinstance(space, gym.spaces.Box):
        low, high = np.broadcast_arrays(space.low, space.high)
        return rng.uniform(low, high, size=(count, *space.shape)).astype(space.dtype)
    raise TypeError(f"bench env draws Discrete, MultiDiscrete and Box actions, not {space}")


class Rate(NamedTuple):
    """A throughput measured two ways."""

    wall: float  #: steps per wall-clock second (the metric of docs/design.md)
    cpu: float  #: steps per CPU-second of this process (less sensitive to other load)


class _Clock:
    def __init__(self) -> None:
        self.wall, self.cpu = time.perf_counter(), time.process_time()

    def elapsed(self) -> tuple[float, float]:
        return time.perf_counter() - self.wall, max(time.process_time() - self.cpu, 1e-9)


def measure_single(env_id: str, seconds: float = 0.5, seed: int = 0) -> Rate:
    """Steps/s of ``gymnasium.make(env_id)`` under random actions, resets included."""
    env = gym.make(env_id)
    rng = np.random.default_rng(seed)
    env.reset(seed=seed)
    actions = _random_actions(env.action_space, ACTION_BLOCK, rng)
    for a in actions[:64]:  # warm-up (compilation, first-call checks)
        _, _, terminated, truncated, _ = env.step(a)
        if terminated or truncated:
            env.reset()
    steps, clock = 0, _Clock()
    while True:
        for a in actions:
            _, _, terminated, truncated, _ = env.step(a)
            if terminated or truncated:
                env.reset()
        steps += len(actions)
        wall, cpu = clock.elapsed()
        if wall >= seconds:
            break
    env.close()
    return Rate(steps / wall, steps / cpu)


def measure_vector(env_id: str, num_envs: int, seconds: float = 0.5, seed: int = 0) -> Rate:
    """Env steps/s (``num_envs`` per call) of the vector env, autoreset included."""
    env = gym.make_vec(env_id, num_envs=num_envs, vectorization_mode="vector_entry_point")
    rng = np.random.default_rng(seed)
    env.reset(seed=seed)
    block = max(8, ACTION_BLOCK // num_envs)
    actions = _random_actions(env.single_action_space, block * num_envs, rng)
    actions = actions.reshape(block, num_envs, *actions.shape[1:])
    for a in actions[:4]:
        env.step(a)
    calls, clock = 0, _Clock()
    while True:
        for a in actions:
            env.step(a)
        calls += len(actions)
        wall, cpu = clock.elapsed()
        if wall >= seconds:
            break
    env.close()
    return Rate(calls * num_envs / wall, calls * num_envs / cpu)


def _median(fn: Any, repeats: int, *args: Any) -> tuple[float | str, float | str]:
    try:
        rates = [fn(*args) for _ in range(repeats)]
    except Exception as exc:  # an env that cannot be built or stepped is reported, not fatal
        failure = f"unavailable: {type(exc).__name__}: {exc}"
        return failure, failure
    return statistics.median(r.wall for r in rates), statistics.median(r.cpu for r in rates)


def run_bench(
    env_ids: Sequence[str], num_envs: Sequence[int], seconds: float = 0.5, repeats: int = 3
) -> list[dict[str, Any]]:
    """Median steps/s over ``repeats`` runs of ``seconds`` each, per env id: ``single`` and
    ``vector`` ({num_envs: steps/s}) per wall-clock second, ``single_cpu`` and ``vector_cpu``
    per CPU-second; a failure is a string ``"unavailable: ..."``."""
    rows = []
    for env_id in env_ids:
        row: dict[str, Any] = {"env": env_id, "reference": REFERENCE.get(env_id)}
        row["single"], row["single_cpu"] = _median(measure_single, repeats, env_id, seconds)
        row["vector"], row["vector_cpu"] = {}, {}
        for n in num_envs:
            row["vector"][n], row["vector_cpu"][n] = _median(
                measure_vector, repeats, env_id, n, seconds
            )
        rows.append(row)
    return rows


def _cell(value: float | str) -> str:
    return f"{value:,.0f}" if isinstance(value, float) else "n/a"


def _ratio(value: float | str, reference: int | None) -> str:
    if not isinstance(value, float) or reference is None:
        return "-"
    return f"{value / reference:,.1f}x"


def format_table(rows: list[dict[str, Any]], num_envs: Sequence[int]) -> str:
    """A markdown table of the results (wall-clock steps/s), with ratios to the docs/design.md
    reference and, last, the single and largest vector figures per CPU-second."""
    last = num_envs[-1]
    head = ["env", "single steps/s", "vs ref"]
    head += [f"vector n={n}" for n in num_envs]
    head += [f"n={last} vs ref", "reference (reference)", "single /CPU-s", f"n={last} /CPU-s"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for row in rows:
        ref = row["reference"]
        cells = [row["env"], _cell(row["single"]), _ratio(row["single"], ref)]
        cells += [_cell(row["vector"][n]) for n in num_envs]
        cells += [_ratio(row["vector"][last], ref), f"{ref:,}" if ref else "-"]
        cells += [_cell(row.get("single_cpu", "")), _cell(row.get("vector_cpu", {}).get(last, ""))]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def _per_cpu(value: Any) -> str:
    return f" (per CPU-second: {value:,.0f})" if isinstance(value, float) else ""


def check_targets(rows: list[dict[str, Any]]) -> list[str]:
    """Lines saying whether each acceptance target was met in this run (wall clock)."""
    lines = []
    for row in rows:
        ref, single = row["reference"], row["single"]
        factor = next((f for p, f in SINGLE_TARGETS.items() if row["env"].startswith(p)), None)
        if factor and ref and isinstance(single, float):
            met = single >= factor * ref
            lines.append(
                f"{'met ' if met else 'MISS'} {row['env']} single >= {factor:.0f}x "
                f"reference ({factor * ref:,.0f}): {single:,.0f}"
                + _per_cpu(row.get("single_cpu"))
            )
        for env_id, n, target in VECTOR_TARGETS:
            value = row["vector"].get(n)
            if row["env"] == env_id and isinstance(value, float):
                met = value >= target
                lines.append(
                    f"{'met ' if met else 'MISS'} {env_id} vector n={n} >= {target:,}: "
                    f"{value:,.0f}" + _per_cpu(row.get("vector_cpu", {}).get(n))
                )
    return lines
