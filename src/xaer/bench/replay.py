"""``xaer bench replay``: add throughput and sample+update cycles of our buffers against
cpprb's PrioritizedReplayBuffer and a plain NumPy uniform ring buffer, in the same run.

Every implementation is measured in interleaved rounds (the order rotates each round) and
the median of the rounds is reported, so machine load hits all of them alike; ratios are
to cpprb PER measured in the same run."""

from __future__ import annotations

import functools
import statistics
import time
from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np

from xaer.replay import PrioritizedReplayBuffer, ReplayBuffer, SSETReplayBuffer, XAReplayBuffer
from xaer.replay.clustered import ClusteredReplay
from xaer.replay.sset import sset_options

CHUNK = 64
BATCH = 256


class NumpyRing:
    """The floor: a uniform ring buffer of preallocated NumPy arrays, nothing else."""

    def __init__(self, capacity: int, obs_dim: int) -> None:
        self.n, self.pos, self.size = capacity, 0, 0
        self.obs = np.zeros((capacity, obs_dim), np.float32)
        self.next_obs = np.zeros((capacity, obs_dim), np.float32)
        self.action = np.zeros(capacity, np.int64)
        self.reward = np.zeros(capacity, np.float32)
        self.done = np.zeros(capacity, np.bool_)
        self.rng = np.random.default_rng(0)

    def add(self, obs, action, reward, next_obs, done) -> None:
        idx = (self.pos + np.arange(obs.shape[0])) % self.n
        self.obs[idx], self.next_obs[idx], self.action[idx] = obs, next_obs, action
        self.reward[idx], self.done[idx] = reward, done
        self.pos = (self.pos + obs.shape[0]) % self.n
        self.size = min(self.n, self.size + obs.shape[0])

    def sample(self, b: int) -> tuple:
        i = self.rng.integers(0, self.size, b)
        return (self.obs.take(i, 0), self.action.take(i), self.reward.take(i),
                self.next_obs.take(i, 0), self.done.take(i))


def skewed_masks(rng: np.random.Generator, n: int, n_labels: int) -> np.ndarray:
    """Bit masks with Zipf-like label frequencies (label i ∝ 1/(i+1)^1.2); a quarter of
    the transitions carry a second label, as tickets with several arguments do."""
    p = 1.0 / np.arange(1, n_labels + 1) ** 1.2
    p /= p.sum()
    first = rng.choice(n_labels, n, p=p)
    second = rng.choice(n_labels, n, p=p)
    masks = np.uint64(1) << first.astype(np.uint64)
    extra = rng.random(n) < 0.25
    masks[extra] |= np.uint64(1) << second[extra].astype(np.uint64)
    return masks


def _timed(fn: Callable[[], int], seconds: float) -> float:
    """Units of work per second of ``fn`` (returns units per call) over ``seconds``."""
    done, start = 0, time.perf_counter()
    while True:
        done += fn()
        elapsed = time.perf_counter() - start
        if elapsed >= seconds:
            return done / elapsed


# CHUNK transitions: (obs, actions, rewards, next_obs, dones, explanation masks).
Chunk = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]
# An implementation under test: (add one chunk by its index, one sample(+update) cycle).
Implementation = tuple[Callable[[int], None], Callable[[], object]]
OurBuffer = ReplayBuffer | ClusteredReplay | SSETReplayBuffer


