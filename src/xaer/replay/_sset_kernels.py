"""Compiled kernels of the SSET buffer (``sset.py``): batched insertion into the default table
and the event tables (each a FIFO ring of storage slots, optionally with PER sum and min
trees), batched stratified sampling with importance weights, and batched priority updates.

Layout. Table ``t`` (0: the default table, 1..n: the event tables) owns ``cap[t]`` ring
positions at ``off[t]`` of ``ring`` (the storage slot held at each position), its oldest at
``head[t]``, ``size[t]`` of them in use; ``where[t, slot]`` is the slot's ring position in
table ``t``, -1 when the table does not hold it, and ``refs[slot]`` counts the tables that
do: a slot returns to the free stack when its last table evicts it. The capacities sum to
the buffer's, so a free slot always exists once the default table has made room. With PER,
table ``t``'s trees are nodes ``2 * off[t] + j`` of ``sum_t``/``min_t`` (j in
[1, 2·cap[t]), leaves at ``j = cap[t] + k``; the engine's tree layout, ``_kernels``), and
``prio[slot]`` is the transition's one priority, the same in every table holding it.

History. Every stream (an environment whose steps each ``add`` interleaves) keeps the
indices (``stamp * capacity + slot``) of its episode's last ``H`` transitions in a ring
(``hist``, ``hist_pos``, ``hist_len``); when a transition matches event table ``i``, the last
``history[i]`` of them (its own included) that table ``i`` was not sent before
(``sent[i - 1, stream]``: the newest stamp sent) and that are still stored enter table
``i``, oldest first.

Arguments. The kernels take these arrays in tuples (numba passes a tuple of arrays as
cheaply as the arrays one by one): ``tables`` = (off, cap, head, size, ring, where),
``slots`` = (refs, stamp, free, ctr), ``trees`` = (sum_t, min_t, prio) and ``episodes`` =
(history, hist, hist_pos, hist_len, sent), ``history[i]`` the steps event table ``i + 1``
takes; ``sset.py`` builds them from its arrays at each call.
"""

from __future__ import annotations

import numba as nb
import numpy as np

from xaer.replay._kernels import _set_leaf

INF = np.inf
# counters (one int64 array): next insertion number, free-stack height, next row's stream
C_NEXT_STAMP, C_FREE_TOP, C_CURSOR = 0, 1, 2


@nb.njit(cache=True, inline="always")
def _release(slot, slots):
    """One table fewer holds ``slot``; free it when none does."""
    refs, stamp, free, ctr = slots
    refs[slot] -= 1
    if refs[slot] == 0:
        stamp[slot] = -1
        free[ctr[C_FREE_TOP]] = slot
        ctr[C_FREE_TOP] += 1


@nb.njit(cache=True, inline="always")
def _insert(t, slot, p, tables, slots, per, trees):
    """Append ``slot`` to table ``t``'s ring, evicting the table's oldest when it is full."""
    off, cap, head, size, ring, where = tables
    refs = slots[0]
    sum_t, min_t = trees[0], trees[1]
    o = off[t]
    k_cap = cap[t]
    if size[t] == k_cap:
        k = head[t]
        victim = ring[o + k]
        where[t, victim] = -1
        _release(victim, slots)
        head[t] = k + 1 if k + 1 < k_cap else 0
    else:
        k = head[t] + size[t]
        if k >= k_cap:
            k -= k_cap
        size[t] += 1
    ring[o + k] = slot
    where[t, slot] = k
    refs[slot] += 1
    if per:
        _set_leaf(sum_t, min_t, 2 * o, k_cap, k, p, p)


@nb.njit(cache=True)
def add_kernel(tables, slots, per, trees, episodes, streams, table_masks, masks, continues,
               given, default_p, out):
    """Insert a batch, one transition after another: each into the default table (in the
    free slot its eviction leaves, or the first free one), then, for every event table its
    labels (``masks[i]``) match (``table_masks``), its episode's last ``history`` steps not
    sent there before. ``continues[i]``: whether transition ``i`` continues its stream's
    episode; ``given``: the batch's priorities (empty: ``default_p`` for each). Into ``out``
    = (slot, index, kept) go each row's slot and index and whether it is still stored at the
    end of the batch."""
    off, cap, head, size, ring, where = tables
    stamp, free, ctr = slots[1], slots[2], slots[3]
    prio = trees[2]
    history, hist, hist_pos, hist_len, sent = episodes
    out_slot, out_index, out_keep = out
    capacity = stamp.shape[0]
    n_events = table_masks.shape[0]
    h_cap = hist.shape[1]
    b = out_slot.shape[0]
    for i in range(b):
        s = (ctr[C_CURSOR] + i) % streams
        p = given[i] if given.shape[0] > 0 else default_p
        # the default table: make room, then take the first free slot
        if size[0] == cap[0]:
            k = head[0]
            victim = ring[off[0] + k]
            where[0, victim] = -1
            _release(victim, slots)
            head[0] = k + 1 if k + 1 < cap[0] else 0
            size[0] -= 1
        ctr[C_FREE_TOP] -= 1
        slot = free[ctr[C_FREE_TOP]]
        number = ctr[C_NEXT_STAMP]
        ctr[C_NEXT_STAMP] += 1
        stamp[slot] = number
        if per:
            prio[slot] = p
        _insert(0, slot, p, tables, slots, per, trees)
        index = number * capacity + slot
        out_slot[i] = slot
        out_index[i] = index
        # the stream's episode history, this step last
        if not continues[i]:
            hist_len[s] = 0
        hist[s, hist_pos[s]] = index
        hist_pos[s] = hist_pos[s] + 1 if hist_pos[s] + 1 < h_cap else 0
        if hist_len[s] < h_cap:
            hist_len[s] += 1
        m = masks[i]
        if m == 0:
            continue
        for e in range(n_events):
            if m & table_masks[e] == 0:
                continue
            t = e + 1
            steps = min(history[e], hist_len[s])
            for back in range(steps - 1, -1, -1):
                at = hist_pos[s] - 1 - back
                if at < 0:
                    at += h_cap
                idx = hist[s, at]
                hs = idx % capacity
                number = idx // capacity
                if number <= sent[e, s] or stamp[hs] != number or where[t, hs] >= 0:
                    continue
                _insert(t, hs, prio[hs] if per else 1.0, tables, slots, per, trees)
            sent[e, s] = index // capacity
    ctr[C_CURSOR] = (ctr[C_CURSOR] + b) % streams
    for i in range(b):
        out_keep[i] = stamp[out_slot[i]] * capacity + out_slot[i] == out_index[i]


