"""Proportional prioritised replay (PER), built on the same clustered engine as XAER: PER is
the one-cluster case, so ``XAReplayBuffer(scheme="none")`` and ``PrioritizedReplayBuffer``
are the same code, with the same draws, distribution and weights."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np

from xaer.replay import _kernels as K
from xaer.replay.base import BaseBuffer, ReplayBatch, check_positive_int

SCHEMES = ("none", "how", "why", "how+why")
CLUSTER_PRIORITIES = {"sum": K.PRIO_SUM, "avg": K.PRIO_AVG,
                      "weighted_avg": K.PRIO_WEIGHTED_AVG, None: K.PRIO_UNIFORM}
CLUSTER_CHOICES = {"min": K.CHOICE_MIN, "max": K.CHOICE_MAX, "random": K.CHOICE_RANDOM}
DROPS = {"oldest": K.DROP_OLDEST, "lowest_priority": K.DROP_LOWEST}
EVICTIONS = ("bounded", "reference")
HOW_MEANS = ("window", "decay")
HOW_NAMES = ("better", "worse")
_MIN_CAP = 16
_NO_HOW = np.zeros(0, dtype=np.int64)
_NO_PRIO = np.zeros(0, dtype=np.float64)  # also: no choice draws


def _check_real(value: Any, name: str, low: float, strict: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float | np.integer | np.floating):
        raise ValueError(f"{name} must be a number, got {value!r}")
    v = float(value)
    if not math.isfinite(v) or v < low or (strict and v == low):
        rel = ">" if strict else ">="
        raise ValueError(f"{name} must be finite and {rel} {low}, got {value!r}")
    return v


def _choose_option(value: Any, options: Sequence | dict, name: str) -> Any:
    if value not in options:
        raise ValueError(f"unknown {name} {value!r}; choose one of {list(options)}")
    return value


class PrioritizedReplayBuffer(BaseBuffer):
    """Proportional prioritised experience replay (Schaul et al. 2016).

    Transition τ has priority ``p = (|δ| + eps) ** alpha`` and is drawn with probability
    ``p / Σp``; new transitions get the largest priority set so far (1 at first) unless
    ``add`` is given ``priorities``. Importance weights are ``(P_min / P(τ)) ** beta``
    with P_min the smallest probability in the buffer, so they lie in (0, 1]. When full,
    the oldest transition is overwritten. Trees are compiled (numba) and batched.

    Example::

        buf = PrioritizedReplayBuffer(obs_space, act_space, 2**14, seed=0)
        buf.add(obs, action, reward, next_obs, terminated)
        batch = buf.sample(256)
        buf.update_priorities(batch.indices, td_errors)
    """

    def __init__(
        self,
        observation_space: gym.Space,
        action_space: gym.Space,
        capacity: int,
        alpha: float = 0.6,
        beta: float = 0.4,
        eps: float = 1e-6,
        seed: int | None = None,
    ) -> None:
        self._setup(observation_space, action_space, capacity, seed, scheme="none", xi=1.0,
                    alpha=alpha, beta=beta, eps=eps, cluster_priority="sum",
                    cluster_choice="min", how_window=256, drop="oldest", labels=None,
                    eviction="bounded", how_mean="window")

    # ------------------------------------------------------------------ construction
    def _setup(self, observation_space, action_space, capacity, seed, *, scheme, xi, alpha,
               beta, eps, cluster_priority, cluster_choice, how_window, drop, labels,
               eviction, how_mean) -> None:
        self.scheme = _choose_option(scheme, SCHEMES, "scheme")
        self.xi = _check_real(xi, "xi", 1.0)
        self.alpha = _check_real(alpha, "alpha", 0.0)
        self.beta = beta
        self.eps = _check_real(eps, "eps", 0.0, strict=True)
        self.cluster_priority = _choose_option(cluster_priority, CLUSTER_PRIORITIES,
                                               "cluster_priority")
        self.cluster_choice = _choose_option(cluster_choice, CLUSTER_CHOICES, "cluster_choice")
        self.how_window = check_positive_int(how_window, "how_window")
        self.drop = _choose_option(drop, DROPS, "drop")
        self.eviction = _choose_option(eviction, EVICTIONS, "eviction")
        self.how_mean = _choose_option(how_mean, HOW_MEANS, "how_mean")
        self.labels = self._check_labels(labels)
        super().__init__(observation_space, action_space, capacity, seed)
        n = self.capacity
        self._bounded = self.scheme != "none"
        self._how_on = self.scheme in ("how", "how+why")
        self._why_on = self.scheme in ("why", "how+why")
        self._choice_code = CLUSTER_CHOICES[self.cluster_choice]
        self._drop_code = DROPS[self.drop]
        self._prio_code = CLUSTER_PRIORITIES[self.cluster_priority]
        self._slot_cluster = np.full(n, -1, dtype=np.int32)
        self._slot_pos = np.zeros(n, dtype=np.int32)
        words = (n + 63) // 64
        n_sum = (words + 63) // 64
        self._free = np.zeros(n_sum + words, dtype=np.uint64)  # summary, then slot bits
        bits = np.zeros(words * 64, dtype=np.bool_)
        bits[:n] = True
        self._free[n_sum:] = np.packbits(bits, bitorder="little").view(np.uint64)
        summary = np.zeros(n_sum * 64, dtype=np.bool_)
        summary[:words] = True
        self._free[:n_sum] = np.packbits(summary, bitorder="little").view(np.uint64)
        self._ctr = np.zeros(K.N_COUNTERS, dtype=np.int64)
        self._ctr[[K.FREE_COUNT, K.FREE_WORDS, K.REF_SMIN, K.REF_SMAX]] = (n, words, 1, n)
        self._reference = self._bounded and self.eviction == "reference"
        self._how_rewards = np.zeros(self.how_window, dtype=np.float32)
        self._how_stats = np.zeros(2, dtype=np.float64)  # decaying mean: (count, mean)
        self._how_len = 0
        self._max_priority = 1.0
        self._label_names: list[str] = []
        self._label_ids: dict[str, int] = {}
        self._cluster_names: list[str] = []
        k0 = 1 if self.scheme == "none" else (2 if self.scheme == "how" else 0)
        self._off = np.zeros(k0, dtype=np.int64)
        self._cap = np.zeros(k0, dtype=np.int64)
        self._head = np.zeros(k0, dtype=np.int64)
        self._size = np.zeros(k0, dtype=np.int64)
        self._times = np.zeros(k0, dtype=np.int64)
        if self.scheme == "none":
            self._cluster_names = ["all"]
            self._cap[0] = n  # one cluster owns every position: no growth, ever
            arena = n
        else:
            if self.scheme == "how":
                self._cluster_names = list(HOW_NAMES)
            arena = min(n, 1024)
        self._sum_t = np.zeros(2 * arena, dtype=np.float64)
        self._min_t = np.full(2 * arena, np.inf, dtype=np.float64)
        self._pos_slot = np.zeros(arena, dtype=np.int32)
        self._arena_top = int(self._cap.sum())
        if self.labels is not None and self.scheme in ("why", "how+why"):
            self._register(list(self.labels))

    @staticmethod
    def _check_labels(labels: Any) -> tuple[str, ...] | None:
        if labels is None:
            return None
        if isinstance(labels, str) or not isinstance(labels, Sequence):
            raise ValueError(f"labels must be a tuple of label strings, got {labels!r}")
        labels = tuple(labels)
        if not all(isinstance(x, str) and x for x in labels):
            raise ValueError("labels must be non-empty strings")
        if len(set(labels)) != len(labels):
            raise ValueError("labels must be distinct")
        if len(labels) > 64:
            raise ValueError(f"at most 64 labels fit a uint64 mask, got {len(labels)}")
        return labels

    @property
    def beta(self) -> float:
        """Importance-sampling exponent β (may be annealed between samples)."""
        return self._beta

    @beta.setter
    def beta(self, value: float) -> None:
        self._beta = _check_real(value, "beta", 0.0)

    # ------------------------------------------------------------------ clusters
    def _register(self, new_labels: list[str]) -> None:
        """Add clusters for labels not seen before (WHY and HOW+WHY)."""
        for label in new_labels:
            self._label_ids[label] = len(self._label_names)
            self._label_names.append(label)
            if self.scheme == "why":
                self._cluster_names.append(label)
            else:
                self._cluster_names.extend(f"{label}|{h}" for h in HOW_NAMES)
        extra = len(self._cluster_names) - self._size.shape[0]
        if extra > 0:
            pad = np.zeros(extra, dtype=np.int64)
            self._off, self._cap, self._head, self._size, self._times = (
                np.concatenate([a, pad]) for a in
                (self._off, self._cap, self._head, self._size, self._times))

    @property
    def cluster_names(self) -> tuple[str, ...]:
        """Name of each cluster id (``batch.clusters`` holds ids)."""
        return tuple(self._cluster_names)

    def _label_candidates(self, explanations: Any, b: int, how: np.ndarray | None
                          ) -> tuple[np.ndarray, np.ndarray, list[str], bool]:
        """(ptr, ids, labels to register, whether ids are cluster ids already) of a batch's
        explanations, validated; bit masks give cluster ids directly (HOW folded in)."""
        if explanations is None:
            raise ValueError(f"scheme {self.scheme!r} needs explanations: a sequence of {b} "
                             "tuples of label strings (or uint64 masks with labels=)")
        if isinstance(explanations, np.ndarray) and explanations.dtype.kind in "iu":
            if self.labels is None:
                raise ValueError("bit-mask explanations need the buffer built with labels=")
            masks = explanations
            if masks.shape != (b,):
                raise ValueError(f"explanations masks must have shape ({b},), got {masks.shape}")
            if masks.dtype.kind == "i" and masks.size and masks.min() < 0:
                raise ValueError("explanation masks must be non-negative")
            n_labels = len(self.labels)
            with_how = how is not None
            ptr, ids, code, row = K.mask_candidates(masks.astype(np.uint64, copy=False),
                                                    n_labels, how if with_how else _NO_HOW,
                                                    with_how)
            if code == 1:
                raise ValueError(f"explanation mask {int(masks[row]):#x} (transition {row}) "
                                 f"has bits beyond the {n_labels} labels given to the buffer")
            if code == 2:
                raise ValueError(f"transition {row} has an empty explanation (mask 0)")
            return ptr, ids, [], True
        if isinstance(explanations, str | bytes) or not isinstance(explanations, Sequence):
            raise ValueError("explanations must be a sequence of tuples of label strings")
        if len(explanations) != b:
            raise ValueError(f"explanations has {len(explanations)} entries, expected {b}")
        known = dict(self._label_ids)
        fresh: list[str] = []
        cache: dict[Any, list[int]] = {}
        ptr = np.zeros(b + 1, dtype=np.int64)
        ids: list[int] = []
        for i, expl in enumerate(explanations):
            if isinstance(expl, str):
                expl = (expl,)
            key = tuple(expl)
            row = cache.get(key)
            if row is None:
                row = []
                for label in key:
                    if not isinstance(label, str):
                        raise ValueError(f"explanation {i} holds {label!r}, not a label string")
                    if label not in known:
                        if self.labels is not None:
                            raise ValueError(f"unknown explanation label {label!r}; known: "
                                             f"{list(self.labels)}")
                        known[label] = len(known)
                        fresh.append(label)
                    if known[label] not in row:
                        row.append(known[label])
                if not row:
                    raise ValueError(f"transition {i} has an empty explanation")
                cache[key] = row
            ids.extend(row)
            ptr[i + 1] = len(ids)
        return ptr, np.asarray(ids, dtype=np.int64), fresh, False

    def _how(self, reward: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
        """HOW cluster (0 better, 1 worse) of each reward, and the decaying mean's state
        after them (``how_mean="decay"``; committed by ``add`` once the batch is stored).

        ``"window"``: the running mean of a transition covers the last ``how_window`` rewards
        added, its own included, so "better" means above the mean of the previous
        ``how_window - 1``; float32 rewards summed in float64 make the comparison exact.
        ``"decay"``: the reference code's running mean, whose count shrinks by
        (w-1)/w per reward once w = ``how_window`` rewards are in (an exponential average
        with rate 1/w from then on), the reward's own value included."""
        if self.how_mean == "decay":
            stats = self._how_stats.copy()
            return K.how_labels_decay(stats, self.how_window, reward), stats
        return K.how_labels(self._how_rewards, self._how_len, reward), None

    # ------------------------------------------------------------------ arena
    def _resize(self, new_cap: np.ndarray) -> None:
        """Give clusters new position capacities, relocating their rings and trees to the
        arena's top. Without room there, the changing clusters are parked in a scratch
        arena, the others slide down in place (positions, heads and slot maps unchanged),
        the arena is grown or shrunk if needed, and the parked clusters come back."""
        changed = np.nonzero(new_cap != self._cap)[0]
        if changed.size == 0:
            return
        need = int(new_cap[changed].sum())
        if self._arena_top + need <= self._pos_slot.shape[0]:
            for c in changed.tolist():
                self._relocate_from(self._sum_t, self._min_t, self._pos_slot, c,
                                    int(self._cap[c]), int(new_cap[c]))
            return
        old_caps = self._cap[changed].copy()
        scratch = int(old_caps.sum()) + 1
        s_sum, s_min = np.empty(2 * scratch), np.empty(2 * scratch)
        s_pos = np.empty(scratch, dtype=np.int32)
        at = 0
        for c, cp in zip(changed.tolist(), old_caps.tolist(), strict=True):
            K.relocate(self._sum_t, self._min_t, self._pos_slot, s_sum, s_min, s_pos,
                       self._slot_pos, self._off[c], cp, self._head[c], self._size[c], at, cp)
            self._off[c], self._head[c] = at, 0
            at += cp
        self._cap[changed] = 0
        live = np.nonzero(self._cap > 0)[0]
        order = live[np.argsort(self._off[live], kind="stable")]
        top = int(K.compact(self._sum_t, self._min_t, self._pos_slot, self._off, self._cap,
                            order))
        want, arena = top + need, self._pos_slot.shape[0]
        if want > arena or arena > 2 * want + 1024:
            size = min(want + want // 4 + 64, max(want, 2 * self.capacity))
            sum_t, min_t = np.empty(2 * size), np.empty(2 * size)
            pos_slot = np.empty(size, dtype=np.int32)
            sum_t[: 2 * top] = self._sum_t[: 2 * top]
            min_t[: 2 * top] = self._min_t[: 2 * top]
            pos_slot[:top] = self._pos_slot[:top]
            self._sum_t, self._min_t, self._pos_slot = sum_t, min_t, pos_slot
        # a deterministic free tail, so equal histories give equal states
        self._sum_t[2 * top:] = 0.0
        self._min_t[2 * top:] = np.inf
        self._pos_slot[top:] = 0
        self._arena_top = top
        for c, cp in zip(changed.tolist(), old_caps.tolist(), strict=True):
            self._relocate_from(s_sum, s_min, s_pos, c, cp, int(new_cap[c]))

    def _relocate_from(self, src_sum, src_min, src_pos, c: int, old_cap: int,
                       new_cap: int) -> None:
        """Move cluster ``c``'s ring from its region in ``src_*`` to the arena's top."""
        K.relocate(src_sum, src_min, src_pos, self._sum_t, self._min_t, self._pos_slot,
                   self._slot_pos, self._off[c], old_cap, self._head[c], self._size[c],
                   self._arena_top, new_cap)
        self._off[c], self._cap[c], self._head[c] = self._arena_top, new_cap, 0
        self._arena_top += new_cap

    def _make_room(self, cluster_ids: np.ndarray) -> None:
        """Grow clusters so that every insertion of the batch finds a free position."""
        need = np.minimum(self._size + np.bincount(cluster_ids, minlength=self._size.shape[0]),
                          self.capacity)
        grow = need > self._cap
        if grow.any():
            new_cap = self._cap.copy()
            new_cap[grow] = np.minimum(
                self.capacity,
                np.maximum(np.maximum(need[grow], self._cap[grow] * 3 // 2), _MIN_CAP))
            self._resize(new_cap)

    def _release_room(self) -> None:
        """Shrink clusters holding far fewer transitions than positions (after trims)."""
        shrink = self._cap > 2 * self._size + 4 * _MIN_CAP
        if shrink.any():
            new_cap = self._cap.copy()
            new_cap[shrink] = self._size[shrink] + self._size[shrink] // 4 + _MIN_CAP
            self._resize(new_cap)

    # ------------------------------------------------------------------ add
    def __len__(self) -> int:
        return int(self._ctr[K.TOTAL])

    def add(self, obs, action, reward, next_obs, terminated, explanations=None,
            priorities=None) -> np.ndarray:
        """Store a batch (leading dimension B) and return the new transitions' indices.

        ``explanations``: B tuples of label strings, or (buffer built with ``labels=``) a
        uint64 array of B bit masks; needed by the WHY schemes, ignored otherwise.
        ``priorities``: optional positive priorities p (already ``(|δ|+eps)**alpha``);
        by default new transitions get the largest priority set so far."""
        arrays = self._check_transitions(obs, action, reward, next_obs, terminated)
        b = arrays[0].shape[0]
        if priorities is None:
            prio = _NO_PRIO
        else:
            prio = np.asarray(priorities, dtype=np.float64)
            if prio.shape != (b,):
                raise ValueError(f"priorities must have shape ({b},), got {prio.shape}")
            if not np.all(np.isfinite(prio)) or np.any(prio <= 0):
                raise ValueError("priorities must be finite and positive")
        fresh: list[str] = []
        how = how_stats = None
        if self._how_on:
            how, how_stats = self._how(arrays[2])
        if self._why_on:
            ptr, ids, fresh, done = self._label_candidates(explanations, b, how)
            if how is not None and not done:
                ids = 2 * ids + np.repeat(how, np.diff(ptr))
        else:
            ptr = np.arange(b + 1, dtype=np.int64)
            ids = how if how is not None else np.zeros(b, dtype=np.int64)
        # everything validated: from here on the buffer changes
        if fresh:
            self._register(fresh)
        if b == 0:
            return np.zeros(0, dtype=np.int64)
        if self._bounded and K.needs_room(ids, self._size, self._cap, self.capacity):
            self._make_room(ids)
        choice_u = self.rng.random(b) if self._why_on else _NO_PRIO
        slots = np.empty(b, dtype=np.int64)
        indices = np.empty(b, dtype=np.int64)
        keep = np.empty(b, dtype=np.bool_)
        if self._reference:
            K.add_kernel_reference(
                ptr, ids, choice_u, prio, self._max_priority, self._choice_code,
                self._drop_code, self.xi, self.capacity, self._sum_t, self._min_t,
                self._pos_slot, self._off, self._cap, self._head, self._size, self._stamp,
                self._slot_cluster, self._slot_pos, self._free, self._ctr, slots, indices, keep)
        else:
            K.add_kernel(ptr, ids, choice_u, prio, self._max_priority, self._choice_code,
                         self._drop_code, self._bounded, self.xi, self.capacity, self._sum_t,
                         self._min_t, self._pos_slot, self._off, self._cap, self._head,
                         self._size, self._stamp, self._slot_cluster, self._slot_pos,
                         self._free, self._ctr, slots, indices, keep)
        self._write(slots, keep, *arrays)
        if how_stats is not None:
            self._how_stats[:] = how_stats
        elif how is not None:
            self._how_len = K.how_push(self._how_rewards, self._how_len, arrays[2])
        if priorities is not None:
            self._max_priority = max(self._max_priority, float(prio.max()))
        if self._bounded and K.has_slack(self._size, self._cap, 4 * _MIN_CAP):
            self._release_room()
        return indices

    # ------------------------------------------------------------------ sample / update
    def _bounds(self) -> tuple[int, int]:
        if self._reference:
            return int(self._ctr[K.REF_SMIN]), int(self._ctr[K.REF_SMAX])
        return K.bounds(int(self._ctr[K.NONEMPTY]) if self._bounded else 1, self.capacity,
                        self.xi, self._bounded)

    def sample(self, batch_size: int) -> ReplayBatch:
        """``batch_size`` transitions, each picking its cluster by P(c) and then a transition
        by P(τ|c), with weights ``(P_min / (P(c)·P(τ|c))) ** beta``."""
        b = self._check_batch_size(batch_size)
        n_clusters = self._size.shape[0]
        u = self.rng.random(b if n_clusters == 1 else 2 * b)
        slots = np.empty(b, dtype=np.int64)
        clusters = np.empty(b, dtype=np.int32)
        weights = np.empty(b, dtype=np.float32)
        K.sample_kernel(u, self._prio_code, self._bounds()[0],
                        self._beta, self._sum_t, self._min_t, self._pos_slot, self._off,
                        self._cap, self._size, self._times, slots, clusters, weights)
        obs, action, reward, next_obs, term = self._gather(slots)
        return ReplayBatch(obs, action, reward, next_obs, term, weights, self._encode(slots),
                           clusters if self.scheme != "none" else None)

    def update_priorities(self, indices, td_errors) -> None:
        """Set ``p = (|δ| + eps) ** alpha`` for sampled transitions still stored; updates
        for transitions evicted since they were sampled are ignored."""
        td = np.asarray(td_errors)
        idx = np.asarray(indices)
        if td.ndim != 1 or td.dtype.kind not in "biuf":
            raise ValueError(f"td_errors must be a 1-D real array, got {td.dtype} {td.shape}")
        if idx.ndim != 1 or idx.dtype.kind not in "iu":
            raise ValueError(f"indices must be a 1-D integer array, got {idx.dtype} {idx.shape}")
        if idx.shape != td.shape:
            raise ValueError(f"indices has {idx.shape[0]} entries but td_errors has "
                             f"{td.shape[0]}")
        code, at, top = K.update_kernel(
            idx.astype(np.int64, copy=False), td.astype(np.float64, copy=False), self.alpha,
            self.eps, self.capacity, self._sum_t, self._min_t, self._off, self._cap,
            self._stamp, self._slot_cluster, self._slot_pos, self._ctr)
        if code == 1:
            raise ValueError(f"td_errors contains NaN or infinite values (first at {at})")
        if code == 2:
            raise ValueError(f"indices must be non-negative (as returned by sample); "
                             f"got {idx[at]} at {at}")
        if code == 3:
            raise ValueError(f"index {idx[at]} at {at} refers to a transition never stored")
        if top > self._max_priority:
            self._max_priority = top

    def priorities(self, indices) -> np.ndarray:
        """Current priority of each given (still stored) transition; NaN for evicted ones."""
        slots, stamps = self._decode(indices)
        c = self._slot_cluster[slots]
        leaf = 2 * self._off[c] + self._cap[c] + self._slot_pos[slots]
        live = (self._stamp[slots] == stamps) & (c >= 0)
        return np.where(live, self._sum_t[np.where(live, leaf, 0)], np.nan)

    def cluster_of(self, indices) -> np.ndarray:
        """Cluster id of each given transition (-1 for evicted ones); names in
        ``cluster_names``."""
        slots, stamps = self._decode(indices)
        return np.where(self._stamp[slots] == stamps, self._slot_cluster[slots], -1)

    # ------------------------------------------------------------------ statistics
    def cluster_stats(self) -> dict[str, Any]:
        """Per cluster: ``size``, ``priority_mass`` (Σp), ``probability`` (P(c)) and
        ``times_sampled``; plus the ``S_min``/``S_max`` now in force and ``P_min``."""
        s_min, s_max = self._bounds()
        w = np.zeros(self._size.shape[0])
        total, p_min = K.cluster_weights(self._sum_t, self._min_t, self._off, self._size,
                                         CLUSTER_PRIORITIES[self.cluster_priority], s_min, w)
        clusters = {}
        for c, name in enumerate(self._cluster_names):
            n = int(self._size[c])
            clusters[name] = {
                "size": n,
                "priority_mass": float(self._sum_t[2 * self._off[c] + 1]) if n else 0.0,
                "probability": float(w[c] / total) if n else 0.0,
                "times_sampled": int(self._times[c]),
            }
        return {"S_min": int(s_min), "S_max": int(s_max),
                "P_min": float(p_min) if len(self) else None, "clusters": clusters}

    # ------------------------------------------------------------------ persistence
    def _config(self) -> dict[str, Any]:
        return {**super()._config(), "scheme": self.scheme, "xi": self.xi, "alpha": self.alpha,
                "eps": self.eps, "cluster_priority": self.cluster_priority,
                "cluster_choice": self.cluster_choice, "how_window": self.how_window,
                "drop": self.drop, "eviction": self.eviction, "how_mean": self.how_mean,
                "labels": None if self.labels is None else list(self.labels)}

    def _scalars(self) -> dict[str, Any]:
        return {"beta": self._beta, "how_len": self._how_len, "max_priority": self._max_priority,
                "arena_top": self._arena_top, "label_names": list(self._label_names)}

    def _set_scalars(self, scalars: dict[str, Any]) -> None:
        self._beta = float(scalars["beta"])
        self._how_len = int(scalars["how_len"])
        self._max_priority = float(scalars["max_priority"])
        self._arena_top = int(scalars["arena_top"])
        self._label_names, self._label_ids = [], {}
        self._cluster_names = {"none": ["all"], "how": list(HOW_NAMES)}.get(self.scheme, [])
        self._register(list(scalars["label_names"]))