def _implementations(capacity: int, obs_dim: int, n_labels: int, chunks: list[Chunk]
                     ) -> tuple[dict[str, Implementation], dict[str, OurBuffer]]:
    """name -> (add one chunk, one sample(+update) cycle), all filled to steady state, and
    name -> buffer of xaer's own."""
    import cpprb

    obs_space = gym.spaces.Box(-1.0, 1.0, (obs_dim,), np.float32)
    act_space = gym.spaces.Discrete(48)
    labels = tuple(f"label_{i}" for i in range(n_labels))
    rng = np.random.default_rng(1)
    td = rng.normal(size=BATCH)
    impls: dict[str, Implementation] = {}

    floor = NumpyRing(capacity, obs_dim)
    impls["NumPy uniform ring (floor)"] = (
        lambda i: floor.add(*chunks[i][:5]), lambda: floor.sample(BATCH))

    peer = cpprb.PrioritizedReplayBuffer(
        capacity, {"obs": {"shape": obs_dim}, "act": {"dtype": np.int64}, "rew": {},
                   "next_obs": {"shape": obs_dim}, "done": {}}, alpha=0.6)

    def peer_add(i: int) -> None:
        o, a, r, no, d, _ = chunks[i]
        peer.add(obs=o, act=a, rew=r, next_obs=no, done=d)

    def peer_cycle() -> None:
        s = peer.sample(BATCH, beta=0.4)
        peer.update_priorities(s["indexes"], np.abs(td) + 1e-6)

    impls["cpprb PrioritizedReplayBuffer"] = (peer_add, peer_cycle)

    ours: dict[str, OurBuffer] = {
        "xaer ReplayBuffer (uniform)": ReplayBuffer(obs_space, act_space, capacity, seed=0),
        "xaer PrioritizedReplayBuffer": PrioritizedReplayBuffer(obs_space, act_space, capacity,
                                                                seed=0),
        f"xaer XAReplayBuffer why, {n_labels} clusters": XAReplayBuffer(
            obs_space, act_space, capacity, scheme="why", labels=labels, seed=0),
        f"xaer XAReplayBuffer how+why, {2 * n_labels} clusters": XAReplayBuffer(
            obs_space, act_space, capacity, scheme="how+why", labels=labels, seed=0),
    }
    events = labels[-min(3, n_labels):]  # the rarest labels, one event table each
    for name, per in (("SSET", False), ("SSET+PER", True)):
        ours[f"xaer {name}, {len(events)} event tables"] = SSETReplayBuffer(
            obs_space, act_space, capacity, sset_options(sset_events=events, sset_per=per),
            labels=labels, seed=0)
    for name, buf in ours.items():
        def add(i: int, buf: OurBuffer = buf) -> None:
            buf.add(*chunks[i][:5], explanations=chunks[i][5])

        def cycle(buf: OurBuffer = buf) -> None:
            batch = buf.sample(min(BATCH, len(buf)))  # tiny smoke-test buffers hold less
            buf.update_priorities(batch.indices, td[: batch.indices.shape[0]])

        impls[name] = (add, cycle)
    fill = capacity + capacity // 4
    for add_chunk, _ in impls.values():
        for j in range(fill // CHUNK):
            add_chunk(j % len(chunks))
    return impls, ours


def run(capacity: int, obs_dim: int, n_labels: int, rounds: int, seconds: float
        ) -> dict[str, Any]:
    """Median add rate (transitions/s) and cycle rate (cycles/s) of each implementation."""
    rng = np.random.default_rng(0)
    masks = skewed_masks(rng, 16 * CHUNK, n_labels)
    chunks: list[Chunk] = []
    for j in range(16):
        o = rng.random((CHUNK, obs_dim), dtype=np.float32)
        chunks.append((o, rng.integers(0, 48, CHUNK), rng.random(CHUNK).astype(np.float32),
                       np.roll(o, 1, axis=0), rng.random(CHUNK) < 0.05,
                       masks[j * CHUNK:(j + 1) * CHUNK]))
    impls, buffers = _implementations(capacity, obs_dim, n_labels, chunks)
    names = list(impls)
    adds: dict[str, list[float]] = {n: [] for n in names}
    cycles: dict[str, list[float]] = {n: [] for n in names}
    counter = [0]

    def add_one(add: Callable[[int], None]) -> int:
        counter[0] += 1
        add(counter[0] % len(chunks))
        return CHUNK

    def cycle_one(cycle: Callable[[], object]) -> int:
        cycle()
        return 1

    for r in range(rounds):
        order = names[r % len(names):] + names[: r % len(names)]
        for name in order:
            add, cycle = impls[name]
            adds[name].append(_timed(functools.partial(add_one, add), seconds))
            cycles[name].append(_timed(functools.partial(cycle_one, cycle), seconds))
    rows: dict[str, dict[str, float]] = {}
    result = {"capacity": capacity, "rows": rows}
    peer = "cpprb PrioritizedReplayBuffer"
    add_ref, cyc_ref = statistics.median(adds[peer]), statistics.median(cycles[peer])
    for name in names:
        a, c = statistics.median(adds[name]), statistics.median(cycles[name])
        row = {"add_per_s": a, "cycles_per_s": c, "add_ratio": a / add_ref,
               "cycle_ratio": c / cyc_ref}
        if name in buffers:
            buf = buffers[name]
            row["memory_ratio"] = buf.nbytes() / buf.stored_nbytes()
        rows[name] = row
    return result


def format_table(result: dict) -> str:
    """A markdown table of one capacity's results."""
    lines = [f"capacity 2^{int(np.log2(result['capacity']))} = {result['capacity']}", "",
             "| buffer | add, transitions/s | × cpprb | sample+update cycles/s | × cpprb "
             "| memory / stored |",
             "|---|---|---|---|---|---|"]
    for name, row in result["rows"].items():
        mem = f"{row['memory_ratio']:.3f}" if "memory_ratio" in row else ""
        lines.append(f"| {name} | {row['add_per_s']:,.0f} | {row['add_ratio']:.2f} | "
                     f"{row['cycles_per_s']:,.0f} | {row['cycle_ratio']:.2f} | {mem} |")
    return "\n".join(lines)
