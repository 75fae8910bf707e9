"""The authors' eviction rule (``eviction="reference"``) and decaying HOW mean
(``how_mean="decay"``), checked against small independent models of the paper's public code."""

import math

import numpy as np
import pytest

from xaer.replay import XAReplayBuffer


class ReferenceModel:
    """The paper's code's cluster bookkeeping, written plainly: per cluster a list of insertion
    numbers (oldest first), bounds stored and recomputed only when a cluster appears or
    empties, eviction of the globally oldest among clusters holding >= the stored S_min."""

    def __init__(self, capacity, xi):
        self.n, self.xi = capacity, xi
        self.clusters: dict[str, list[int]] = {}
        self.s_min, self.s_max = 1, capacity
        self.count = 0

    def _bounds(self):
        c = sum(1 for v in self.clusters.values() if v)
        s_min = math.floor(max(1, self.n / (c * self.xi)))
        return s_min, math.ceil(min(self.n, s_min + s_min * c * (self.xi - 1)))

    def _resize(self):
        s_min, s_max = self._bounds()
        if s_max == self.s_max:
            return
        for items in self.clusters.values():
            del items[: max(0, len(items) - s_max)]
        self.s_min, self.s_max = s_min, s_max

    def add(self, label):
        items = self.clusters.setdefault(label, [])
        total = sum(len(v) for v in self.clusters.values())
        if len(items) >= self.s_max or total >= self.n:
            eligible = [v for v in self.clusters.values() if v and len(v) >= self.s_min]
            victim = min(eligible, key=lambda v: v[0])
            victim.pop(0)
            if not victim:
                self._resize()
        items.append(self.count)
        self.count += 1
        if len(items) == 1:
            self._resize()

    def live(self):
        return {i: label for label, items in self.clusters.items() for i in items}


def _stream(rng, n, late_at=None):
    """Zipf-like labels, plus rare labels appearing only after ``late_at`` insertions."""
    p = 1.0 / np.arange(1, 7) ** 1.3
    base = rng.choice(6, n, p=p / p.sum())
    labels = [f"l{x}" for x in base]
    if late_at is not None:
        for i in range(late_at, n):
            if rng.random() < 0.05:
                labels[i] = f"late{int(rng.integers(3))}"
    return labels


@pytest.mark.parametrize("xi", [1.0, 2.0, 3.0, 100.0])
@pytest.mark.parametrize("late", [None, 150])
def test_reference_eviction_keeps_the_authors_cluster_contents(h, xi, late):
    rng = np.random.default_rng(int(xi) + (late or 0))
    n = 64
    labels = _stream(rng, 400, late)
    buf = XAReplayBuffer(h.OBS, h.ACT, n, scheme="why", xi=xi, eviction="reference", seed=0)
    model = ReferenceModel(n, xi)
    indices, done = [], 0
    while done < len(labels):
        b = int(rng.integers(1, 9))
        batch = labels[done: done + b]
        indices.extend(buf.add(*h.transitions(rng, len(batch)),
                               explanations=[(x,) for x in batch]).tolist())
        for x in batch:
            model.add(x)
        done += len(batch)
        live = model.live()
        clusters = buf.cluster_of(np.asarray(indices))
        got = {i: buf.cluster_names[c] for i, c in enumerate(clusters.tolist()) if c >= 0}
        assert got == live
        stats = buf.cluster_stats()
        assert (stats["S_min"], stats["S_max"]) == (model.s_min, model.s_max)
        h.check_invariants(buf)


def test_reference_rule_overshoots_s_max_where_the_bounded_rule_does_not(h):
    rng = np.random.default_rng(0)
    n = 40
    # "b" arrives first and is old; "a" keeps arriving: under the reference rule "a" at S_max
    # evicts the globally oldest (a "b"), so "a" grows past S_max
    stream = ["b"] * 20 + ["a"] * 20 + ["a"] * 15
    sizes = {}
    for eviction in ("bounded", "reference"):
        buf = XAReplayBuffer(h.OBS, h.ACT, n, scheme="why", xi=1.0, eviction=eviction, seed=0)
        for x in stream:
            buf.add(*h.transitions(rng, 1), explanations=[(x,)])
        st = buf.cluster_stats()
        sizes[eviction] = {k: v["size"] for k, v in st["clusters"].items()}
        assert st["S_max"] == 20
    assert sizes["bounded"] == {"b": 20, "a": 20}
    assert sizes["reference"]["a"] > 20 and sum(sizes["reference"].values()) == n
    model = ReferenceModel(n, 1.0)
    for x in stream:
        model.add(x)
    assert sizes["reference"] == {k: len(v) for k, v in model.clusters.items()}


