"""Stratified Sampling from Event Tables (SSET; Kompella, Walsh, Barrett, Wurman and Stone,
"Event Tables for Efficient Experience Replay", TMLR 2023; docs/replay.md).

The buffer keeps a default table of every transition and one event table per configured
label name or fnmatch pattern (``sset_events``); each table is a FIFO of its own capacity
(``sset_capacities``, fractions of the buffer), over one shared storage: a transition is
stored once and leaves when the last table holding it evicts it. A transition whose labels
match an event enters that event's table together with the steps of its episode before it
(``sset_history`` steps in all, its own included) that the table does not hold yet. Every
minibatch takes a fixed fraction from each event table (``sset_shares``), the default table
the rest; inside a table transitions are drawn uniformly, or by priority (``sset_per``:
SSET+PER). The compiled kernels are in ``_sset_kernels``.
"""

from __future__ import annotations

import dataclasses
import fnmatch
import math
from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np

from xaer.replay import _sset_kernels as K
from xaer.replay._state import max_stamp
from xaer.replay.base import (
    MAX_PRIORITY,
    BaseBuffer,
    ReplayBatch,
    check_positive_int,
    checked_added_priorities,
    checked_explanations,
    checked_labels,
    checked_priority_update,
)
from xaer.replay.options import BUFFER_DEFAULTS, SSET_OPTIONS, ReplayOptions

# The largest priority a transition may have (as the clustered engine's).
_NO_PRIO = np.zeros(0, dtype=np.float64)
_DEFAULT = "default"


