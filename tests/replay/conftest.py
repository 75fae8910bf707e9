"""Shared fixtures of the replay tests: spaces, random transitions, and an invariant checker
that reads the buffers' internals (trees, rings, slot maps, free bitset, bounds)."""

import math
from types import SimpleNamespace

import gymnasium as gym
import numpy as np
import pytest

OBS = gym.spaces.Box(-1.0, 1.0, (3,), np.float32)
ACT = gym.spaces.Discrete(4)


def transitions(rng, b, reward=None):
    """A batch of ``b`` random transitions (obs, action, reward, next_obs, terminated)."""
    obs = rng.random((b, 3), dtype=np.float32)
    r = rng.random(b).astype(np.float32) if reward is None else np.asarray(reward, np.float32)
    return obs, rng.integers(0, 4, b), r, obs + 1, rng.random(b) < 0.1


def spec_bounds(n, c, xi):
    """S_min, S_max of docs/replay.md, written independently of the library."""
    c = max(c, 1)
    s_min = math.floor(max(1, n / (c * xi)))
    return s_min, math.ceil(min(n, s_min + (xi - 1) * c * s_min))


def check_invariants(buf):
    """Assert every structural invariant of a prioritised/XAER buffer."""
    n_slots = buf.capacity
    state = buf._state
    ctr = state.counters[0]
    clusters = state.clusters
    slot_cluster, slot_pos = state.slots["cluster"], state.slots["position"]
    size, cap, off, head = (clusters[k] for k in ("size", "positions", "offset", "head"))
    pos_slot = state.position_slot
    arena = pos_slot.shape[0]
    regions = sorted((int(off[c]), int(cap[c])) for c in range(size.shape[0]) if cap[c] > 0)
    for (o1, c1), (o2, _) in zip(regions, regions[1:], strict=False):
        assert o1 + c1 <= o2, "cluster regions overlap"
    assert all(o + c <= buf._arena_top <= arena for o, c in regions)
    seen = set()
    total = 0
    for c in range(size.shape[0]):
        n, cp, o, h = int(size[c]), int(cap[c]), int(off[c]), int(head[c])
        assert 0 <= n <= cp
        if cp == 0:
            continue
        base = 2 * o
        st, mt = state.sum_tree, state.min_tree
        ring = [(h + k) % cp for k in range(n)]
        if buf.drop == "lowest_priority":
            assert ring == list(range(n)), "lowest-priority rings stay packed"
        stamps = []
        for k in range(cp):
            leaf, mn = st[base + cp + k], mt[base + cp + k]
            if k in ring:
                slot = int(pos_slot[o + k])
                assert leaf > 0 and mn == leaf
                assert slot_cluster[slot] == c and slot_pos[slot] == k
                assert buf._stamp[slot] >= 0 and slot not in seen
                seen.add(slot)
            else:
                assert leaf == 0.0 and mn == np.inf
        for k in ring:
            stamps.append(int(buf._stamp[pos_slot[o + k]]))
        if buf.drop == "oldest":
            assert stamps == sorted(stamps), "ring not in insertion order"
        for j in range(1, cp):
            assert st[base + j] == st[base + 2 * j] + st[base + 2 * j + 1]
            assert mt[base + j] == min(mt[base + 2 * j], mt[base + 2 * j + 1])
        total += n
    assert total == len(buf) == len(seen)
    assert state.stamp is buf._stamp
    free_bits = state.free_bits
    words = int(ctr["free_words"])
    n_sum = free_bits.shape[0] - words
    bits = np.unpackbits(free_bits[n_sum:].view(np.uint8), bitorder="little").astype(bool)
    summary = np.unpackbits(free_bits[:n_sum].view(np.uint8), bitorder="little").astype(bool)
    free = np.nonzero(bits)[0]
    assert int(ctr["free_count"]) == len(free) and len(free) + total == n_slots
    assert set(free.tolist()) == set(np.nonzero(buf._stamp < 0)[0].tolist())
    assert (summary[:words] == (free_bits[n_sum:] != 0)).all() and not summary[words:].any()
    assert ctr["nonempty"] == int((size > 0).sum())
    if buf.scheme != "per" and buf.eviction == "reference":
        stats = buf.cluster_stats()
        assert (stats["S_min"], stats["S_max"]) == (int(ctr["reference_s_min"]),
                                                    int(ctr["reference_s_max"]))
    elif buf.scheme != "per":
        s_min, s_max = spec_bounds(n_slots, int((size > 0).sum()), buf.xi)
        assert size.max(initial=0) <= s_max
        stats = buf.cluster_stats()
        assert (stats["S_min"], stats["S_max"]) == (s_min, s_max)


def state_equal(a, b):
    """Whether two state_dicts are identical (arrays, scalars, RNG)."""
    if a["config"] != b["config"] or a["scalars"] != b["scalars"] or a["rng"] != b["rng"]:
        return False
    if set(a["arrays"]) != set(b["arrays"]):
        return False
    return all(np.array_equal(a["arrays"][k], b["arrays"][k]) for k in a["arrays"])


@pytest.fixture(scope="session")
def h():
    """The helpers above, for test modules (conftest is not importable by name)."""
    return SimpleNamespace(OBS=OBS, ACT=ACT, transitions=transitions, spec_bounds=spec_bounds,
                           check_invariants=check_invariants, state_equal=state_equal)
