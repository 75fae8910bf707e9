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

The arrays saved by ``state_dict`` keep the names and layouts of earlier versions
(``_ctr``, ``_off``, ``_sum_t``, ...; see ``SAVED_NAMES``), so checkpoints stay loadable.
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
        table = np.zeros(len(next(iter(fields.values()))), dtype=dtype)
        for f, values in fields.items():
            table[f] = values
        tables[array] = table
    counters = np.array(arrays["_ctr"], dtype=np.int64, copy=True).view(COUNTERS)
    arena = (np.array(arrays[n], copy=True) for n in ("_sum_t", "_min_t", "_pos_slot"))
    return ClusteredState(rules, counters, tables["clusters"], tables["slots"], stamp,
                          np.array(arrays["_free"], copy=True), *arena)
