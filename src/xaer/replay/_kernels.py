"""Compiled kernels of the prioritised buffers: per-cluster sum and min trees in one arena,
batched cluster-aware insertion with the S_min/S_max bounds, batched sampling with importance
weights, and batched priority updates.

Layout. Every cluster ``c`` owns ``cap[c]`` *positions* in a shared arena starting at
``off[c]``: ``pos_slot[off[c] + k]`` is the storage slot held at position ``k``, and the
cluster's sum and min trees live in ``sum_t``/``min_t`` at ``2 * off[c] + j`` for node
``j`` in ``[1, 2 * cap[c])``, leaves at ``j = cap[c] + k``. The tree needs no power-of-two
size: node ``j < cap`` has children ``2j`` and ``2j + 1``, so every leaf descends from the root
and a root-to-leaf descent picks a leaf in proportion to its value. Positions form a FIFO ring
(``head[c]``, ``size[c]``) so the oldest transition of a cluster sits at ``head[c]``; with the
lowest-priority drop the ring stays packed at ``head = 0`` and removals fill the hole with the
last position. Empty leaves hold 0 in the sum tree and +inf in the min tree.

Counters (``ctr``): the free-slot cursor, free slots, stored transitions, non-empty
clusters, next stamp, words of the free bitset, and the (S_min, S_max) in force under the
reference eviction rule (which recomputes them only when a cluster appears or empties).
Free slots form a two-level bitset (summary words, then one bit per slot); an insertion
takes the first free slot at or after the cursor, so insertions sweep the storage forward:
the slots ahead of the cursor hold the oldest transitions, mostly evicted already, and the
storage writes stay nearly sequential.
Every stored slot carries the stamp (insertion number) of its transition, -1 when free; a
sampled index is ``stamp * capacity + slot``, so an update whose stamp no longer matches
refers to an evicted transition and is ignored.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np
from numba.cpython.unsafe.numbers import trailing_zeros

FREE_HEAD, FREE_COUNT, TOTAL, NONEMPTY, NEXT_STAMP, FREE_WORDS, REF_SMIN, REF_SMAX = range(8)
N_COUNTERS = 8
CHOICE_MIN, CHOICE_MAX, CHOICE_RANDOM = 0, 1, 2
DROP_OLDEST, DROP_LOWEST = 0, 1
PRIO_SUM, PRIO_AVG, PRIO_WEIGHTED_AVG, PRIO_UNIFORM = 0, 1, 2, 3
INF = np.inf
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
    n_sum = free.shape[0] - ctr[FREE_WORDS]
    w = slot >> 6
    free[n_sum + w] |= np.uint64(1) << np.uint64(slot & 63)
    free[w >> 6] |= np.uint64(1) << np.uint64(w & 63)
    ctr[FREE_COUNT] += 1


@nb.njit(cache=True, inline="always")
def _pop_free(free, ctr):
    """Take the first free slot at or after the cursor (wrapping), so that consecutive
    insertions sweep the storage forward."""
    n_words = ctr[FREE_WORDS]
    n_sum = free.shape[0] - n_words
    g = ctr[FREE_HEAD]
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
    ctr[FREE_COUNT] -= 1
    ctr[FREE_HEAD] = slot + 1 if slot + 1 < ctr[FREE_WORDS] * 64 else 0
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


@nb.njit(cache=True, inline="always")
def _evict(c, drop, sum_t, min_t, pos_slot, off, cap, head, size, stamp, slot_cluster,
           slot_pos, free_stack, ctr, clear):
    """Remove one transition of cluster ``c`` (its oldest, or its lowest-priority one).
    ``clear=False`` leaves the vacated leaf's value for the insertion that is about to
    overwrite that very position (the ring's next position, or the packed last one)."""
    base = 2 * off[c]
    cp = cap[c]
    o = off[c]
    if drop == DROP_OLDEST:
        k = head[c]
        slot = pos_slot[o + k]
        if clear:
            _set_leaf(sum_t, min_t, base, cp, k, 0.0, INF)
        head[c] = (k + 1) % cp
    else:
        k = _argmin(min_t, base, cp)
        last = size[c] - 1
        slot = pos_slot[o + k]
        if k != last:
            moved = pos_slot[o + last]
            pos_slot[o + k] = moved
            slot_pos[moved] = k
            v = sum_t[base + cp + last]
            _set_leaf(sum_t, min_t, base, cp, k, v, v)
        if clear:
            _set_leaf(sum_t, min_t, base, cp, last, 0.0, INF)
    size[c] -= 1
    stamp[slot] = -1
    slot_cluster[slot] = -1
    _push_free(free_stack, ctr, slot)
    ctr[TOTAL] -= 1


@nb.njit(cache=True)
def _trim(s_max, drop, sum_t, min_t, pos_slot, off, cap, head, size, stamp, slot_cluster,
          slot_pos, free_stack, ctr):
    """Evict from every cluster above ``s_max`` until it holds ``s_max``."""
    for d in range(size.shape[0]):
        while size[d] > s_max:
            _evict(d, drop, sum_t, min_t, pos_slot, off, cap, head, size, stamp,
                   slot_cluster, slot_pos, free_stack, ctr, True)


@nb.njit(cache=True, inline="always")
def _least_important(min_size, drop, min_t, pos_slot, off, head, size, stamp):
    """The cluster holding the oldest (or lowest-priority) transition among the non-empty
    clusters of at least ``min_size`` transitions: where a full buffer evicts."""
    victim = -1
    best = INF
    for d in range(size.shape[0]):
        if size[d] >= min_size and size[d] > 0:
            if drop == DROP_OLDEST:
                key = float(stamp[pos_slot[off[d] + head[d]]])
            else:
                key = min_t[2 * off[d] + 1]
            if key < best:
                best = key
                victim = d
    return victim


@nb.njit(cache=True, inline="always")
def _append(c, p, i, capacity, sum_t, min_t, pos_slot, off, cap, head, size, stamp,
            slot_cluster, slot_pos, free_stack, ctr, out_slot, out_index, lazy, d_base, d_node,
            nd):
    """Store transition ``i`` of a batch with priority ``p`` at the end of cluster ``c``'s
    ring, in the first free slot (room must exist); returns the recorded-leaf count."""
    slot = _pop_free(free_stack, ctr)
    cp = cap[c]
    k = (head[c] + size[c]) % cp
    pos_slot[off[c] + k] = slot
    slot_pos[slot] = k
    slot_cluster[slot] = c
    stamp[slot] = ctr[NEXT_STAMP]
    out_index[i] = ctr[NEXT_STAMP] * capacity + slot
    ctr[NEXT_STAMP] += 1
    nd = _put_leaf(sum_t, min_t, 2 * off[c], cp, k, p, p, lazy, d_base, d_node, nd)
    size[c] += 1
    ctr[TOTAL] += 1
    out_slot[i] = slot
    return nd


@nb.njit(cache=True)
def _choose(cands, u, choice, size):
    """The cluster of one transition among its candidate clusters."""
    n = cands.shape[0]
    if n == 1:
        return cands[0]
    if choice == CHOICE_RANDOM:
        return cands[min(int(u * n), n - 1)]
    best = size[cands[0]]
    for t in range(1, n):
        s = size[cands[t]]
        if (choice == CHOICE_MIN and s < best) or (choice == CHOICE_MAX and s > best):
            best = s
    ties = 0
    for t in range(n):
        if size[cands[t]] == best:
            ties += 1
    pick = min(int(u * ties), ties - 1)
    for t in range(n):
        if size[cands[t]] == best:
            if pick == 0:
                return cands[t]
            pick -= 1
    return cands[0]


@nb.njit(cache=True)
def add_kernel(cand_ptr, cand_ids, choice_u, prio, default_p, choice, drop, bounded, xi,
               capacity, sum_t, min_t, pos_slot, off, cap, head, size, stamp, slot_cluster,
               slot_pos, free_stack, ctr, out_slot, out_index, out_keep):
    """Insert a batch, one transition after another, keeping the cluster-size bounds.

    Before each insertion: a cluster that becomes non-empty changes C, and clusters above
    the new S_max are trimmed; a target cluster at S_max loses its oldest (or lowest)
    transition; otherwise a full buffer loses the oldest (or lowest) transition among the
    clusters holding at least S_min. Requires ``cap[c] > size[c]`` room for every insertion
    (the caller grows clusters beforehand). ``prio`` gives each new priority, or is empty
    for ``default_p``. Outputs: slots, indices, and whether each transition survived its
    own batch."""
    s_min, s_max = bounds(ctr[NONEMPTY], capacity, xi, bounded)
    given = prio.shape[0] > 0
    b = out_slot.shape[0]
    # oldest drop never reads the trees while inserting: refresh ancestors once at the end
    lazy = drop == DROP_OLDEST
    d_base = np.empty(2 * b if lazy else 0, dtype=np.int64)
    d_node = np.empty(2 * b if lazy else 0, dtype=np.int64)
    nd = 0
    for i in range(b):
        p = prio[i] if given else default_p
        lo = cand_ptr[i]
        if cand_ptr[i + 1] - lo == 1:
            c = cand_ids[lo]
        else:
            c = _choose(cand_ids[lo:cand_ptr[i + 1]], choice_u[i], choice, size)
        if size[c] == 0:
            ctr[NONEMPTY] += 1
            s_min, s_max = bounds(ctr[NONEMPTY], capacity, xi, bounded)
            _trim(s_max, drop, sum_t, min_t, pos_slot, off, cap, head, size, stamp,
                  slot_cluster, slot_pos, free_stack, ctr)
        if drop == DROP_OLDEST and size[c] >= s_max:
            # the new transition takes over the slot of the cluster's oldest, at the ring's
            # next position (the same position when the ring is full)
            cp = cap[c]
            o = off[c]
            k = head[c]
            slot = pos_slot[o + k]
            n = size[c]
            head[c] = k + 1 if k + 1 < cp else 0
            if ctr[FREE_COUNT] > 0:
                # the oldest's slot joins the free queue; take the queue's first instead
                stamp[slot] = -1
                slot_cluster[slot] = -1
                _push_free(free_stack, ctr, slot)
                slot = _pop_free(free_stack, ctr)
                slot_cluster[slot] = c
            if n != cp:
                nd = _put_leaf(sum_t, min_t, 2 * o, cp, k, 0.0, INF, lazy, d_base, d_node, nd)
                k = (k + n) % cp
            pos_slot[o + k] = slot
            slot_pos[slot] = k
            stamp[slot] = ctr[NEXT_STAMP]
            out_index[i] = ctr[NEXT_STAMP] * capacity + slot
            ctr[NEXT_STAMP] += 1
            nd = _put_leaf(sum_t, min_t, 2 * o, cp, k, p, p, lazy, d_base, d_node, nd)
            out_slot[i] = slot
            continue
        while True:
            if size[c] >= s_max:
                # (reached when the bounds just changed) the insertion reuses the vacated
                # position when the ring is full, or always for the lowest-priority drop
                clear = drop == DROP_OLDEST and size[c] != cap[c]
                _evict(c, drop, sum_t, min_t, pos_slot, off, cap, head, size, stamp,
                       slot_cluster, slot_pos, free_stack, ctr, clear)
                break
            if ctr[TOTAL] < capacity:
                break
            victim = _least_important(s_min, drop, min_t, pos_slot, off, head, size, stamp)
            _evict(victim, drop, sum_t, min_t, pos_slot, off, cap, head, size, stamp,
                   slot_cluster, slot_pos, free_stack, ctr, True)
            if size[victim] == 0 and victim != c:
                ctr[NONEMPTY] -= 1
                s_min, s_max = bounds(ctr[NONEMPTY], capacity, xi, bounded)
                _trim(s_max, drop, sum_t, min_t, pos_slot, off, cap, head, size, stamp,
                      slot_cluster, slot_pos, free_stack, ctr)
        nd = _append(c, p, i, capacity, sum_t, min_t, pos_slot, off, cap, head, size, stamp,
                     slot_cluster, slot_pos, free_stack, ctr, out_slot, out_index, lazy, d_base,
                     d_node, nd)
    if lazy:
        _refresh(sum_t, min_t, d_base, d_node, nd)
    for i in range(b):
        out_keep[i] = stamp[out_slot[i]] * capacity + out_slot[i] == out_index[i]


@nb.njit(cache=True)
def _resize_reference(capacity, xi, drop, sum_t, min_t, pos_slot, off, cap, head, size, stamp,
                      slot_cluster, slot_pos, free_stack, ctr):
    """The reference rule's bounds update, run when a cluster appears or empties: new bounds
    over the non-empty clusters; only if S_max changed, clusters above it are trimmed and
    both bounds stored (an unchanged S_max keeps the old S_min too, as the authors' code)."""
    s_min, s_max = bounds(ctr[NONEMPTY], capacity, xi, True)
    if s_max == ctr[REF_SMAX]:
        return
    _trim(s_max, drop, sum_t, min_t, pos_slot, off, cap, head, size, stamp, slot_cluster,
          slot_pos, free_stack, ctr)
    ctr[REF_SMIN] = s_min
    ctr[REF_SMAX] = s_max


@nb.njit(cache=True)
def add_kernel_reference(cand_ptr, cand_ids, choice_u, prio, default_p, choice, drop, xi,
                         capacity, sum_t, min_t, pos_slot, off, cap, head, size, stamp,
                         slot_cluster, slot_pos, free_stack, ctr, out_slot, out_index, out_keep):
    """Insert a batch under the paper's reference eviction rule, one transition at a time.

    If the target cluster holds the stored S_max, or the buffer is full, the oldest (or
    lowest-priority) transition among the clusters holding at least the stored S_min leaves,
    whichever cluster it is in (so the target may overshoot S_max); then the transition joins
    its cluster. The bounds are recomputed (``_resize_reference``) only when a cluster empties
    or appears. Same room requirement and outputs as ``add_kernel``."""
    given = prio.shape[0] > 0
    b = out_slot.shape[0]
    for i in range(b):
        p = prio[i] if given else default_p
        lo = cand_ptr[i]
        if cand_ptr[i + 1] - lo == 1:
            c = cand_ids[lo]
        else:
            c = _choose(cand_ids[lo:cand_ptr[i + 1]], choice_u[i], choice, size)
        if size[c] >= ctr[REF_SMAX] or ctr[TOTAL] >= capacity:
            victim = _least_important(ctr[REF_SMIN], drop, min_t, pos_slot, off, head, size,
                                      stamp)
            _evict(victim, drop, sum_t, min_t, pos_slot, off, cap, head, size, stamp,
                   slot_cluster, slot_pos, free_stack, ctr, True)
            if size[victim] == 0:
                ctr[NONEMPTY] -= 1
                _resize_reference(capacity, xi, drop, sum_t, min_t, pos_slot, off, cap, head,
                                  size, stamp, slot_cluster, slot_pos, free_stack, ctr)
        _append(c, p, i, capacity, sum_t, min_t, pos_slot, off, cap, head, size, stamp,
                slot_cluster, slot_pos, free_stack, ctr, out_slot, out_index, False, _NO_INT,
                _NO_INT, 0)
        if size[c] == 1:
            ctr[NONEMPTY] += 1
            _resize_reference(capacity, xi, drop, sum_t, min_t, pos_slot, off, cap, head,
                              size, stamp, slot_cluster, slot_pos, free_stack, ctr)
    for i in range(b):
        out_keep[i] = stamp[out_slot[i]] * capacity + out_slot[i] == out_index[i]


@nb.njit(cache=True)
def cluster_weights(sum_t, min_t, off, size, mode, s_min, w):
    """Unnormalised cluster weights ``w_c`` into ``w``; returns (their sum, P_min), P_min
    being the smallest joint probability P(c)·P(τ|c) over all stored transitions."""
    total = 0.0
    for c in range(size.shape[0]):
        n = size[c]
        if n == 0:
            w[c] = 0.0
            continue
        mass = sum_t[2 * off[c] + 1]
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
    for c in range(size.shape[0]):
        if size[c] > 0:
            base = 2 * off[c]
            q = (w[c] / total) * (min_t[base + 1] / sum_t[base + 1])
            if q < p_min:
                p_min = q
    return total, p_min


@nb.njit(cache=True)
def sample_kernel(u, mode, s_min, beta, sum_t, min_t, pos_slot, off, cap, size, times_sampled,
                  out_slot, out_cluster, out_weight):
    """Draw a batch: each element picks its cluster (P(c)), then a transition inside it
    (P(τ|c)), and gets the weight (P_min / (P(c)·P(τ|c)))^β."""
    n_clusters = size.shape[0]
    w = np.empty(n_clusters)
    total, p_min = cluster_weights(sum_t, min_t, off, size, mode, s_min, w)
    cum = np.cumsum(w)
    last = n_clusters - 1
    while size[last] == 0:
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
        base[i] = 2 * off[c]
        x[i] = v * sum_t[base[i] + 1]
    # descend all elements level by level: their independent memory loads overlap
    active = True
    while active:
        active = False
        for i in range(b):
            j = node[i]
            cp = cap[out_cluster[i]]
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
        out_slot[i] = pos_slot[off[c] + node[i] - cap[c]]
        times_sampled[c] += 1


@nb.njit(cache=True)
def update_kernel(indices, td, alpha, eps, capacity, sum_t, min_t, off, cap, stamp,
                  slot_cluster, slot_pos, ctr):
    """Set ``p = (|δ| + eps) ** alpha`` for each index still stored. Checks everything
    first: returns (error code, its position, largest applied priority) with code 1 for a
    non-finite TD error, 2 for a malformed index, 3 for a never-stored one, and then changes
    nothing."""
    n = indices.shape[0]
    for i in range(n):
        if not math.isfinite(td[i]):
            return 1, i, 0.0
        if indices[i] < 0:
            return 2, i, 0.0
        if indices[i] // capacity >= ctr[NEXT_STAMP]:
            return 3, i, 0.0
    top = 0.0
    base = np.zeros(n, dtype=np.int64)
    node = np.zeros(n, dtype=np.int64)  # stale indices keep node 0: nothing to refresh
    for i in range(n):
        s = indices[i] % capacity
        if stamp[s] != indices[i] // capacity:
            continue
        p = (abs(td[i]) + eps) ** alpha
        if p > top:
            top = p
        c = slot_cluster[s]
        base[i] = 2 * off[c]
        leaf = cap[c] + slot_pos[s]
        sum_t[base[i] + leaf] = p
        min_t[base[i] + leaf] = p
        node[i] = leaf >> 1
    _refresh(sum_t, min_t, base, node, n)
    return 0, -1, top


@nb.njit(cache=True)
def relocate(src_sum, src_min, src_pos, dst_sum, dst_min, dst_pos, slot_pos, o_off, o_cap,
             head, n, n_off, n_cap):
    """Copy one cluster's ring (``n`` positions from ``head``) to a fresh region of
    ``n_cap`` positions at ``n_off`` (packed from position 0) and rebuild its trees."""
    dbase = 2 * n_off
    for k in range(n_cap):
        dst_sum[dbase + n_cap + k] = 0.0
        dst_min[dbase + n_cap + k] = INF
    sbase = 2 * o_off
    for k in range(n):
        src = (head + k) % o_cap
        v = src_sum[sbase + o_cap + src]
        dst_sum[dbase + n_cap + k] = v
        dst_min[dbase + n_cap + k] = v
        s = src_pos[o_off + src]
        dst_pos[n_off + k] = s
        slot_pos[s] = k
    for j in range(n_cap - 1, 0, -1):
        left = dbase + 2 * j
        dst_sum[dbase + j] = dst_sum[left] + dst_sum[left + 1]
        a = dst_min[left]
        b = dst_min[left + 1]
        dst_min[dbase + j] = a if a < b else b


@nb.njit(cache=True)
def mask_candidates(masks, n_labels, how, with_how):
    """Candidate clusters of bit-mask explanations as (ptr, ids) and an error (code, row):
    code 1 for bits beyond ``n_labels``, 2 for an empty mask. With ``with_how`` the cluster
    of label ``l`` is ``2 * l + how[i]`` (HOW+WHY), else ``l``."""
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
                ids[n] = 2 * label + how[i] if with_how else label
                n += 1
        ptr[i + 1] = n
    return ptr, ids[:n], 0, -1


@nb.njit(cache=True)
def needs_room(ids, size, cap, capacity):
    """Whether some cluster could receive more insertions than it has free positions."""
    count = np.zeros(size.shape[0], dtype=np.int64)
    for i in range(ids.shape[0]):
        count[ids[i]] += 1
    for c in range(size.shape[0]):
        if count[c] > 0 and min(size[c] + count[c], capacity) > cap[c]:
            return True
    return False


@nb.njit(cache=True)
def has_slack(size, cap, slack):
    """Whether some cluster holds far fewer transitions than its positions."""
    found = False
    for c in range(size.shape[0]):
        found |= cap[c] > 2 * size[c] + slack
    return found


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
def how_labels_decay(stats, window, reward):
    """HOW cluster of each reward under the reference's decaying mean, updating ``stats``
    (count, mean) in place: once ``window`` values are in, the count shrinks by
    (window-1)/window before each push; the reward is pushed, then compared with the mean."""
    b = reward.shape[0]
    out = np.empty(b, dtype=np.int64)
    n = stats[0]
    mean = stats[1]
    shrink = (window - 1) / window
    for i in range(b):
        if int(n) >= window:
            n *= shrink
        r = np.float64(reward[i])
        mean += (r - mean) / (n + 1.0)
        n += 1.0
        out[i] = 0 if r > mean else 1
    stats[0] = n
    stats[1] = mean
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


@nb.njit(cache=True)
def compact(sum_t, min_t, pos_slot, off, cap, order):
    """Slide every cluster's region (in ``order`` of increasing offset) down to close the
    gaps left by relocated clusters, keeping positions, heads and slot maps as they are;
    returns the new top of the arena."""
    top = 0
    for t in range(order.shape[0]):
        c = order[t]
        o = off[c]
        cp = cap[c]
        if o != top:
            for k in range(cp):
                pos_slot[top + k] = pos_slot[o + k]
            for j in range(2 * cp):
                sum_t[2 * top + j] = sum_t[2 * o + j]
                min_t[2 * top + j] = min_t[2 * o + j]
            off[c] = top
        top += cp
    return top
