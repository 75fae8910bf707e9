"""The clustered engine's state as named arrays, and the cluster-id encoding.

Why this shape. The kernels (``_kernels.py``) are numba-compiled with ``cache=True``, so the
state must be something numba types cheaply at every call and can cache: a ``NamedTuple``
of NumPy arrays. Scalars that kernels update in place (the counters) cannot live in a tuple,
so they are one record of a structured array (``COUNTERS``), whose fields numba reads and
writes by name; per-cluster and per-slot values are structured arrays too (one row per
cluster, one per storage slot), so the whole state is nine named arrays, one tuple level
deep (each array in a tuple costs numba a little at every call: the whole tuple about a
microsecond more than passing its arrays one by one, so the engine makes one kernel call per
``add``, ``sample`` and ``update_priorities``). A numba ``jitclass`` would also name
everything, but functions taking one cannot be cached, and every process would recompile
the kernels.

The arrays saved by ``state_dict`` keep the short names the engine had before its state was
named (``_ctr``, ``_off``, ``_sum_t``, ...; see ``SAVED_NAMES``): the checkpoints xaer still
reads (versions 2 and 3 of ``xaer.training.runs``) and saved ``.npz`` buffers carry them,
so renaming them would make those files unreadable.
"""

from __future__ import annotations

from typing import NamedTuple

import numba as nb
import numpy as np

# -- the cluster-id encoding ---------------------------------------------------------------

HOW_NAMES = ("better", "worse")
"""HOW groups, by number: 0 = reward above the running mean, 1 = not above."""


@nb.njit(cache=True)
def cluster_id(label, how):
    """Cluster of WHY label number ``label`` in HOW group ``how`` under HOW+WHY (scalars or
    arrays). Scheme "how" is the one-label case (cluster = HOW group); scheme "why" uses the
    label number itself."""
    return 2 * label + how


def cluster_name(label: str, how: int) -> str:
    """Name of the HOW+WHY cluster of ``label`` in HOW group ``how``."""
    return f"{label}|{HOW_NAMES[how]}"


# -- record layouts ------------------------------------------------------------------------

COUNTERS = np.dtype([
    ("free_cursor", np.int64),      # where the next free-slot search starts
    ("free_count", np.int64),       # free storage slots
    ("stored", np.int64),           # stored transitions
    ("nonempty", np.int64),         # non-empty clusters (C of the bounds)
    ("next_stamp", np.int64),       # insertion number of the next transition
    ("free_words", np.int64),       # 64-slot words of the free bitset (after its summary)
    ("reference_s_min", np.int64),  # bounds in force under eviction="reference"
    ("reference_s_max", np.int64),
], align=True)
"""Scalar counters of the engine (one record). Its int64 fields, in this order, are saved as
the array ``_ctr``."""

CLUSTER = np.dtype([
    ("offset", np.int64),           # first arena position of the cluster's region
    ("positions", np.int64),        # positions it owns (its ring's and trees' size)
    ("head", np.int64),             # ring position of its oldest transition
    ("size", np.int64),             # transitions it holds
    ("times_sampled", np.int64),
], align=True)
"""One row per cluster."""

SLOT = np.dtype([("cluster", np.int32), ("position", np.int32)], align=True)
"""One row per storage slot: the cluster holding it (-1: free) and its ring position."""

HOW_MEAN = np.dtype([("count", np.float64), ("mean", np.float64)], align=True)
"""The decaying HOW mean (``how_mean="decay"``): its (shrinking) count and value."""

DROP_OLDEST, DROP_LOWEST = 0, 1
CHOICE_MIN, CHOICE_MAX, CHOICE_RANDOM = 0, 1, 2
PRIO_SUM, PRIO_AVG, PRIO_WEIGHTED_AVG, PRIO_UNIFORM = 0, 1, 2, 3

RULES = np.dtype([
    ("capacity", np.int64),
    ("bounded", np.bool_),          # cluster sizes kept within S_min/S_max (not PER)
    ("reference", np.bool_),        # eviction="reference"
    ("choice", np.int64),           # CHOICE_*: cluster of a transition with several labels
    ("drop", np.int64),             # DROP_*: which transition of a cluster leaves first
    ("cluster_priority", np.int64),  # PRIO_*: how clusters are weighted when sampling
], align=True)
"""The engine's fixed rules (one record), set at construction."""