@nb.njit(cache=True)
def sample_kernel(tables, per, trees, counts, shares, u, beta, correction, out, times):
    """Draw ``counts[t]`` elements from each table ``t`` (uniformly, or by priority with
    ``per``), with ``u`` one uniform draw per element, and weight each draw: ``out`` =
    (slot, table, weight) of each draw; ``times[t]`` counts the draws from table ``t``.

    ``shares[t]``: the fraction of the minibatch table ``t`` gets (0 for a table left out).
    The SSET draw probability of transition x is ``q(x) = Σ_t shares[t]·P_t(x)`` over the
    tables holding it, ``P_t(x)`` = 1/size[t] or p(x)/mass[t]; the default table alone would
    draw it with ``P_0(x)``, smallest ``P0_min`` = 1/size[0] or p_min/mass[0] (p_min: the
    smallest priority stored). With ``correction`` the weight is ``(P0_min / q(x))^beta``
    (1/shares[0]^beta for a transition in no event table, uniform draws: the paper's
    correction); without it, PER's own ``(p_min / p(x))^beta`` (ones without PER)."""
    off, cap, head, size, ring, where = tables
    sum_t, min_t, prio = trees
    out_slot, out_table, out_weight = out
    n_tables = cap.shape[0]
    p_min = INF
    if per:
        for t in range(n_tables):
            if size[t] > 0 and min_t[2 * off[t] + 1] < p_min:
                p_min = min_t[2 * off[t] + 1]
    p0_min = p_min / sum_t[2 * off[0] + 1] if per else 1.0 / size[0]
    e = 0
    for t in range(n_tables):
        o = off[t]
        k_cap = cap[t]
        base = 2 * o
        for _ in range(counts[t]):
            if per:
                x = u[e] * sum_t[base + 1]
                j = 1
                while j < k_cap:
                    left = 2 * j
                    lv = sum_t[base + left]
                    if x < lv:
                        j = left
                    elif sum_t[base + left + 1] > 0.0:
                        x -= lv
                        j = left + 1
                    else:
                        j = left
                k = j - k_cap
            else:
                k = head[t] + min(int(u[e] * size[t]), size[t] - 1)
                if k >= k_cap:
                    k -= k_cap
            slot = ring[o + k]
            out_slot[e] = slot
            out_table[e] = t
            e += 1
        times[t] += counts[t]
    for i in range(e):
        slot = out_slot[i]
        px = prio[slot] if per else 1.0
        if correction:
            q = 0.0
            for t in range(n_tables):
                if shares[t] > 0.0 and where[t, slot] >= 0:
                    q += shares[t] * px / (sum_t[2 * off[t] + 1] if per else size[t])
            out_weight[i] = (p0_min / q) ** beta
        elif per:
            out_weight[i] = (p_min / px) ** beta
        else:
            out_weight[i] = 1.0


@nb.njit(cache=True)
def update_kernel(tables, stamp, per, trees, indices, td, alpha, eps):
    """Set ``p = (|δ| + eps) ** alpha`` for each index still stored, in every table holding
    it (indices checked by ``base.checked_priority_update``; without ``per``, nothing to
    set); returns the largest priority applied."""
    off, cap, where = tables[0], tables[1], tables[5]
    sum_t, min_t, prio = trees
    capacity = stamp.shape[0]
    top = 0.0
    if not per:
        return top
    for i in range(indices.shape[0]):
        s = indices[i] % capacity
        if stamp[s] != indices[i] // capacity:
            continue
        p = (abs(td[i]) + eps) ** alpha
        if p > top:
            top = p
        prio[s] = p
        for t in range(cap.shape[0]):
            k = where[t, s]
            if k >= 0:
                _set_leaf(sum_t, min_t, 2 * off[t], cap[t], k, p, p)
    return top