def test_reference_bounds_keep_s_min_while_s_max_is_unchanged(h):
    # xi = 100: S_max is clipped at N for any C, so the stored S_min never leaves 1
    rng = np.random.default_rng(1)
    buf = XAReplayBuffer(h.OBS, h.ACT, 32, scheme="why", xi=100.0, eviction="reference",
                         seed=0)
    for x in ["a", "b", "c", "d"] * 10:
        buf.add(*h.transitions(rng, 1), explanations=[(x,)])
    st = buf.cluster_stats()
    assert (st["S_min"], st["S_max"]) == (1, 32)
    assert buf.eviction == "reference"


def test_reference_state_round_trip(h, tmp_path):
    rng = np.random.default_rng(2)
    kw = dict(scheme="how+why", xi=2.0, eviction="reference", how_mean="decay", seed=3)
    buf = XAReplayBuffer(h.OBS, h.ACT, 50, **kw)
    for _ in range(20):
        buf.add(*h.transitions(rng, 5), explanations=[(f"l{int(rng.integers(4))}",)
                                                     for _ in range(5)])
    buf.save(tmp_path / "b.npz")
    other = XAReplayBuffer(h.OBS, h.ACT, 50, **kw)
    other.load(tmp_path / "b.npz")
    assert h.state_equal(buf.state_dict(), other.state_dict())
    plain = XAReplayBuffer(h.OBS, h.ACT, 50, **{**kw, "eviction": "bounded"})
    with pytest.raises(ValueError, match="configured as"):
        plain.load(tmp_path / "b.npz")


def _decay_model(rewards, window):
    """The reference's running mean: the count shrinks by (w-1)/w per push once w are in."""
    count, mean, out = 0.0, 0.0, []
    for r in rewards:
        if int(count) >= window:
            count *= (window - 1) / window
        mean += (float(r) - mean) / (count + 1)
        count += 1
        out.append("better" if float(r) > mean else "worse")
    return out


@pytest.mark.parametrize("window", [4, 7, 256])
def test_decaying_how_mean_matches_the_reference(h, window):
    rng = np.random.default_rng(window)
    buf = XAReplayBuffer(h.OBS, h.ACT, 2000, scheme="how", how_window=window,
                         how_mean="decay", seed=0)
    rewards, clusters = [], []
    for _ in range(60):
        b = int(rng.integers(1, 20))
        r = np.round(rng.normal(size=b), 2).astype(np.float32)
        clusters.extend(buf.cluster_of(buf.add(*h.transitions(rng, b, reward=r))).tolist())
        rewards.extend(r.tolist())
    got = [buf.cluster_names[c] for c in clusters]
    assert got == _decay_model(np.asarray(rewards, np.float32), window)
    if window == 256:
        return
    # the decaying mean is not the window mean: on these streams they disagree somewhere
    win = XAReplayBuffer(h.OBS, h.ACT, 2000, scheme="how", how_window=window, seed=0)
    other = win.cluster_of(win.add(*h.transitions(rng, len(rewards),
                                                  reward=np.asarray(rewards, np.float32))))
    assert [win.cluster_names[c] for c in other.tolist()] != got


def test_failed_add_leaves_the_decaying_mean_unchanged(h):
    rng = np.random.default_rng(0)
    buf = XAReplayBuffer(h.OBS, h.ACT, 100, scheme="how+why", how_mean="decay", seed=0)
    buf.add(*h.transitions(rng, 4), explanations=[("a",)] * 4)
    before = buf.state_dict()
    with pytest.raises(ValueError, match="empty explanation"):
        buf.add(*h.transitions(rng, 2), explanations=[("a",), ()])
    assert h.state_equal(before, buf.state_dict())


@pytest.mark.parametrize("kw", [{"eviction": "oldest"}, {"how_mean": "ema"}])
def test_unknown_eviction_or_how_mean_names_the_choices(h, kw):
    with pytest.raises(ValueError, match="choose one of"):
        XAReplayBuffer(h.OBS, h.ACT, 10, **kw)