class SSETReplayBuffer(BaseBuffer):
    """Replay by Stratified Sampling from Event Tables, configured by a
    :class:`~xaer.replay.options.ReplayOptions` record (``scheme="sset"``; the ``sset_*``
    options, and ``alpha``, ``beta``, ``eps`` for SSET+PER and the weights).

    ``streams``: how many environments each ``add`` interleaves, row ``r`` of the k-th
    transition added overall being environment ``k mod streams``'s (a vector env's step, or
    several steps one after another, as the training loop and SB3 add them): histories
    follow each stream. A transition continues its stream's episode when the stream's
    previous transition did not end it (``terminated``, or ``episode_ends`` where given)
    and its ``obs`` equals that transition's ``next_obs`` exactly (so a time-limit reset,
    stored non-terminal, also starts a new episode). ``labels``: the task's label tuple, for
    bit-mask explanations (the fast path) and to refuse an event pattern that matches none
    of them.

    Example::

        options = ReplayOptions(scheme="sset", sset_events=("not_following_regulation:*",))
        buf = SSETReplayBuffer(obs_space, act_space, 2**14, options, seed=0)
        buf.add(obs, action, reward, next_obs, terminated, explanations=[("moving_forward",)])
        batch = buf.sample(256)              # batch.clusters: table ids into buf.cluster_names
        buf.update_priorities(batch.indices, td_errors)
    """

    needs_explanations = True

    def __init__(
        self,
        observation_space: gym.Space,
        action_space: gym.Space,
        capacity: int,
        options: ReplayOptions | None = None,
        labels: Sequence[str] | None = None,
        seed: int | None = None,
        streams: int = 1,
    ) -> None:
        if options is None:
            options = ReplayOptions(scheme="sset").filled()
        if not isinstance(options, ReplayOptions):
            raise TypeError(f"options must be a ReplayOptions, got {type(options).__name__}")
        if options.scheme != "sset":
            raise ValueError(f"SSETReplayBuffer takes scheme 'sset', got {options.scheme!r}")
        super().__init__(observation_space, action_space, capacity, seed)
        self.options = options
        self.scheme = "sset"
        self.streams = check_positive_int(streams, "streams")
        self.alpha, self.eps = float(options.alpha), float(options.eps)
        self.beta = options.beta
        self.per, self.correction = options.sset_per, options.sset_correction
        self.events = options.sset_events
        shares, fractions, history = options.sset_tables()
        self.shares = np.array([1.0 - sum(shares), *shares])
        n = self.capacity
        caps = [math.floor(f * n) for f in fractions]
        if min(caps) < 1 or n - sum(caps) < 1:
            raise ValueError(f"sset_capacities {list(fractions)} of capacity {n} leave a table "
                             f"without room (event tables {caps}, default {n - sum(caps)}); "
                             "give larger fractions or a larger buffer")
        self._cap = np.array([n - sum(caps), *caps], dtype=np.int64)
        self._off = np.concatenate([[0], np.cumsum(self._cap)[:-1]]).astype(np.int64)
        self.history = np.array(history, dtype=np.int64)
        self.labels = checked_labels(labels)
        self._label_names: list[str] = []
        self._table_masks = np.zeros(len(self.events), dtype=np.uint64)
        if self.labels is not None:
            self._register(list(self.labels))
            unmatched = [e for e, m in zip(self.events, self._table_masks, strict=True)
                         if m == 0]
            if unmatched:
                raise ValueError(f"sset_events {unmatched} match none of the task's labels "
                                 f"{list(self.labels)}")
        t = len(self.shares)
        self._head = np.zeros(t, dtype=np.int64)
        self._size = np.zeros(t, dtype=np.int64)
        self._times = np.zeros(t, dtype=np.int64)
        self._ring = np.zeros(n, dtype=np.int64)
        self._where = np.full((t, n), -1, dtype=np.int32)
        self._refs = np.zeros(n, dtype=np.int32)
        self._free = np.arange(n - 1, -1, -1, dtype=np.int64)  # a stack: slot 0 on top
        self._ctr = np.array([0, n, 0], dtype=np.int64)
        tree = 2 * n if self.per else 0
        self._sum_t = np.zeros(tree)
        self._min_t = np.full(tree, np.inf)
        self._prio = np.zeros(n if self.per else 0)
        s, h = self.streams, int(self.history.max())
        self._hist = np.full((s, h), -1, dtype=np.int64)
        self._hist_pos = np.zeros(s, dtype=np.int64)
        self._hist_len = np.zeros(s, dtype=np.int64)
        self._sent = np.full((len(self.events), s), -1, dtype=np.int64)
        self._last_next = np.zeros((s, *self._obs_shape), dtype=self._obs_dtype)
        self._last_end = np.ones(s, dtype=np.bool_)  # no previous step: a new episode
        self._max_priority = 1.0
        self._last_batch = 0

    # ------------------------------------------------------------------ labels
    def _register(self, new_labels: list[str]) -> None:
        """Give labels bits and the event tables the bits their patterns match."""
        for label in new_labels:
            bit = np.uint64(1) << np.uint64(len(self._label_names))
            self._label_names.append(label)
            for e, pattern in enumerate(self.events):
                if fnmatch.fnmatchcase(label, pattern):
                    self._table_masks[e] |= bit

    def _masks(self, explanations: Any, b: int) -> tuple[np.ndarray, list[str]]:
        """Each transition's label bits, and the labels to register first; an empty
        explanation is allowed (the transition enters the default table only)."""
        masks = checked_explanations(explanations, b, self.labels, "sset")
        if masks is not None:
            n_labels = len(self.labels or ())
            if n_labels < 64 and b and (masks >> np.uint64(n_labels)).any():
                row = int(np.flatnonzero(masks >> np.uint64(n_labels))[0])
                raise ValueError(f"explanation mask {int(masks[row]):#x} (transition {row}) "
                                 f"has bits beyond the {n_labels} labels given to the buffer")
            return masks, []
        known = {name: i for i, name in enumerate(self._label_names)}
        fresh: list[str] = []
        cache: dict[Any, int] = {}
        masks = np.zeros(b, dtype=np.uint64)
        for i, expl in enumerate(explanations):
            key = (expl,) if isinstance(expl, str) else tuple(expl)
            mask = cache.get(key)
            if mask is None:
                mask = 0
                for label in key:
                    if not isinstance(label, str) or not label:
                        raise ValueError(f"explanation {i} holds {label!r}, not a label string")
                    if label not in known:
                        if self.labels is not None:
                            raise ValueError(f"unknown explanation label {label!r}; known: "
                                             f"{list(self.labels)}")
                        if len(known) == 64:
                            raise ValueError("more than 64 distinct labels; give labels= or "
                                             "fewer labels")
                        known[label] = len(known)
                        fresh.append(label)
                    mask |= 1 << known[label]
                cache[key] = mask
            masks[i] = mask
        return masks, fresh

    # ------------------------------------------------------------------ add
    def __len__(self) -> int:
        return int(self.capacity - self._ctr[K.C_FREE_TOP])

    @property
    def beta(self) -> float:
        """Importance-sampling exponent β."""
        return self._beta

    @beta.setter
    def beta(self, value: float) -> None:
        if isinstance(value, bool) or not isinstance(value, int | float | np.integer |
                                                     np.floating) or not math.isfinite(value) \
                or value < 0:
            raise ValueError(f"beta must be a finite number >= 0, got {value!r}")
        self._beta = float(value)

    @property
    def cluster_names(self) -> tuple[str, ...]:
        """Name of each table id (``batch.clusters`` holds ids): ``"default"``, then the
        event patterns."""
        return (_DEFAULT, *self.events)

    def add(self, obs, action, reward, next_obs, terminated, explanations=None,
            priorities=None, episode_ends=None) -> np.ndarray:
        """Store a batch (leading dimension B) and return the new transitions' indices.

        ``explanations``: B tuples of label strings (empty: no label), or (buffer built with
        ``labels=``) a uint64 array of B bit masks. ``priorities`` (SSET+PER): positive
        priorities p, by default the largest set so far; without PER they are checked and
        ignored. ``episode_ends``: B booleans, the steps that ended their episode by any
        cause (a time limit too), where the caller knows them."""
        arrays = self._check_transitions(obs, action, reward, next_obs, terminated)
        b = arrays[0].shape[0]
        prio = _NO_PRIO
        if priorities is not None:
            prio = checked_added_priorities(priorities, b)
            if not self.per:
                prio = _NO_PRIO
        ends = arrays[4]
        if episode_ends is not None:
            given = np.asarray(episode_ends)
            if given.shape != (b,) or given.dtype.kind not in "biu":
                raise ValueError(f"episode_ends must be a boolean array of shape ({b},), got "
                                 f"{given.dtype} {given.shape}")
            ends = given.astype(np.bool_) | ends
        masks, fresh = self._masks(explanations, b)
        # everything validated: from here on the buffer changes
        if fresh:
            self._register(fresh)
        if b == 0:
            return np.zeros(0, dtype=np.int64)
        continues = self._continues(arrays[0], arrays[3], ends)
        slots = np.empty(b, dtype=np.int64)
        indices = np.empty(b, dtype=np.int64)
        keep = np.empty(b, dtype=np.bool_)
        K.add_kernel(self._tables(), (self._refs, self._stamp, self._free, self._ctr),
                     self.per, self._trees(),
                     (self.history, self._hist, self._hist_pos, self._hist_len, self._sent),
                     self.streams, self._table_masks, masks, continues, prio,
                     self._max_priority, (slots, indices, keep))
        self._write(slots, keep, *arrays)
        if prio.size:
            self._max_priority = max(self._max_priority, float(prio.max()))
        return indices

    def _tables(self) -> tuple[np.ndarray, ...]:
        """The tables' layout as the kernels take it (``_sset_kernels``: ``tables``)."""
        return self._off, self._cap, self._head, self._size, self._ring, self._where

    def _trees(self) -> tuple[np.ndarray, ...]:
        """The PER trees and priorities as the kernels take them (``trees``)."""
        return self._sum_t, self._min_t, self._prio

    def _continues(self, obs: np.ndarray, next_obs: np.ndarray, ends: np.ndarray
                   ) -> np.ndarray:
        """Whether each row continues its stream's episode (see the class), and the streams'
        last steps remembered for the next batch."""
        b, s = obs.shape[0], self.streams
        streams = (int(self._ctr[K.C_CURSOR]) + np.arange(b)) % s
        first = min(b, s)
        prev_next = np.concatenate([self._last_next[streams[:first]], next_obs[:b - first]])
        prev_end = np.concatenate([self._last_end[streams[:first]], ends[:b - first]])
        same = (obs.reshape(b, -1) == prev_next.reshape(b, -1)).all(axis=1)
        tail = slice(b - first, b)
        self._last_next[streams[tail]] = next_obs[tail]
        self._last_end[streams[tail]] = ends[tail]
        return same & ~prev_end

    # ------------------------------------------------------------------ sample / update
    def _shares_for(self, b: int) -> np.ndarray:
        """The minibatch fraction of each table for a batch of ``b``: the configured shares
        over the tables holding at least ``b`` transitions (the default table whenever it
        holds any), scaled to sum to 1 (the paper's minimal-data rule)."""
        eligible = self._size >= b
        eligible[0] = self._size[0] > 0
        if not eligible.any():
            eligible = self._size > 0
        shares = np.where(eligible, self.shares, 0.0)
        return shares / shares.sum()

    def sample(self, batch_size: int) -> ReplayBatch:
        """``batch_size`` transitions: ``round(share·B)`` from each event table (rounded
        systematically, so each table's expected count is exactly share·B), the default
        table the rest; weights as ``_sset_kernels.sample_kernel`` says."""
        b = self._check_batch_size(batch_size)
        shares = self._shares_for(b)
        counts = _split(shares, b, float(self.rng.random()))
        u = self.rng.random(b)
        slots = np.empty(b, dtype=np.int64)
        tables = np.empty(b, dtype=np.int32)
        weights = np.empty(b, dtype=np.float32)
        K.sample_kernel(self._tables(), self.per, self._trees(), counts, shares, u,
                        self._beta, self.correction, (slots, tables, weights), self._times)
        self._last_batch = b
        obs, action, reward, next_obs, term = self._gather(slots)
        return ReplayBatch(obs, action, reward, next_obs, term, weights, self._encode(slots),
                           tables)

    def update_priorities(self, indices, td_errors) -> None:
        """Set ``p = (|δ| + eps) ** alpha`` for sampled transitions still stored, in every
        table holding them (SSET+PER); without PER the arguments are checked and ignored."""
        idx, td = checked_priority_update(indices, td_errors, self.eps, self.alpha,
                                          self.capacity, int(self._ctr[K.C_NEXT_STAMP]))
        top = K.update_kernel(self._tables(), self._stamp, self.per, self._trees(), idx, td,
                              self.alpha, self.eps)
        if self.per and top > self._max_priority:
            self._max_priority = top

    def priorities(self, indices) -> np.ndarray:
        """Current priority of each given (still stored) transition (ones without PER); NaN
        for evicted ones."""
        slots, stamps = self._decode(indices)
        live = self._stamp[slots] == stamps
        values = self._prio[slots] if self.per else np.ones(slots.shape[0])
        return np.where(live, values, np.nan)

    def tables_of(self, indices) -> np.ndarray:
        """For each given transition, a row of booleans: which tables hold it (all False for
        evicted ones); columns named by ``cluster_names``."""
        slots, stamps = self._decode(indices)
        live = self._stamp[slots] == stamps
        return (self._where[:, slots] >= 0).T & live[:, None]

    def table_contents(self) -> dict[str, np.ndarray]:
        """The indices each table holds, oldest first, by table name (``cluster_names``)."""
        out = {}
        for t, name in enumerate(self.cluster_names):
            ring = (self._head[t] + np.arange(self._size[t])) % self._cap[t]
            out[name] = self._encode(self._ring[self._off[t] + ring])
        return out

    # ------------------------------------------------------------------ statistics
    def cluster_stats(self) -> dict[str, Any]:
        """Per table: ``size``, ``priority_mass`` (Σp; the size without PER), ``probability``
        (its minibatch share at the last batch size) and ``times_sampled``; plus ``P_min``,
        the smallest priority stored (SSET+PER)."""
        shares = self._shares_for(max(self._last_batch, 1)) if len(self) else \
            np.zeros_like(self.shares)
        tables = {}
        for t, name in enumerate(self.cluster_names):
            n = int(self._size[t])
            mass = float(self._sum_t[2 * self._off[t] + 1]) if self.per and n else float(n)
            tables[name] = {"size": n, "priority_mass": mass, "probability": float(shares[t]),
                            "times_sampled": int(self._times[t])}
        p_min = None
        if self.per and len(self):
            p_min = float(min(self._min_t[2 * self._off[t] + 1] for t in range(len(tables))))
        return {"S_min": None, "S_max": None, "P_min": p_min, "clusters": tables}

    # ------------------------------------------------------------------ persistence
    def _config(self) -> dict[str, Any]:
        options = {k: getattr(self.options, k) for k in SSET_OPTIONS}
        options = {**options, "sset_events": list(self.events),
                   "sset_shares": self.shares[1:].tolist(),
                   "sset_capacities": self._cap[1:].tolist(),
                   "sset_history": self.history.tolist()}
        return {**super()._config(), "scheme": "sset", "alpha": self.alpha, "eps": self.eps,
                "streams": self.streams, **options,
                "labels": None if self.labels is None else list(self.labels)}

    _SAVED_OWN = ("_head", "_size", "_times", "_ring", "_where", "_refs", "_free", "_ctr",
                  "_sum_t", "_min_t", "_prio", "_hist", "_hist_pos", "_hist_len", "_sent",
                  "_last_next", "_last_end")

    def _arrays(self) -> dict[str, np.ndarray]:
        return {**super()._arrays(), **{k: getattr(self, k) for k in self._SAVED_OWN}}

    def _set_arrays(self, arrays: dict[str, np.ndarray]) -> None:
        super()._set_arrays(arrays)
        for k in self._SAVED_OWN:
            setattr(self, k, np.array(arrays[k], copy=True))

    def _scalars(self) -> dict[str, Any]:
        return {"beta": self._beta, "max_priority": self._max_priority,
                "label_names": list(self._label_names), "last_batch": self._last_batch}

    def _set_scalars(self, scalars: dict[str, Any]) -> None:
        self.beta = scalars["beta"]
        self._max_priority = float(scalars["max_priority"])
        last = scalars["last_batch"]
        if isinstance(last, bool) or not isinstance(last, int) or last < 0:
            raise ValueError(f"last_batch must be a non-negative integer, got {last!r:.40}")
        self._last_batch = last
        names = scalars["label_names"]
        if not isinstance(names, list) or not all(isinstance(x, str) and x for x in names) \
                or len(set(names)) != len(names) or len(names) > 64:
            raise ValueError(f"label_names must be at most 64 distinct label strings, got "
                             f"{names!r:.80}")
        if self.labels is not None and tuple(names[:len(self.labels)]) != self.labels:
            raise ValueError(f"label_names {names!r:.80} do not start with the buffer's "
                             f"labels {self.labels}")
        self._label_names = []
        self._table_masks = np.zeros(len(self.events), dtype=np.uint64)
        self._register(names)

    def _check_loaded(self) -> None:
        """Every invariant the kernels rely on, so a state that passes cannot make them read
        or write out of bounds: tables' rings and membership, reference counts, the free
        stack, stamps, trees, histories and counters."""
        super()._check_loaded()
        n, t = self.capacity, len(self.shares)
        head, size, cap, off = self._head, self._size, self._cap, self._off
        _require(((size >= 0) & (size <= cap)).all(), "_size", "must lie in [0, capacity] of "
                 "each table")
        _require(((head >= 0) & (head < cap)).all(), "_head", "must lie in [0, capacity) of "
                 "each table")
        _require((self._times >= 0).all(), "_times", "must be non-negative")
        ctr = self._ctr
        next_stamp, top, cursor = (int(v) for v in ctr)
        _require(0 <= top <= n and 0 <= cursor < self.streams and
                 0 <= next_stamp <= max_stamp(n), "_ctr",
                 f"(next stamp, free count, stream cursor) {ctr.tolist()} out of range")
        _require(((self._ring >= 0) & (self._ring < n)).all(), "_ring",
                 f"must hold slots in [0, {n})")
        # membership: the ring positions in use and where[] are each other's inverse
        stored = self._stamp >= 0
        refs = np.zeros(n, dtype=np.int64)
        for k in range(t):
            ring = (head[k] + np.arange(size[k])) % cap[k]
            slots = self._ring[off[k] + ring]
            column = self._where[k]
            _require(((column >= -1) & (column < cap[k])).all(), "_where",
                     f"table {k} holds positions outside [-1, {cap[k]})")
            _require(np.unique(slots).size == slots.size and (column[slots] == ring).all()
                     and int((column >= 0).sum()) == slots.size, "_where",
                     f"does not match table {k}'s ring")
            _require(stored[slots].all(), "_stamp", f"marks slots of table {k} as free")
            if k == 0:  # (an event table takes histories of interleaved streams)
                _require((np.diff(self._stamp[slots]) > 0).all(), "_stamp",
                         "the default table's ring is not in insertion order")
            refs[slots] += 1
        _require((refs == self._refs).all(), "_refs", "does not count the tables holding "
                 "each slot")
        _require((stored == (refs > 0)).all(), "_stamp", "must be -1 exactly at slots no "
                 "table holds")
        _require(top == n - int(stored.sum()), "_ctr", "free count does not match the stored "
                 "slots")
        free = self._free[:top]
        _require(((free >= 0) & (free < n)).all() and np.unique(free).size == top and
                 not stored[free].any(), "_free", "must list every free slot once")
        stamps = self._stamp[stored]
        _require(np.unique(stamps).size == stamps.size and
                 (not stamps.size or int(stamps.max()) < next_stamp), "_stamp",
                 "holds repeated stamps or stamps from next_stamp on")
        if self.per:
            self._check_trees(stored)
        # histories: stream rings of indices whose stamps precede next_stamp
        h = self._hist.shape[1]
        _require(((self._hist_len >= 0) & (self._hist_len <= h)).all() and
                 ((self._hist_pos >= 0) & (self._hist_pos < h)).all(), "_hist_len",
                 f"and _hist_pos must lie in [0, {h}]")
        _require(((self._hist >= -1) & (self._hist < next_stamp * n)).all(), "_hist",
                 "holds indices never stored")
        _require(((self._sent >= -1) & (self._sent < max(next_stamp, 1))).all(), "_sent",
                 "holds stamps never stored")
        if self._last_next.dtype.kind == "f":
            _require(bool(np.isfinite(self._last_next).all()), "_last_next",
                     "must be finite")
        if not 0 < self._max_priority <= MAX_PRIORITY:
            raise ValueError(f"max_priority {self._max_priority!r} must lie in (0, "
                             f"{MAX_PRIORITY:g}]")

    def _check_trees(self, stored: np.ndarray) -> None:
        """With PER: stored priorities in (0, max], every table's leaves its members'
        priorities (0 and +inf where empty), every inner node the sum (min) of its
        children."""
        prio, st, mt = self._prio, self._sum_t, self._min_t
        _require(bool(np.isfinite(prio).all()) and ((prio[stored] > 0) &
                                                    (prio[stored] <= MAX_PRIORITY)).all(),
                 "_prio", f"stored transitions need priorities in (0, {MAX_PRIORITY:g}]")
        _require(bool(np.isfinite(st).all() and (st >= 0).all() and (mt >= 0).all()), "_sum_t",
                 "and _min_t must hold finite non-negative sums and non-negative minima")
        for k in range(len(self.shares)):
            cap, base = int(self._cap[k]), 2 * int(self._off[k])
            ring = (self._head[k] + np.arange(self._size[k])) % cap
            leaves = np.zeros(cap)
            leaves[ring] = prio[self._ring[self._off[k] + ring]]
            _require((st[base + cap:base + 2 * cap] == leaves).all() and (
                mt[base + cap:base + 2 * cap] == np.where(leaves > 0, leaves, np.inf)).all(),
                "_sum_t", f"leaves of table {k} are not its transitions' priorities")
            j = np.arange(1, cap)
            _require((st[base + j] == st[base + 2 * j] + st[base + 2 * j + 1]).all(), "_sum_t",
                     "an inner node is not the sum of its children")
            _require((mt[base + j] == np.minimum(mt[base + 2 * j], mt[base + 2 * j + 1])).all(),
                     "_min_t", "an inner node is not the min of its children")


