"""Every buffer satisfies ``ReplayBufferProtocol``, and its saved state holds only NumPy
arrays and plain Python values (storable without pickle, e.g. torch weights_only)."""

import numpy as np
import pytest

from xaer.replay import (
    PrioritizedReplayBuffer,
    ReplayBuffer,
    ReplayBufferProtocol,
    ReplayOptions,
    SSETReplayBuffer,
    XAReplayBuffer,
)

PLAIN = (bool, int, float, str, type(None))


def buffers(h):
    yield ReplayBuffer(h.OBS, h.ACT, 40, seed=0), None
    yield PrioritizedReplayBuffer(h.OBS, h.ACT, 40, seed=0), None
    for scheme in ("none", "how", "why", "how+why"):
        for eviction in ("bounded", "reference"):
            yield XAReplayBuffer(h.OBS, h.ACT, 40, scheme=scheme, xi=2.0, eviction=eviction,
                                 how_mean="decay", cluster_priority=None, seed=0), scheme


def assert_plain(value, where):
    """``value`` is arrays of non-object dtype and plain values, in dicts/lists/tuples."""
    if isinstance(value, np.ndarray):
        assert value.dtype != object and value.dtype.names is None, where
    elif isinstance(value, dict):
        for k, v in value.items():
            assert isinstance(k, str), where
            assert_plain(v, f"{where}.{k}")
    elif isinstance(value, list | tuple):
        for i, v in enumerate(value):
            assert_plain(v, f"{where}[{i}]")
    else:
        assert type(value) in PLAIN, f"{where} is a {type(value).__name__}"


@pytest.mark.parametrize("cls", [ReplayBuffer, PrioritizedReplayBuffer, XAReplayBuffer])
def test_every_buffer_satisfies_the_protocol(h, cls):
    assert isinstance(cls(h.OBS, h.ACT, 10, seed=0), ReplayBufferProtocol)


def test_needs_explanations_only_where_clusters_follow_labels(h):
    """The loop passes explanations to a buffer only when it says it needs them: XAER's WHY
    and HOW+WHY schemes, whose clusters are the labels."""
    needs = {scheme: buf.needs_explanations for buf, scheme in buffers(h)}
    assert needs == {None: False, "none": False, "how": False, "why": True, "how+why": True}


def test_saved_state_is_arrays_and_plain_values(h):
    rng = np.random.default_rng(0)
    for buf, scheme in buffers(h):
        for _ in range(12):
            labels = [(f"l{int(x)}",) for x in rng.integers(0, 4, 6)]
            buf.add(*h.transitions(rng, 6), explanations=labels)
        batch = buf.sample(8)
        buf.update_priorities(batch.indices, rng.normal(size=8))
        state = buf.state_dict()
        assert_plain(state, f"{type(buf).__name__}({scheme})")
        clone = type(buf)(h.OBS, h.ACT, 40, **({} if scheme is None else dict(
            scheme=scheme, xi=2.0, eviction=buf.eviction, how_mean="decay",
            cluster_priority=None)))
        clone.load_state_dict(state)
        assert h.state_equal(clone.state_dict(), state)
        np.testing.assert_array_equal(clone.sample(8).indices, buf.sample(8).indices)


def prioritised(h):
    """Every buffer whose ``update_priorities`` takes indices from ``sample``."""
    yield "per", PrioritizedReplayBuffer(h.OBS, h.ACT, 40, seed=0)
    yield "how+why", XAReplayBuffer(h.OBS, h.ACT, 40, scheme="how+why", xi=2.0, seed=0)
    for per in (False, True):
        options = ReplayOptions(scheme="sset", sset_events=("l1",), sset_shares=0.25,
                                sset_history=1, sset_per=per).filled()
        yield f"sset per={per}", SSETReplayBuffer(h.OBS, h.ACT, 40, options, seed=0)


NAN = float("nan")
# (a change to a sampled batch's indices and TD errors, the error it must raise)
BAD_UPDATES = {
    "nan td": (lambda i, t: (i, np.r_[t[:2], NAN, t[3:]]),
               r"NaN or infinite values \(first at 2\)"),
    "inf td": (lambda i, t: (i, np.r_[np.inf, t[1:]]), r"NaN or infinite values \(first at 0\)"),
    "negative index": (lambda i, t: (np.r_[i[0], -1, i[2:]], t),
                       "must be non-negative .* got -1 at 1"),
    "never stored": (lambda i, t: (np.r_[i[:3], 10**9 * 40], t),
                     f"index {10**9 * 40} at 3 refers to a transition never stored"),
    "the first problem wins": (lambda i, t: (np.r_[i[0], -5, i[2:]], np.r_[t[:3], NAN]),
                               "got -5 at 1"),
}


@pytest.mark.parametrize("case", sorted(BAD_UPDATES))
def test_a_bad_priority_update_names_its_first_problem_and_changes_nothing(h, case):
    change, message = BAD_UPDATES[case]
    rng = np.random.default_rng(1)
    for name, buf in prioritised(h):
        for _ in range(12):  # 72 transitions into 40 places: some sampled ones get evicted
            labels = [(f"l{int(x)}",) for x in rng.integers(0, 3, 6)]
            buf.add(*h.transitions(rng, 6), explanations=labels)
        batch = buf.sample(4)
        buf.update_priorities(batch.indices, rng.normal(size=4))
        before = buf.state_dict()
        indices, td = change(batch.indices, rng.normal(size=4))
        with pytest.raises(ValueError, match=message):
            buf.update_priorities(indices, td)
        assert h.state_equal(before, buf.state_dict()), name