class Arena(NamedTuple):
    """Cluster regions: ``position_slot[offset + k]`` is the storage slot at ring position
    ``k``; the cluster's sum and min trees are nodes ``2 * offset + j``, j in [1, 2·positions),
    leaves at ``j = positions + k`` (0 and +inf when empty)."""

    sum_tree: np.ndarray      # float64 (2A,)
    min_tree: np.ndarray      # float64 (2A,)
    position_slot: np.ndarray  # int32 (A,)


class ClusteredState(NamedTuple):
    """Everything the kernels read and change (layout: ``_kernels``)."""

    rules: np.ndarray          # RULES (1,)
    counters: np.ndarray       # COUNTERS (1,)
    clusters: np.ndarray       # CLUSTER (clusters,)
    slots: np.ndarray          # SLOT (capacity,)
    stamp: np.ndarray          # int64 (capacity,): insertion number per slot, -1 when free
    free_bits: np.ndarray      # uint64: the two-level free-slot bitset (summary words first)
    sum_tree: np.ndarray       # the arena (see ``Arena``)
    min_tree: np.ndarray
    position_slot: np.ndarray

    @property
    def arena(self) -> Arena:
        """The arena's three arrays (for ``relocate`` and ``compact``)."""
        return Arena(self.sum_tree, self.min_tree, self.position_slot)


def new_arena(positions: int) -> Arena:
    """An empty arena of ``positions`` positions."""
    return Arena(np.zeros(2 * positions, dtype=np.float64),
                 np.full(2 * positions, np.inf, dtype=np.float64),
                 np.zeros(positions, dtype=np.int32))


def new_state(rules: np.ndarray, stamp: np.ndarray, n_clusters: int,
              arena_positions: int) -> ClusteredState:
    """An empty state: every slot free, ``n_clusters`` clusters owning no positions."""
    n = int(rules[0]["capacity"])
    words = (n + 63) // 64
    n_sum = (words + 63) // 64
    free_bits = np.zeros(n_sum + words, dtype=np.uint64)
    bits = np.zeros(words * 64, dtype=np.bool_)
    bits[:n] = True
    free_bits[n_sum:] = np.packbits(bits, bitorder="little").view(np.uint64)
    summary = np.zeros(n_sum * 64, dtype=np.bool_)
    summary[:words] = True
    free_bits[:n_sum] = np.packbits(summary, bitorder="little").view(np.uint64)
    counters = np.zeros(1, dtype=COUNTERS)
    counters[0] = (0, n, 0, 0, 0, words, 1, n)
    slots = np.zeros(n, dtype=SLOT)
    slots["cluster"] = -1
    return ClusteredState(rules, counters, np.zeros(n_clusters, dtype=CLUSTER), slots, stamp,
                          free_bits, *new_arena(arena_positions))


# -- persistence ---------------------------------------------------------------------------

SAVED_NAMES = {
    "_slot_cluster": ("slots", "cluster"), "_slot_pos": ("slots", "position"),
    "_free": ("free_bits", None), "_ctr": ("counters", None),
    "_off": ("clusters", "offset"), "_cap": ("clusters", "positions"),
    "_head": ("clusters", "head"), "_size": ("clusters", "size"),
    "_times": ("clusters", "times_sampled"), "_sum_t": ("sum_tree", None),
    "_min_t": ("min_tree", None), "_pos_slot": ("position_slot", None),
}
"""Saved array name -> (state array, record field) of the state's arrays."""

_RECORDS = {"slots": SLOT, "clusters": CLUSTER}


def saved_arrays(state: ClusteredState) -> dict[str, np.ndarray]:
    """The state's arrays under their saved names (views, not copies)."""
    out = {}
    for name, (array, field) in SAVED_NAMES.items():
        if array == "counters":
            out[name] = state.counters.view(np.int64)
        elif field is None:
            out[name] = getattr(state, array)
        else:
            out[name] = getattr(state, array)[field]
    return out


