"""Compiled kernels of the clustered engine: per-cluster sum and min trees in one arena,
batched cluster-aware insertion with the S_min/S_max bounds, batched sampling with importance
weights, and batched priority updates. They take the engine's state, a ``ClusteredState``
of named arrays (``_state.py``), and change it in place.

Layout. Every cluster ``c`` owns ``positions`` ring positions in a shared arena starting at
its ``offset``: ``position_slot[offset + k]`` is the storage slot held at position ``k``, and
the cluster's sum and min trees live in ``sum_tree``/``min_tree`` at ``2 * offset + j`` for
node ``j`` in ``[1, 2 * positions)``, leaves at ``j = positions + k``. The tree needs no
power-of-two size: node ``j < positions`` has children ``2j`` and ``2j + 1``, so every leaf
descends from the root and a root-to-leaf descent picks a leaf in proportion to its value.
Positions form a FIFO ring (``head``, ``size``) so the oldest transition of a cluster sits at
``head``; with the lowest-priority drop the ring stays packed at ``head = 0`` and removals
fill the hole with the last position. Empty leaves hold 0 in the sum tree and +inf in the
min tree.

Free slots form a two-level bitset (summary words, then one bit per slot); an insertion
takes the first free slot at or after ``free_cursor``, so insertions sweep the storage
forward: the slots ahead of the cursor hold the oldest transitions, mostly evicted already,
and the storage writes stay nearly sequential. Every stored slot carries the stamp
(insertion number) of its transition, -1 when free; a sampled index is
``stamp * capacity + slot``, so an update whose stamp no longer matches refers to an evicted
transition and is ignored. Under ``eviction="reference"`` the bounds in force are the
counters ``reference_s_min``/``reference_s_max``, recomputed only when a cluster appears or
empties.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np
from numba.cpython.unsafe.numbers import trailing_zeros

from xaer.replay._state import (
    CHOICE_MAX,
    CHOICE_MIN,
    CHOICE_RANDOM,
    DROP_OLDEST,
    PRIO_AVG,
    PRIO_SUM,
    PRIO_WEIGHTED_AVG,
    cluster_id,
)

INF = np.inf
MIN_POSITIONS = 16
"""Fewest positions a growing cluster gets; a cluster holding far fewer transitions than
its positions (more than ``2 * size + SLACK``) is shrunk."""
SLACK = 4 * MIN_POSITIONS
_NO_INT = np.zeros(0, dtype=np.int64)


@nb.njit(cache=True, inline="always")
def _set_leaf(sum_t, min_t, base, cap, k, value, minval):
    """Set leaf ``k`` of the tree at ``base`` and refresh its ancestors."""
    j = cap + k
    sum_t[base + j] = value
    min_t[base + j] = minval
    j >>= 1
    while j >= 1:
        left = base + 2 * j
        sum_t[base + j] = sum_t[left] + sum_t[left + 1]
        a = min_t[left]
        b = min_t[left + 1]
        min_t[base + j] = a if a < b else b
        j >>= 1


@nb.njit(cache=True, inline="always")
def _put_leaf(sum_t, min_t, base, cap, k, value, minval, lazy, d_base, d_node, nd):
    """Set a leaf; with ``lazy`` only record it for ``_refresh`` (returns the new count)."""
    if not lazy:
        _set_leaf(sum_t, min_t, base, cap, k, value, minval)
        return nd
    sum_t[base + cap + k] = value
    min_t[base + cap + k] = minval
    d_base[nd] = base
    d_node[nd] = (cap + k) >> 1
    return nd + 1


@nb.njit(cache=True)
def _refresh(sum_t, min_t, d_base, d_node, nd):
    """Recompute the ancestors of recorded leaves, level by level so that independent
    loads overlap; a node's last refresh follows its children's, so trees end exact."""
    active = True
    while active:
        active = False
        for i in range(nd):
            j = d_node[i]
            if j < 1:
                continue
            active = True
            base = d_base[i]
            left = base + 2 * j
            sum_t[base + j] = sum_t[left] + sum_t[left + 1]
            a = min_t[left]
            m = min_t[left + 1]
            min_t[base + j] = a if a < m else m
            d_node[i] = j >> 1


@nb.njit(cache=True, inline="always")
def _argmin(min_t, base, cap):
    """The position of the smallest priority (leftmost among ties)."""
    j = 1
    while j < cap:
        left = 2 * j
        j = left if min_t[base + left] <= min_t[base + left + 1] else left + 1
    return j - cap


@nb.njit(cache=True, inline="always")
def _push_free(free, ctr, slot):
    """Mark ``slot`` free in the two-level bitset ``free`` (summary words first)."""
    n_sum = free.shape[0] - ctr.free_words
    w = slot >> 6
    free[n_sum + w] |= np.uint64(1) << np.uint64(slot & 63)
    free[w >> 6] |= np.uint64(1) << np.uint64(w & 63)
    ctr.free_count += 1


@nb.njit(cache=True, inline="always")
def _pop_free(free, ctr):
    """Take the first free slot at or after the cursor (wrapping), so that consecutive
    insertions sweep the storage forward."""
    n_words = ctr.free_words
    n_sum = free.shape[0] - n_words
    g = ctr.free_cursor
    w = g >> 6
    bits = free[n_sum + w] & ~((np.uint64(1) << np.uint64(g & 63)) - np.uint64(1))
    if bits == 0:
        # the next non-empty word after w, through the summary, wrapping once
        w += 1
        found = -1
        for _turn in range(2):
            sw = w >> 6
            while sw < n_sum:
                m = free[sw]
                if sw == w >> 6 and (w & 63):
                    m &= ~((np.uint64(1) << np.uint64(w & 63)) - np.uint64(1))
                if m != 0:
                    found = (sw << 6) + np.int64(trailing_zeros(m))
                    break
                sw += 1
            if found >= 0:
                break
            w = 0
        w = found
        bits = free[n_sum + w]
    slot = (w << 6) + np.int64(trailing_zeros(bits))
    word = free[n_sum + w] & ~(np.uint64(1) << np.uint64(slot & 63))
    free[n_sum + w] = word
    if word == 0:
        free[w >> 6] &= ~(np.uint64(1) << np.uint64(w & 63))
    ctr.free_count -= 1
    ctr.free_cursor = slot + 1 if slot + 1 < ctr.free_words * 64 else 0
    return slot


@nb.njit(cache=True)
def bounds(n_clusters, capacity, xi, bounded):
    """(S_min, S_max) for ``n_clusters`` non-empty clusters; unbounded: (N, N)."""
    if not bounded:
        return capacity, capacity
    c = max(n_clusters, 1)
    s_min = math.floor(max(1.0, capacity / (c * xi)))
    s_max = math.ceil(min(float(capacity), s_min + (xi - 1.0) * c * s_min))
    return s_min, s_max


@nb.njit(cache=True)
def current_bounds(state, xi):
    """The (S_min, S_max) in force: stored under the reference rule, else from the number of
    non-empty clusters (PER: one cluster, unbounded)."""
    rules = state.rules[0]
    ctr = state.counters[0]
    if rules.reference:
        return ctr.reference_s_min, ctr.reference_s_max
    return bounds(ctr.nonempty if rules.bounded else 1, rules.capacity, xi, rules.bounded)


@nb.njit(cache=True, inline="always")
def _evict(state, c, drop, clear):
    """Remove one transition of cluster ``c`` (its oldest, or its lowest-priority one).
    ``clear=False`` leaves the vacated leaf's value for the insertion that is about to
    overwrite that very position (the ring's next position, or the packed last one)."""
    cl = state.clusters[c]
    o = cl.offset
    base = 2 * o
    cp = cl.positions
    if drop == DROP_OLDEST:
        k = cl.head
        slot = state.position_slot[o + k]
        if clear:
            _set_leaf(state.sum_tree, state.min_tree, base, cp, k, 0.0, INF)
        cl.head = (k + 1) % cp
    else:
        k = _argmin(state.min_tree, base, cp)
        last = cl.size - 1
        slot = state.position_slot[o + k]
        if k != last:
            moved = state.position_slot[o + last]
            state.position_slot[o + k] = moved
            state.slots[moved].position = k
            v = state.sum_tree[base + cp + last]
            _set_leaf(state.sum_tree, state.min_tree, base, cp, k, v, v)
        if clear:
            _set_leaf(state.sum_tree, state.min_tree, base, cp, last, 0.0, INF)
    cl.size -= 1
    state.stamp[slot] = -1
    state.slots[slot].cluster = -1
    ctr = state.counters[0]
    _push_free(state.free_bits, ctr, slot)
    ctr.stored -= 1


@nb.njit(cache=True)
def _trim(state, s_max, drop):
    """Evict from every cluster above ``s_max`` until it holds ``s_max``."""
    clusters = state.clusters
    for d in range(clusters.shape[0]):
        while clusters[d].size > s_max:
            _evict(state, d, drop, True)


@nb.njit(cache=True, inline="always")
def _least_important(state, min_size, drop):
    """The cluster holding the oldest (or lowest-priority) transition among the non-empty
    clusters of at least ``min_size`` transitions: where a full buffer evicts."""
    victim = -1
    best = INF
    clusters = state.clusters
    for d in range(clusters.shape[0]):
        n = clusters[d].size
        if n >= min_size and n > 0:
            o = clusters[d].offset
            if drop == DROP_OLDEST:
                key = float(state.stamp[state.position_slot[o + clusters[d].head]])
            else:
                key = state.min_tree[2 * o + 1]
            if key < best:
                best = key
                victim = d
    return victim


@nb.njit(cache=True, inline="always")
def _append(state, c, p, i, out_slot, out_index, lazy, d_base, d_node, nd):
    """Store transition ``i`` of a batch with priority ``p`` at the end of cluster ``c``'s
    ring, in the first free slot (room must exist); returns the recorded-leaf count."""
    ctr = state.counters[0]
    cl = state.clusters[c]
    slot = _pop_free(state.free_bits, ctr)
    cp = cl.positions
    k = (cl.head + cl.size) % cp
    state.position_slot[cl.offset + k] = slot
    state.slots[slot].position = k
    state.slots[slot].cluster = c
    state.stamp[slot] = ctr.next_stamp
    out_index[i] = ctr.next_stamp * state.rules[0].capacity + slot
    ctr.next_stamp += 1
    nd = _put_leaf(state.sum_tree, state.min_tree, 2 * cl.offset, cp, k, p, p, lazy, d_base,
                   d_node, nd)
    cl.size += 1
    ctr.stored += 1
    out_slot[i] = slot
    return nd


@nb.njit(cache=True)
def _choose(cands, u, choice, clusters):
    """The cluster of one transition among its candidate clusters."""
    n = cands.shape[0]
    if n == 1:
        return cands[0]
    if choice == CHOICE_RANDOM:
        return cands[min(int(u * n), n - 1)]
    best = clusters[cands[0]].size
    for t in range(1, n):
        s = clusters[cands[t]].size
        if (choice == CHOICE_MIN and s < best) or (choice == CHOICE_MAX and s > best):
            best = s
    ties = 0
    for t in range(n):
        if clusters[cands[t]].size == best:
            ties += 1
    pick = min(int(u * ties), ties - 1)
    for t in range(n):
        if clusters[cands[t]].size == best:
            if pick == 0:
                return cands[t]
            pick -= 1
    return cands[0]


@nb.njit(cache=True)
def _needs_room(state, ids):
    """Whether some cluster could receive more insertions than it has free positions."""
    clusters = state.clusters
    capacity = state.rules[0].capacity
    count = np.zeros(clusters.shape[0], dtype=np.int64)
    for i in range(ids.shape[0]):
        count[ids[i]] += 1
    for c in range(clusters.shape[0]):
        if count[c] > 0 and min(clusters[c].size + count[c], capacity) > clusters[c].positions:
            return True
    return False


@nb.njit(cache=True)
def _has_slack(clusters):
    """Whether some cluster holds far fewer transitions than its positions."""
    found = False
    for c in range(clusters.shape[0]):
        found |= clusters[c].positions > 2 * clusters[c].size + SLACK
    return found


@nb.njit(cache=True)
def _add_bounded(state, cand_ptr, cand_ids, choice_u, prio, default_p, xi, out_slot,
                 out_index):
    """Insert a batch, one transition after another, keeping the cluster-size bounds.

    Before each insertion: a cluster that becomes non-empty changes C, and clusters above
    the new S_max are trimmed; a target cluster at S_max loses its oldest (or lowest)
    transition; otherwise a full buffer loses the oldest (or lowest) transition among the
    clusters holding at least S_min.

    One function on purpose: one compiled loop, as each insertion reads the bounds the
    previous one left, so the batch cannot be split into independent steps, and its helpers
    (eviction, ring moves, tree updates) are separate kernels already."""
    rules = state.rules[0]
    ctr = state.counters[0]
    clusters = state.clusters
    slots = state.slots
    stamp = state.stamp
    free = state.free_bits
    position_slot = state.position_slot
    sum_t = state.sum_tree
    min_t = state.min_tree
    capacity = rules.capacity
    bounded = rules.bounded
    drop = rules.drop
    s_min, s_max = bounds(ctr.nonempty, capacity, xi, bounded)
    given = prio.shape[0] > 0
    b = out_slot.shape[0]
    # oldest drop never reads the trees while inserting: refresh ancestors once at the end
    lazy = drop == DROP_OLDEST
    d_base = np.empty(2 * b if lazy else 0, dtype=np.int64)
    d_node = np.empty(2 * b if lazy else 0, dtype=np.int64)
    nd = 0
    for i in range(b):
        p = prio[i] if given else default_p
        # (written out, not an inlined helper: as one, it made this loop about 2x slower)
        lo = cand_ptr[i]
        if cand_ptr[i + 1] - lo == 1:
            c = cand_ids[lo]
        else:
            c = _choose(cand_ids[lo:cand_ptr[i + 1]], choice_u[i], rules.choice, clusters)
        cl = clusters[c]
        if cl.size == 0:
            ctr.nonempty += 1
            s_min, s_max = bounds(ctr.nonempty, capacity, xi, bounded)
            _trim(state, s_max, drop)
        if drop == DROP_OLDEST and cl.size >= s_max:
            # the new transition takes over the slot of the cluster's oldest, at the ring's
            # next position (the same position when the ring is full)
            cp = cl.positions
            o = cl.offset
            k = cl.head
            slot = position_slot[o + k]
            n = cl.size
            cl.head = k + 1 if k + 1 < cp else 0
            if ctr.free_count > 0:
                # the oldest's slot joins the free queue; take the queue's first instead
                stamp[slot] = -1
                slots[slot].cluster = -1
                _push_free(free, ctr, slot)
                slot = _pop_free(free, ctr)
                slots[slot].cluster = c
            if n != cp:
                nd = _put_leaf(sum_t, min_t, 2 * o, cp, k, 0.0, INF, lazy, d_base, d_node, nd)
                k = (k + n) % cp
            position_slot[o + k] = slot
            slots[slot].position = k
            stamp[slot] = ctr.next_stamp
            out_index[i] = ctr.next_stamp * capacity + slot
            ctr.next_stamp += 1
            nd = _put_leaf(sum_t, min_t, 2 * o, cp, k, p, p, lazy, d_base, d_node, nd)
            out_slot[i] = slot
            continue
        while True:
            if cl.size >= s_max:
                # (reached when the bounds just changed) the insertion reuses the vacated
                # position when the ring is full, or always for the lowest-priority drop
                _evict(state, c, drop, drop == DROP_OLDEST and cl.size != cl.positions)
                break
            if ctr.stored < capacity:
                break
            victim = _least_important(state, s_min, drop)
            _evict(state, victim, drop, True)
            if clusters[victim].size == 0 and victim != c:
                ctr.nonempty -= 1
                s_min, s_max = bounds(ctr.nonempty, capacity, xi, bounded)
                _trim(state, s_max, drop)
        nd = _append(state, c, p, i, out_slot, out_index, lazy, d_base, d_node, nd)
    if lazy:
        _refresh(sum_t, min_t, d_base, d_node, nd)


@nb.njit(cache=True)
def _resize_reference(state, xi):
    """The reference rule's bounds update, run when a cluster appears or empties: new bounds
    over the non-empty clusters; only if S_max changed, clusters above it are trimmed and
    both bounds stored (an unchanged S_max keeps the old S_min too, as the authors' code)."""
    ctr = state.counters[0]
    rules = state.rules[0]
    s_min, s_max = bounds(ctr.nonempty, rules.capacity, xi, True)
    if s_max == ctr.reference_s_max:
        return
    _trim(state, s_max, rules.drop)
    ctr.reference_s_min = s_min
    ctr.reference_s_max = s_max


@nb.njit(cache=True)
def _add_reference(state, cand_ptr, cand_ids, choice_u, prio, default_p, xi, out_slot,
                   out_index):
    """Insert a batch under the paper's reference eviction rule, one transition at a time.

    If the target cluster holds the stored S_max, or the buffer is full, the oldest (or
    lowest-priority) transition among the clusters holding at least the stored S_min leaves,
    whichever cluster it is in (so the target may overshoot S_max); then the transition joins
    its cluster. The bounds are recomputed (``_resize_reference``) only when a cluster empties
    or appears."""
    ctr = state.counters[0]
    capacity = state.rules[0].capacity
    drop = state.rules[0].drop
    choice = state.rules[0].choice
    given = prio.shape[0] > 0
    for i in range(out_slot.shape[0]):
        p = prio[i] if given else default_p
        lo = cand_ptr[i]
        if cand_ptr[i + 1] - lo == 1:
            c = cand_ids[lo]
        else:
            c = _choose(cand_ids[lo:cand_ptr[i + 1]], choice_u[i], choice, state.clusters)
        if state.clusters[c].size >= ctr.reference_s_max or ctr.stored >= capacity:
            victim = _least_important(state, ctr.reference_s_min, drop)
            _evict(state, victim, drop, True)
            if state.clusters[victim].size == 0:
                ctr.nonempty -= 1
                _resize_reference(state, xi)
        _append(state, c, p, i, out_slot, out_index, False, _NO_INT, _NO_INT, 0)
        if state.clusters[c].size == 1:
            ctr.nonempty += 1
            _resize_reference(state, xi)


@nb.njit(cache=True)
def add_kernel(state, cand_ptr, cand_ids, choice_u, prio, default_p, xi, out_slot, out_index,
               out_keep):
    """Insert a batch whose transition ``i`` may join the clusters
    ``cand_ids[cand_ptr[i]:cand_ptr[i + 1]]`` (one picked by the rules' cluster choice, with
    ``choice_u[i]`` breaking ties), with priorities ``prio`` (empty: ``default_p``).

    Returns (stored, slack). ``stored`` is False, and nothing has changed, when some cluster
    lacks the positions the batch may need (the caller grows clusters and calls again).
    Outputs: each transition's slot and index, and whether it survived its own batch;
    ``slack``: whether some cluster now holds far fewer transitions than its positions."""
    rules = state.rules[0]
    if rules.bounded and _needs_room(state, cand_ids):
        return False, False
    if rules.reference:
        _add_reference(state, cand_ptr, cand_ids, choice_u, prio, default_p, xi, out_slot,
                       out_index)
    else:
        _add_bounded(state, cand_ptr, cand_ids, choice_u, prio, default_p, xi, out_slot,
                     out_index)
    capacity = rules.capacity
    for i in range(out_slot.shape[0]):
        out_keep[i] = state.stamp[out_slot[i]] * capacity + out_slot[i] == out_index[i]
    return True, rules.bounded and _has_slack(state.clusters)


@nb.njit(cache=True)
def cluster_weights(state, s_min, w):
    """Unnormalised cluster weights ``w_c`` into ``w``; returns (their sum, P_min), P_min
    being the smallest joint probability P(c)·P(τ|c) over all stored transitions."""
    mode = state.rules[0].cluster_priority
    clusters = state.clusters
    sum_t = state.sum_tree
    min_t = state.min_tree
    total = 0.0
    for c in range(clusters.shape[0]):
        n = clusters[c].size
        if n == 0:
            w[c] = 0.0
            continue
        mass = sum_t[2 * clusters[c].offset + 1]
        if mode == PRIO_SUM:
            v = mass
        elif mode == PRIO_AVG:
            v = mass / n
        elif mode == PRIO_WEIGHTED_AVG:
            v = mass / n * min(1.0, n / s_min)
        else:
            v = 1.0
        w[c] = v
        total += v
    p_min = INF
    for c in range(clusters.shape[0]):
        if clusters[c].size > 0:
            base = 2 * clusters[c].offset
            q = (w[c] / total) * (min_t[base + 1] / sum_t[base + 1])
            if q < p_min:
                p_min = q
    return total, p_min


@nb.njit(cache=True)
def sample_kernel(state, u, xi, beta, out_slot, out_cluster, out_weight):
    """Draw a batch: each element picks its cluster (P(c)), then a transition inside it
    (P(τ|c)), and gets the weight (P_min / (P(c)·P(τ|c)))^β. ``u`` holds the uniform draws:
    one per element with one cluster, else two (cluster, then transition)."""
    s_min = current_bounds(state, xi)[0]
    clusters = state.clusters
    sum_t = state.sum_tree
    n_clusters = clusters.shape[0]
    w = np.empty(n_clusters)
    total, p_min = cluster_weights(state, s_min, w)
    cum = np.cumsum(w)
    last = n_clusters - 1
    while clusters[last].size == 0:
        last -= 1
    b = out_slot.shape[0]
    base = np.empty(b, dtype=np.int64)
    node = np.ones(b, dtype=np.int64)
    x = np.empty(b)
    for i in range(b):
        if n_clusters == 1:
            c = 0
            v = u[i]
        else:
            c = min(np.searchsorted(cum, u[2 * i] * total, side="right"), last)
            v = u[2 * i + 1]
        out_cluster[i] = c
        base[i] = 2 * clusters[c].offset
        x[i] = v * sum_t[base[i] + 1]
    # descend all elements level by level: their independent memory loads overlap
    active = True
    while active:
        active = False
        for i in range(b):
            j = node[i]
            cp = clusters[out_cluster[i]].positions
            if j >= cp:
                continue
            active = True
            left = 2 * j
            lv = sum_t[base[i] + left]
            if x[i] < lv:
                node[i] = left
            elif sum_t[base[i] + left + 1] > 0.0:
                x[i] -= lv
                node[i] = left + 1
            else:
                node[i] = left
    for i in range(b):
        c = out_cluster[i]
        mass = sum_t[base[i] + 1]
        joint = (w[c] / total) * (sum_t[base[i] + node[i]] / mass)
        out_weight[i] = (p_min / joint) ** beta
        out_slot[i] = state.position_slot[clusters[c].offset + node[i]
                                                 - clusters[c].positions]
        clusters[c].times_sampled += 1


@nb.njit(cache=True)
def update_kernel(state, indices, td, alpha, eps):
    """Set ``p = (|δ| + eps) ** alpha`` for each index still stored (indices checked by
    ``base.checked_priority_update``); returns the largest priority applied."""
    capacity = state.rules[0].capacity
    n = indices.shape[0]
    sum_t = state.sum_tree
    min_t = state.min_tree
    top = 0.0
    base = np.zeros(n, dtype=np.int64)
    node = np.zeros(n, dtype=np.int64)  # stale indices keep node 0: nothing to refresh
    for i in range(n):
        s = indices[i] % capacity
        if state.stamp[s] != indices[i] // capacity:
            continue
        p = (abs(td[i]) + eps) ** alpha
        if p > top:
            top = p
        slot = state.slots[s]
        cl = state.clusters[slot.cluster]
        base[i] = 2 * cl.offset
        leaf = cl.positions + slot.position
        sum_t[base[i] + leaf] = p
        min_t[base[i] + leaf] = p
        node[i] = leaf >> 1
    _refresh(sum_t, min_t, base, node, n)
    return top


@nb.njit(cache=True)
def relocate(src, dst, slots, clusters, c, src_positions, offset, positions):
    """Copy cluster ``c``'s ring (``size`` positions from ``head``, in its region of
    ``src_positions`` positions at ``offset`` in arena ``src``) to a fresh region of
    ``positions`` at ``offset`` in arena ``dst``, packed from position 0; rebuild its trees
    there and point the cluster at it."""
    cl = clusters[c]
    dbase = 2 * offset
    for k in range(positions):
        dst.sum_tree[dbase + positions + k] = 0.0
        dst.min_tree[dbase + positions + k] = INF
    o_off = cl.offset
    sbase = 2 * o_off
    for k in range(cl.size):
        at = (cl.head + k) % src_positions
        v = src.sum_tree[sbase + src_positions + at]
        dst.sum_tree[dbase + positions + k] = v
        dst.min_tree[dbase + positions + k] = v
        s = src.position_slot[o_off + at]
        dst.position_slot[offset + k] = s
        slots[s].position = k
    for j in range(positions - 1, 0, -1):
        left = dbase + 2 * j
        dst.sum_tree[dbase + j] = dst.sum_tree[left] + dst.sum_tree[left + 1]
        a = dst.min_tree[left]
        b = dst.min_tree[left + 1]
        dst.min_tree[dbase + j] = a if a < b else b
    cl.offset = offset
    cl.positions = positions
    cl.head = 0


@nb.njit(cache=True)
def compact(arena, clusters, order):
    """Slide every cluster's region (in ``order`` of increasing offset) down to close the
    gaps left by relocated clusters, keeping positions, heads and slot maps as they are;
    returns the new top of the arena."""
    top = 0
    for t in range(order.shape[0]):
        cl = clusters[order[t]]
        o = cl.offset
        cp = cl.positions
        if o != top:
            for k in range(cp):
                arena.position_slot[top + k] = arena.position_slot[o + k]
            for j in range(2 * cp):
                arena.sum_tree[2 * top + j] = arena.sum_tree[2 * o + j]
                arena.min_tree[2 * top + j] = arena.min_tree[2 * o + j]
            cl.offset = top
        top += cp
    return top


@nb.njit(cache=True)
def mask_candidates(masks, n_labels, how, with_how):
    """Candidate clusters of bit-mask explanations as (ptr, ids) and an error (code, row):
    code 1 for bits beyond ``n_labels``, 2 for an empty mask. With ``with_how`` the cluster
    of label ``l`` is ``cluster_id(l, how[i])`` (HOW+WHY), else ``l``."""
    b = masks.shape[0]
    ptr = np.zeros(b + 1, dtype=np.int64)
    ids = np.empty(b * n_labels, dtype=np.int64)
    n = 0
    one = np.uint64(1)
    for i in range(b):
        m = masks[i]
        if n_labels < 64 and (m >> np.uint64(n_labels)) != 0:
            return ptr, ids[:0], 1, i
        if m == 0:
            return ptr, ids[:0], 2, i
        for label in range(n_labels):
            if (m >> np.uint64(label)) & one:
                ids[n] = cluster_id(label, how[i]) if with_how else label
                n += 1
        ptr[i + 1] = n
    return ptr, ids[:n], 0, -1


@nb.njit(cache=True)
def write_rows(slots, keep, obs_dst, obs, next_dst, next_obs, act_dst, action, rew_dst, reward,
               term_dst, term):
    """Copy the rows of a batch that survived it into their slots (2-D row views)."""
    d_obs = obs.shape[1]
    d_act = action.shape[1]
    for i in range(slots.shape[0]):
        if not keep[i]:
            continue
        s = slots[i]
        for j in range(d_obs):
            obs_dst[s, j] = obs[i, j]
            next_dst[s, j] = next_obs[i, j]
        for j in range(d_act):
            act_dst[s, j] = action[i, j]
        rew_dst[s] = reward[i]
        term_dst[s] = term[i]


@nb.njit(cache=True)
def how_labels(hist, hist_len, reward):
    """HOW cluster of each reward (0 better, 1 worse): better when above the mean of the
    last ``len(hist)`` rewards, its own included. ``hist[:hist_len]`` holds the previous
    rewards, oldest first. Sums of float32 values in float64 are exact, so is the test."""
    window = hist.shape[0]
    b = reward.shape[0]
    total = 0.0
    for k in range(hist_len):
        total += np.float64(hist[k])
    out = np.empty(b, dtype=np.int64)
    n = hist_len
    for i in range(b):
        r = np.float64(reward[i])
        total += r
        n += 1
        if n > window:
            # the reward that leaves the window: from hist, or from this batch
            j = i - window
            total -= np.float64(hist[hist_len + j]) if j < 0 else np.float64(reward[j])
            n = window
        out[i] = 0 if r * n > total else 1
    return out


@nb.njit(cache=True)
def how_labels_decay(how_mean, window, reward):
    """HOW cluster of each reward under the reference's decaying mean, updating ``how_mean``
    (a ``HOW_MEAN`` record array) in place: once ``window`` values are in, the count shrinks
    by (window-1)/window before each push; the reward is pushed, then compared with the
    mean."""
    b = reward.shape[0]
    out = np.empty(b, dtype=np.int64)
    state = how_mean[0]
    n = state.count
    mean = state.mean
    shrink = (window - 1) / window
    for i in range(b):
        if int(n) >= window:
            n *= shrink
        r = np.float64(reward[i])
        mean += (r - mean) / (n + 1.0)
        n += 1.0
        out[i] = 0 if r > mean else 1
    state.count = n
    state.mean = mean
    return out


@nb.njit(cache=True)
def how_push(hist, hist_len, reward):
    """Append rewards to the HOW window (oldest first); returns its new length."""
    window = hist.shape[0]
    b = reward.shape[0]
    if b >= window:
        hist[:] = reward[b - window:]
        return window
    keep = min(hist_len, window - b)
    hist[:keep] = hist[hist_len - keep:hist_len].copy()
    hist[keep:keep + b] = reward
    return keep + b