def _split(shares: np.ndarray, b: int, u: float) -> np.ndarray:
    """Counts per table summing to ``b``: each event table ``floor`` or ``ceil`` of its
    share·b, by systematic rounding with one uniform ``u`` (expected counts exactly share·b),
    the default table (index 0) the rest."""
    bounds = np.floor(np.cumsum(shares[1:]) * b + u)
    counts = np.diff(np.concatenate([[math.floor(u)], bounds])).astype(np.int64)
    return np.concatenate([[b - counts.sum()], counts]).astype(np.int64)


def _require(condition: bool | np.bool_, array: str, problem: str) -> None:
    if not condition:
        raise ValueError(f"{array} {problem}")


def sset_options(**values: Any) -> ReplayOptions:
    """A complete SSET record: ``values`` over :data:`BUFFER_DEFAULTS` with ``scheme="sset"``."""
    return dataclasses.replace(BUFFER_DEFAULTS, scheme="sset", **values)


def buffer_from_options(observation_space: gym.Space, action_space: gym.Space, capacity: int,
                        options: ReplayOptions, labels: Sequence[str] | None = None,
                        seed: int | None = None, streams: int = 1) -> Any:
    """The prioritised buffer a complete record names: an :class:`SSETReplayBuffer` for
    ``scheme="sset"`` (``streams``: the environments each ``add`` interleaves), else the
    clustered engine's ``XAReplayBuffer`` (PER is its one-cluster case)."""
    if options.scheme == "sset":
        return SSETReplayBuffer(observation_space, action_space, capacity, options, labels,
                                seed, streams)
    from xaer.replay.explanation_aware import XAReplayBuffer

    return XAReplayBuffer(observation_space, action_space, capacity, options, labels, seed)