def state_from_saved(rules: np.ndarray, stamp: np.ndarray,
                     arrays: dict[str, np.ndarray]) -> ClusteredState:
    """The state whose saved arrays are ``arrays`` (copied), checked by ``saved_arrays``'s
    names and dtypes beforehand."""
    tables = {}
    for array, dtype in _RECORDS.items():
        fields = {f: arrays[n] for n, (a, f) in SAVED_NAMES.items() if a == array}
        lengths = {n: len(arrays[n]) for n, (a, _) in SAVED_NAMES.items() if a == array}
        if len(set(lengths.values())) != 1:
            raise ValueError(f"arrays {sorted(lengths)} must have one length, got {lengths}")
        table = np.zeros(len(next(iter(fields.values()))), dtype=dtype)
        for f, values in fields.items():
            table[f] = values
        tables[array] = table
    counters = np.array(arrays["_ctr"], dtype=np.int64, copy=True).view(COUNTERS)
    arena = (np.array(arrays[n], copy=True) for n in ("_sum_t", "_min_t", "_pos_slot"))
    return ClusteredState(rules, counters, tables["clusters"], tables["slots"], stamp,
                          np.array(arrays["_free"], copy=True), *arena)


def check_state(state: ClusteredState, arena_top: int, max_priority: float) -> None:
    """Raise ``ValueError`` naming the saved array of ``state`` that breaks an invariant of
    the engine. The kernels index with these arrays unchecked, so a state that passes cannot
    make them read or write out of bounds; together the checks are the structural invariants
    the kernels keep (regions, rings, slot bookkeeping, trees, free bitset, counters).

    One function on purpose: it is a list, one check after another, each naming its array,
    in the order the later ones rely on (a ring is checked only once its region is)."""
    rules, ctr = state.rules[0], state.counters[0]
    n = int(rules["capacity"])
    table = state.clusters
    k_count = table.shape[0]
    off, cap, head, size, times = (table[f].astype(np.int64) for f in (
        "offset", "positions", "head", "size", "times_sampled"))
    positions = state.position_slot.shape[0]
    _require(state.sum_tree.shape == (2 * positions,) == state.min_tree.shape, "_sum_t",
             f"and _min_t must have 2 × {positions} entries (twice _pos_slot's)")
    _require(0 <= arena_top <= positions, "arena_top",
             f"{arena_top} must lie in [0, {positions}]")
    _require((cap >= 0).all() and (off >= 0).all() and (off + cap <= arena_top).all(), "_off",
             f"and _cap: cluster regions must lie in [0, arena_top = {arena_top})")
    owned = np.flatnonzero(cap > 0)
    order = owned[np.argsort(off[owned], kind="stable")]
    _require((off[order][:-1] + cap[order][:-1] <= off[order][1:]).all(), "_off",
             "cluster regions overlap")
    _require(((size >= 0) & (size <= cap)).all(), "_size", "must lie in [0, _cap]")
    _require(np.where(cap > 0, (head >= 0) & (head < np.maximum(cap, 1)), head == 0).all(),
             "_head", "must lie in [0, _cap)")
    _require((times >= 0).all(), "_times", "must be non-negative")
    if rules["drop"] == DROP_LOWEST:
        _require((head == 0).all(), "_head", "must be 0 when the lowest priority is dropped")
    if not rules["bounded"]:
        _require(k_count == 1 and off[0] == 0 and cap[0] == n, "_cap",
                 f"PER keeps one cluster owning all {n} positions")
    _require(((state.position_slot >= 0) & (state.position_slot < n)).all(), "_pos_slot",
             f"must hold slots in [0, {n})")

    # slots, stamps and rings: every stored slot sits at a ring position of its cluster,
    # and that position points back at it (so rings and slots are in bijection)
    sc, sp = state.slots["cluster"].astype(np.int64), state.slots["position"].astype(np.int64)
    _require(((sc >= -1) & (sc < k_count)).all(), "_slot_cluster",
             f"must hold cluster ids in [-1, {k_count})")
    live = sc >= 0
    stamp = state.stamp
    _require((stamp >= -1).all() and ((stamp >= 0) == live).all(), "_stamp",
             "must be -1 exactly at free slots (_slot_cluster -1)")
    slot = np.flatnonzero(live)
    c, p = sc[slot], sp[slot]
    _require(((p >= 0) & (p < cap[c])).all(), "_slot_pos",
             "must hold positions inside the slot's cluster region")
    ring = (p - head[c]) % np.maximum(cap[c], 1)
    _require((ring < size[c]).all(), "_slot_pos", "points outside its cluster's ring")
    _require((np.bincount(c, minlength=k_count) == size).all(), "_size",
             "does not match the stored slots of each cluster")
    _require((state.position_slot[off[c] + p] == slot).all(), "_pos_slot",
             "does not point back at the slots stored there")
    stamps = stamp[slot]
    next_stamp = int(ctr["next_stamp"])
    _require(np.unique(stamps).size == stamps.size, "_stamp", "holds repeated stamps")
    _require(not stamps.size or int(stamps.max()) < next_stamp, "_ctr",
             f"next_stamp {next_stamp} is not above every stored stamp")
    _require(0 <= next_stamp <= max_stamp(n), "_ctr",
             f"next_stamp {next_stamp} must lie in [0, {max_stamp(n)}]")
    if rules["drop"] == DROP_OLDEST and slot.size:
        by_ring = np.lexsort((ring, c))
        same = c[by_ring][1:] == c[by_ring][:-1]
        _require((np.diff(stamps[by_ring])[same] > 0).all(), "_stamp",
                 "rings are not in insertion order")

    # trees: live leaves hold a priority in (0, max] (both trees), the others 0 and +inf;
    # every inner node is the sum (min) of its children, exactly as the kernels write them
    cluster = np.repeat(np.arange(k_count), cap)
    k = _ranks(cap)
    leaf = 2 * off[cluster] + cap[cluster] + k
    in_ring = (k - head[cluster]) % np.maximum(cap[cluster], 1) < size[cluster]
    st, mt = state.sum_tree, state.min_tree
    _require(bool(np.isfinite(st).all() and (st >= 0).all()), "_sum_t",
             "must hold finite non-negative sums")
    _require(bool((mt >= 0).all()), "_min_t", "must hold non-negative minima or +inf")
    values = st[leaf[in_ring]]
    _require(((values > 0) & (values <= max_priority)).all()
             and (mt[leaf[in_ring]] == values).all(), "_sum_t",
             f"stored transitions need priorities in (0, {max_priority:g}] in both trees")
    _require((st[leaf[~in_ring]] == 0).all() and (mt[leaf[~in_ring]] == np.inf).all(),
             "_min_t", "empty positions must hold 0 (sum tree) and +inf (min tree)")
    inner_count = np.maximum(cap - 1, 0)
    inner = np.repeat(np.arange(k_count), inner_count)
    j = 1 + _ranks(inner_count)
    base = 2 * off[inner]
    _require((st[base + j] == st[base + 2 * j] + st[base + 2 * j + 1]).all(), "_sum_t",
             "an inner node is not the sum of its children")
    _require((mt[base + j] == np.minimum(mt[base + 2 * j], mt[base + 2 * j + 1])).all(),
             "_min_t", "an inner node is not the min of its children")

    # the free bitset and the counters
    words = (n + 63) // 64
    n_sum = (words + 63) // 64
    free = state.free_bits
    _require(int(ctr["free_words"]) == words and free.shape == (n_sum + words,), "_free",
             f"must be {n_sum} summary words and {words} slot words")
    bits = np.unpackbits(free[n_sum:].view(np.uint8), bitorder="little").astype(bool)
    _require((bits[:n] == ~live).all() and not bits[n:].any(), "_free",
             "does not mark exactly the free slots")
    summary = np.unpackbits(free[:n_sum].view(np.uint8), bitorder="little").astype(bool)
    _require((summary[:words] == (free[n_sum:] != 0)).all() and not summary[words:].any(),
             "_free", "summary words do not match the slot words")
    stored = int(slot.size)
    _require(int(ctr["stored"]) == stored and int(ctr["free_count"]) == n - stored, "_ctr",
             f"stored and free_count must be {stored} and {n - stored}")
    _require(int(ctr["nonempty"]) == int((size > 0).sum()), "_ctr",
             "nonempty does not count the non-empty clusters")
    _require(0 <= int(ctr["free_cursor"]) < words * 64, "_ctr",
             f"free_cursor must lie in [0, {words * 64})")
    s_min, s_max = int(ctr["reference_s_min"]), int(ctr["reference_s_max"])
    _require(1 <= s_min <= s_max <= n, "_ctr",
             f"reference bounds ({s_min}, {s_max}) must satisfy 1 <= S_min <= S_max <= {n}")


def max_stamp(capacity: int) -> int:
    """The largest insertion number a loaded state may hold: indices (stamp · capacity +
    slot) then stay far inside int64."""
    return 2**62 // capacity


def _ranks(counts: np.ndarray) -> np.ndarray:
    """0, 1, ..., counts[0] - 1, 0, 1, ..., counts[1] - 1, ...: positions within each run."""
    return np.arange(int(counts.sum())) - np.repeat(np.cumsum(counts) - counts, counts)


def _require(condition: bool | np.bool_, array: str, problem: str) -> None:
    if not condition:
        raise ValueError(f"{array} {problem}")
