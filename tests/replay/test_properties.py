"""Property-based tests: the trees, rings, slot maps, free bitset and cluster bounds stay
consistent under random sequences of add / sample / update / evict, for every scheme, and
every state reached passes the checks of a loaded state."""

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from xaer.replay import PrioritizedReplayBuffer, XAReplayBuffer

LABELS = ("a", "b", "c", "d", "e")

add_op = st.tuples(
    st.just("add"), st.integers(1, 9),
    st.lists(st.sets(st.sampled_from(LABELS), min_size=1, max_size=3), min_size=9, max_size=9),
    st.lists(st.floats(-1, 1, width=32), min_size=9, max_size=9))
op = st.one_of(
    add_op, add_op, add_op,
    st.tuples(st.just("sample"), st.integers(1, 12)),
    st.tuples(st.just("update"), st.lists(st.floats(-1e3, 1e3), min_size=12, max_size=12)),
    st.tuples(st.just("add_prio"), st.integers(1, 5),
              st.lists(st.floats(1e-6, 1e3), min_size=5, max_size=5)),
)

config = st.fixed_dictionaries({
    "capacity": st.integers(1, 40),
    "scheme": st.sampled_from(["none", "how", "why", "how+why"]),
    "xi": st.sampled_from([1.0, 1.3, 2.0, 4.0]),
    "drop": st.sampled_from(["oldest", "lowest_priority"]),
    "cluster_priority": st.sampled_from(["sum", "avg", "weighted_avg", None]),
    "cluster_choice": st.sampled_from(["min", "max", "random"]),
    "how_window": st.integers(1, 8),
    "eviction": st.sampled_from(["bounded", "reference"]),
    "how_mean": st.sampled_from(["window", "decay"]),
})


@settings(max_examples=250, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(config, st.lists(op, min_size=1, max_size=40), st.integers(0, 2**16))
def test_invariants_under_random_operations(h, cfg, ops, seed):
    buf = XAReplayBuffer(h.OBS, h.ACT, seed=seed, **cfg)
    rng = np.random.default_rng(seed)
    last = None
    for o in ops:
        if o[0] == "add":
            b = o[1]
            expl = [tuple(sorted(x)) for x in o[2][:b]]
            buf.add(*h.transitions(rng, b, reward=o[3][:b]), explanations=expl)
        elif o[0] == "add_prio":
            b = o[1]
            buf.add(*h.transitions(rng, b), explanations=[("a",)] * b,
                    priorities=np.array(o[2][:b]))
        elif o[0] == "sample" and len(buf) >= o[1]:
            last = buf.sample(o[1])
            assert last.weights.max() <= 1.0 + 1e-6 and last.weights.min() > 0
            assert (buf.cluster_of(last.indices) >= 0).all()
        elif o[0] == "update" and last is not None:
            n = last.indices.shape[0]
            buf.update_priorities(last.indices, np.array(o[1][:n]))
        h.check_invariants(buf)
    # every state the engine reaches passes the checks a loaded state must pass
    twin = XAReplayBuffer(h.OBS, h.ACT, seed=seed, **cfg)
    twin.load_state_dict(buf.state_dict())
    assert h.state_equal(twin.state_dict(), buf.state_dict())


@settings(max_examples=40, deadline=None)
@given(st.integers(1, 30), st.lists(st.integers(1, 12), min_size=1, max_size=12),
       st.integers(0, 1000))
def test_per_keeps_the_newest_transitions(h, capacity, batches, seed):
    buf = PrioritizedReplayBuffer(h.OBS, h.ACT, capacity, seed=seed)
    rng = np.random.default_rng(seed)
    all_idx = []
    for b in batches:
        all_idx.extend(buf.add(*h.transitions(rng, b)).tolist())
    alive = ~np.isnan(buf.priorities(np.array(all_idx)))
    want = np.zeros(len(all_idx), bool)
    want[-capacity:] = True
    np.testing.assert_array_equal(alive, want)
    h.check_invariants(buf)


def test_invariants_over_many_free_bitset_words(h):
    """Capacities spanning several 64-slot words and a summary word: the free-slot search
    wraps and skips words (hypothesis' small buffers fit in one word)."""
    rng = np.random.default_rng(7)
    for capacity, scheme, drop in ((300, "why", "oldest"), (4200, "how+why", "oldest"),
                                   (700, "why", "lowest_priority"), (130, "none", "oldest")):
        buf = XAReplayBuffer(h.OBS, h.ACT, capacity, scheme=scheme, xi=2.0, drop=drop, seed=1)
        for step in range(120):
            b = int(rng.integers(1, 90))
            labels = rng.choice(6, b, p=[0.5, 0.2, 0.15, 0.1, 0.04, 0.01])
            buf.add(*h.transitions(rng, b), explanations=[(f"l{x}",) for x in labels])
            if step % 7 == 0 and len(buf) >= 32:
                s = buf.sample(32)
                buf.update_priorities(s.indices, rng.normal(size=32))
            if step % 20 == 0:
                h.check_invariants(buf)
        h.check_invariants(buf)
