"""ReplayOptions: every buffer option's default, help and check in one record, which the
buffers, the SB3 buffer and a run's config share; "none" is PER under another name."""

import dataclasses
import inspect

import numpy as np
import pytest

from xaer.replay import (
    BUFFER_DEFAULTS,
    PrioritizedReplayBuffer,
    ReplayOptions,
    XAReplayBuffer,
)
from xaer.replay.clustered import ClusteredReplay


@pytest.mark.parametrize(("options", "message"), [
    ({"scheme": "fancy"}, "unknown scheme 'fancy'"),
    ({"cluster_priority": "max"}, r"unknown cluster_priority 'max'.*None: uniform"),
    ({"cluster_choice": "first"}, "unknown cluster_choice 'first'"),
    ({"drop": "newest"}, "unknown drop 'newest'"),
    ({"eviction": "sometimes"}, "unknown eviction 'sometimes'"),
    ({"how_mean": "median"}, "unknown how_mean 'median'"),
    ({"xi": 0.5}, "xi must be a finite number >= 1"),
    ({"xi": float("inf")}, "xi must be a finite number >= 1"),
    ({"alpha": -1}, "alpha must be a finite number >= 0"),
    ({"beta": "1"}, "beta must be a finite number >= 0"),
    ({"eps": 0.0}, "eps must be a finite number > 0"),
    ({"how_window": 0}, "how_window must be a positive integer"),
    ({"how_window": True}, "how_window must be a positive integer"),
])
def test_bad_options_are_named(options, message):
    with pytest.raises(ValueError, match=message):
        ReplayOptions(**options)


def test_none_is_per_and_unset_options_are_filled():
    assert ReplayOptions(scheme="none").scheme == "per"
    unset = ReplayOptions()
    assert (unset.scheme, unset.xi, unset.eviction, unset.how_mean) == (None,) * 4
    with pytest.raises(ValueError, match=r"\['scheme', 'xi', 'eviction', 'how_mean'\] are unset"):
        unset.require_set()
    assert unset.filled() == BUFFER_DEFAULTS
    assert unset.filled(xi=3.0).xi == 3.0 and ReplayOptions(xi=2.0).filled(xi=3.0).xi == 2.0
    assert BUFFER_DEFAULTS.require_set() is BUFFER_DEFAULTS
    assert ReplayOptions(scheme="why").needs_explanations
    assert not ReplayOptions(scheme="how").needs_explanations
    assert ReplayOptions.names()[0] == "scheme" and "XAER cluster size" in ReplayOptions.help("xi")


@pytest.mark.parametrize("cls", [XAReplayBuffer, PrioritizedReplayBuffer])
def test_the_buffers_defaults_are_the_records(cls):
    """The constructors' defaults are BUFFER_DEFAULTS' values, not a second copy."""
    for name, parameter in inspect.signature(cls).parameters.items():
        if name in ReplayOptions.names():
            assert parameter.default == getattr(BUFFER_DEFAULTS, name), name


def test_the_buffer_takes_its_options_record_with_keyword_overrides(h):
    options = ReplayOptions(scheme="why", xi=2.0, eviction="bounded", how_mean="window")
    a = XAReplayBuffer(h.OBS, h.ACT, 64, options, seed=3)
    b = XAReplayBuffer(h.OBS, h.ACT, 64, dataclasses.replace(options, xi=1.0), seed=3, xi=2.0)
    assert a.options == b.options == options
    assert XAReplayBuffer(h.OBS, h.ACT, 64).options == BUFFER_DEFAULTS
    with pytest.raises(TypeError, match=r"unknown options \['ksi'\]"):
        XAReplayBuffer(h.OBS, h.ACT, 64, ksi=2.0)
    with pytest.raises(TypeError, match="options must be a ReplayOptions, got str"):
        XAReplayBuffer(h.OBS, h.ACT, 64, "how+why")
    with pytest.raises(ValueError, match="xi"):
        XAReplayBuffer(h.OBS, h.ACT, 64, options, xi=0.5)


def test_the_record_and_the_keywords_build_the_same_buffer(h):
    options = ReplayOptions(scheme="how+why", xi=2.0, eviction="reference", how_mean="decay",
                            cluster_priority="avg", drop="lowest_priority")
    a = XAReplayBuffer(h.OBS, h.ACT, 64, options, seed=3)
    b = XAReplayBuffer(h.OBS, h.ACT, 64, **options.to_dict(), seed=3)
    assert a.options == b.options == options
    assert h.state_equal(a.state_dict(), b.state_dict())
    with pytest.raises(ValueError, match="are unset"):
        XAReplayBuffer(h.OBS, h.ACT, 64, ReplayOptions())
    with pytest.raises(ValueError, match="scheme 'uniform' is xaer.replay.ReplayBuffer"):
        ClusteredReplay(h.OBS, h.ACT, 64, dataclasses.replace(BUFFER_DEFAULTS, scheme="uniform"))


def test_per_states_load_whatever_the_clustering_options_and_spelling(h):
    """PER and the one-cluster XAER buffer are one engine: a state saved by either, under any
    value of the options one cluster ignores, or under the old name "none", loads into the
    other and continues identically."""
    rng = np.random.default_rng(0)
    xa = XAReplayBuffer(h.OBS, h.ACT, 40, scheme="none", xi=3.0, eviction="reference",
                        how_mean="decay", cluster_priority=None, cluster_choice="max",
                        seed=5)
    for _ in range(8):
        xa.add(*h.transitions(rng, 6))
    state = xa.state_dict()
    state["config"]["scheme"] = "none"  # as versions before the rename saved it
    per = PrioritizedReplayBuffer(h.OBS, h.ACT, 40, seed=9)
    per.load_state_dict(state)
    np.testing.assert_array_equal(per.sample(16).indices, xa.sample(16).indices)
    other = PrioritizedReplayBuffer(h.OBS, h.ACT, 40, alpha=0.5, seed=9)
    with pytest.raises(ValueError, match="configured as"):
        other.load_state_dict(state)  # alpha does matter
