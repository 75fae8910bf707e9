"""The clustered replay engine behind ``PrioritizedReplayBuffer`` and ``XAReplayBuffer``.

Every transition belongs to one cluster; each cluster keeps its transitions in a FIFO ring
with its own sum and min trees of priorities, sampling picks a cluster by P(c) and then a
transition by P(τ|c), and (XAER) cluster sizes are kept within the ξ bounds. PER is the
one-cluster, unbounded case, so both public buffers are this class with different
constructors. The state lives in named arrays (``_state.ClusteredState``) that the compiled
kernels (``_kernels``) change in place; this class validates input, turns explanations into
candidate clusters, draws the random numbers, and grows or shrinks clusters' regions.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any, cast

import gymnasium as gym
import numpy as np

from xaer.replay import _kernels as K
from xaer.replay import _state as S
from xaer.replay.base import (
    MAX_PRIORITY,
    BaseBuffer,
    ReplayBatch,
    checked_added_priorities,
    checked_explanations,
    checked_labels,
    checked_priority_update,
)
from xaer.replay.options import SCHEME_ALIASES, ReplayOptions

CLUSTER_PRIORITIES = {"sum": S.PRIO_SUM, "avg": S.PRIO_AVG,
                      "weighted_avg": S.PRIO_WEIGHTED_AVG, None: S.PRIO_UNIFORM}
CLUSTER_CHOICES = {"min": S.CHOICE_MIN, "max": S.CHOICE_MAX, "random": S.CHOICE_RANDOM}
DROPS = {"oldest": S.DROP_OLDEST, "lowest_priority": S.DROP_LOWEST}
HOW_NAMES = S.HOW_NAMES
_FIRST_ARENA = 1024  # positions of a clustered buffer's first arena (at most the capacity)
_NO_HOW = np.zeros(0, dtype=np.int64)
_NO_PRIO = np.zeros(0, dtype=np.float64)  # also: no choice draws
# The largest priority a transition may have: sums of priorities over a buffer (at most 2^40
# transitions) and their squares then stay finite in float64. A TD error whose priority
# passes it means the learner has diverged; it is an error, never a NaN weight later.


def _check_real(value: Any, name: str, low: float) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float | np.integer | np.floating):
        raise ValueError(f"{name} must be a number, got {value!r}")
    v = float(value)
    if not math.isfinite(v) or v < low:
        raise ValueError(f"{name} must be finite and >= {low}, got {value!r}")
    return v


# Options that change nothing for one cluster (PER): left out when two PER states are
# compared, so states saved under any of their values load. (how_window stays: it shapes a
# saved array.)
_PER_INERT = ("xi", "cluster_priority", "cluster_choice", "eviction", "how_mean", "labels")


class ClusteredReplay(BaseBuffer):
    """Prioritised replay over clusters of transitions, configured by a complete
    :class:`~xaer.replay.options.ReplayOptions` (see ``XAReplayBuffer`` for what each option
    does; ``scheme="per"`` is plain PER, one cluster)."""

    def __init__(
        self,
        observation_space: gym.Space,
        action_space: gym.Space,
        capacity: int,
        options: ReplayOptions,
        labels: Sequence[str] | None = None,
        seed: int | None = None,
    ) -> None:
        if not isinstance(options, ReplayOptions):
            raise TypeError(f"options must be a ReplayOptions, got {type(options).__name__}")
        options.require_set()
        if options.scheme == "uniform":
            raise ValueError("scheme 'uniform' is xaer.replay.ReplayBuffer, not a prioritised "
                             "buffer")
        if options.scheme == "sset":
            raise ValueError("scheme 'sset' is xaer.replay.SSETReplayBuffer, not a clustered "
                             "buffer (xaer.replay.buffer_from_options builds either)")
        self.options = options
        self.scheme = str(options.scheme)
        self.xi = float(cast(float, options.xi))
        self.alpha = float(options.alpha)
        self.beta = options.beta
        self.eps = float(options.eps)
        self.cluster_priority = options.cluster_priority
        self.cluster_choice = options.cluster_choice
        self.how_window = int(options.how_window)
        self.drop = options.drop
        self.eviction = str(options.eviction)
        self.how_mean = str(options.how_mean)
        self.labels = checked_labels(labels)
        super().__init__(observation_space, action_space, capacity, seed)
        n = self.capacity
        self._bounded = self.scheme != "per"
        self._how_on = self.scheme in ("how", "how+why")
        self._why_on = self.scheme in ("why", "how+why")
        self.needs_explanations = options.needs_explanations
        rules = np.zeros(1, dtype=S.RULES)
        rules[0] = (n, self._bounded, self._bounded and self.eviction == "reference",
                    CLUSTER_CHOICES[self.cluster_choice], DROPS[self.drop],
                    CLUSTER_PRIORITIES[self.cluster_priority])
        self._how_rewards = np.zeros(self.how_window, dtype=np.float32)
        self._how_decay = np.zeros(1, dtype=S.HOW_MEAN)
        self._how_len = 0
        self._max_priority = 1.0
        self._label_names: list[str] = []
        self._label_ids: dict[str, int] = {}
        if self.scheme == "per":
            self._cluster_names = ["all"]
            self._state = S.new_state(rules, self._stamp, 1, n)
            self._state.clusters["positions"][0] = n  # one cluster owns every position
        else:
            self._cluster_names = list(HOW_NAMES) if self.scheme == "how" else []
            self._state = S.new_state(rules, self._stamp, len(self._cluster_names),
                                      min(n, _FIRST_ARENA))
        self._arena_top = int(self._state.clusters["positions"].sum())
        if self.labels is not None and self._why_on:
            self._register(list(self.labels))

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
            number = len(self._label_names)
            self._label_ids[label] = number
            self._label_names.append(label)
            if self.scheme == "why":
                self._cluster_names.append(label)
            else:
                ids = [int(S.cluster_id(number, how)) for how in range(len(HOW_NAMES))]
                self._cluster_names.extend([""] * (max(ids) + 1 - len(self._cluster_names)))
                for how, c in enumerate(ids):
                    self._cluster_names[c] = S.cluster_name(label, how)
        extra = len(self._cluster_names) - self._state.clusters.shape[0]
        if extra > 0:
            clusters = np.concatenate([self._state.clusters, np.zeros(extra, dtype=S.CLUSTER)])
            self._state = self._state._replace(clusters=clusters)

    @property
    def cluster_names(self) -> tuple[str, ...]:
        """Name of each cluster id (``batch.clusters`` holds ids)."""
        return tuple(self._cluster_names)

    def _label_candidates(self, explanations: Any, b: int, how: np.ndarray | None
                          ) -> tuple[np.ndarray, np.ndarray, list[str], bool]:
        """(ptr, ids, labels to register, whether ids are cluster ids already) of a batch's
        explanations, validated; bit masks give cluster ids directly (HOW folded in)."""
        masks = checked_explanations(explanations, b, self.labels, self.scheme)
        if masks is not None:
            n_labels = len(self.labels or ())
            with_how = how is not None
            ptr, mask_ids, code, row = K.mask_candidates(
                masks, n_labels, how if with_how else _NO_HOW, with_how)
            if code == 1:
                raise ValueError(f"explanation mask {int(masks[row]):#x} (transition {row}) "
                                 f"has bits beyond the {n_labels} labels given to the buffer")
            if code == 2:
                raise ValueError(f"transition {row} has an empty explanation (mask 0)")
            return ptr, mask_ids, [], True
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
            after = self._how_decay.copy()
            return K.how_labels_decay(after, self.how_window, reward), after
        return K.how_labels(self._how_rewards, self._how_len, reward), None

    # ------------------------------------------------------------------ arena
    def _resize(self, new_positions: np.ndarray) -> None:
        """Give clusters new position counts, relocating their rings and trees to the
        arena's top. Without room there, the changing clusters are parked in a scratch
        arena, the others slide down in place (positions, heads and slot maps unchanged),
        the arena is grown or shrunk if needed, and the parked clusters come back."""
        state = self._state
        clusters = state.clusters
        positions = clusters["positions"]
        changed = np.nonzero(new_positions != positions)[0]
        if changed.size == 0:
            return
        need = int(new_positions[changed].sum())
        if self._arena_top + need <= state.position_slot.shape[0]:
            for c in changed.tolist():
                self._move_to_top(state.arena, c, int(positions[c]), int(new_positions[c]))
            return
        old_positions = positions[changed].copy()
        scratch = S.new_arena(int(old_positions.sum()) + 1)
        at = 0
        for c, cp in zip(changed.tolist(), old_positions.tolist(), strict=True):
            K.relocate(state.arena, scratch, state.slots, clusters, c, cp, at, cp)
            at += cp
        positions[changed] = 0
        live = np.nonzero(positions > 0)[0]
        order = live[np.argsort(clusters["offset"][live], kind="stable")]
        top = int(K.compact(state.arena, clusters, order))
        want, arena_size = top + need, state.position_slot.shape[0]
        if want > arena_size or arena_size > 2 * want + 1024:
            size = min(want + want // 4 + 64, max(want, 2 * self.capacity))
            arena = S.Arena(np.empty(2 * size), np.empty(2 * size),
                            np.empty(size, dtype=np.int32))
            arena.sum_tree[: 2 * top] = state.sum_tree[: 2 * top]
            arena.min_tree[: 2 * top] = state.min_tree[: 2 * top]
            arena.position_slot[:top] = state.position_slot[:top]
            self._state = state = state._replace(**arena._asdict())
        # a deterministic free tail, so equal histories give equal states
        state.sum_tree[2 * top:] = 0.0
        state.min_tree[2 * top:] = np.inf
        state.position_slot[top:] = 0
        self._arena_top = top
        for c, cp in zip(changed.tolist(), old_positions.tolist(), strict=True):
            self._move_to_top(scratch, c, cp, int(new_positions[c]))

    def _move_to_top(self, src: S.Arena, c: int, old_positions: int, positions: int) -> None:
        """Move cluster ``c``'s ring from its region in ``src`` to the arena's top."""
        state = self._state
        K.relocate(src, state.arena, state.slots, state.clusters, c, old_positions,
                   self._arena_top, positions)
        self._arena_top += positions

    def _make_room(self, cluster_ids: np.ndarray) -> None:
        """Grow clusters so that every insertion of the batch finds a free position."""
        clusters = self._state.clusters
        positions = clusters["positions"]
        need = np.minimum(clusters["size"] + np.bincount(cluster_ids,
                                                         minlength=clusters.shape[0]),
                          self.capacity)
        grow = need > positions
        if grow.any():
            new_positions = positions.copy()
            new_positions[grow] = np.minimum(
                self.capacity,
                np.maximum(np.maximum(need[grow], positions[grow] * 3 // 2), K.MIN_POSITIONS))
            self._resize(new_positions)

    def _release_room(self) -> None:
        """Shrink clusters holding far fewer transitions than positions (after trims)."""
        clusters = self._state.clusters
        size = clusters["size"]
        shrink = clusters["positions"] > 2 * size + K.SLACK
        if shrink.any():
            new_positions = clusters["positions"].copy()
            new_positions[shrink] = size[shrink] + size[shrink] // 4 + K.MIN_POSITIONS
            self._resize(new_positions)

    # ------------------------------------------------------------------ add
    def __len__(self) -> int:
        return int(self._state.counters["stored"][0])

    def add(self, obs, action, reward, next_obs, terminated, explanations=None,
            priorities=None) -> np.ndarray:
        """Store a batch (leading dimension B) and return the new transitions' indices.

        ``explanations``: B tuples of label strings, or (buffer built with ``labels=``) a
        uint64 array of B bit masks; needed by the WHY schemes, ignored otherwise.
        ``priorities``: optional positive priorities p (already ``(|δ|+eps)**alpha``);
        by default new transitions get the largest priority set so far."""
        arrays = self._check_transitions(obs, action, reward, next_obs, terminated)
        b = arrays[0].shape[0]
        prio = _NO_PRIO if priorities is None else checked_added_priorities(priorities, b)
        fresh: list[str] = []
        how = how_after = None
        if self._how_on:
            how, how_after = self._how(arrays[2])
        if self._why_on:
            ptr, ids, fresh, done = self._label_candidates(explanations, b, how)
            if how is not None and not done:
                ids = S.cluster_id(ids, np.repeat(how, np.diff(ptr)))
        else:
            ptr = np.arange(b + 1, dtype=np.int64)
            ids = how if how is not None else np.zeros(b, dtype=np.int64)
        # everything validated: from here on the buffer changes
        if fresh:
            self._register(fresh)
        if b == 0:
            return np.zeros(0, dtype=np.int64)
        choice_u = self.rng.random(b) if self._why_on else _NO_PRIO
        slots = np.empty(b, dtype=np.int64)
        indices = np.empty(b, dtype=np.int64)
        keep = np.empty(b, dtype=np.bool_)
        stored, slack = K.add_kernel(self._state, ptr, ids, choice_u, prio, self._max_priority,
                                     self.xi, slots, indices, keep)
        if not stored:
            self._make_room(ids)
            stored, slack = K.add_kernel(self._state, ptr, ids, choice_u, prio,
                                         self._max_priority, self.xi, slots, indices, keep)
        self._write(slots, keep, *arrays)
        if how_after is not None:
            self._how_decay[:] = how_after
        elif how is not None:
            self._how_len = K.how_push(self._how_rewards, self._how_len, arrays[2])
        if priorities is not None:
            self._max_priority = max(self._max_priority, float(prio.max()))
        if slack:
            self._release_room()
        return indices

    # ------------------------------------------------------------------ sample / update
    def _bounds(self) -> tuple[int, int]:
        return K.current_bounds(self._state, self.xi)

    def sample(self, batch_size: int) -> ReplayBatch:
        """``batch_size`` transitions, each picking its cluster by P(c) and then a transition
        by P(τ|c), with weights ``(P_min / (P(c)·P(τ|c))) ** beta``."""
        b = self._check_batch_size(batch_size)
        state = self._state
        u = self.rng.random(b if state.clusters.shape[0] == 1 else 2 * b)
        slots = np.empty(b, dtype=np.int64)
        clusters = np.empty(b, dtype=np.int32)
        weights = np.empty(b, dtype=np.float32)
        K.sample_kernel(state, u, self.xi, self._beta, slots, clusters, weights)
        obs, action, reward, next_obs, term = self._gather(slots)
        return ReplayBatch(obs, action, reward, next_obs, term, weights, self._encode(slots),
                           clusters if self.scheme != "per" else None)

    def update_priorities(self, indices, td_errors) -> None:
        """Set ``p = (|δ| + eps) ** alpha`` for sampled transitions still stored; updates
        for transitions evicted since they were sampled are ignored."""
        idx, td = checked_priority_update(indices, td_errors, self.eps, self.alpha,
                                          self.capacity,
                                          int(self._state.counters["next_stamp"][0]))
        top = K.update_kernel(self._state, idx, td, self.alpha, self.eps)
        if top > self._max_priority:
            self._max_priority = top

    def priorities(self, indices) -> np.ndarray:
        """Current priority of each given (still stored) transition; NaN for evicted ones."""
        slots, stamps = self._decode(indices)
        state = self._state
        c = state.slots["cluster"][slots]
        leaf = (2 * state.clusters["offset"][c] + state.clusters["positions"][c]
                + state.slots["position"][slots])
        live = (self._stamp[slots] == stamps) & (c >= 0)
        return np.where(live, state.sum_tree[np.where(live, leaf, 0)], np.nan)

    def cluster_of(self, indices) -> np.ndarray:
        """Cluster id of each given transition (-1 for evicted ones); names in
        ``cluster_names``."""
        slots, stamps = self._decode(indices)
        return np.where(self._stamp[slots] == stamps, self._state.slots["cluster"][slots], -1)

    # ------------------------------------------------------------------ statistics
    def cluster_stats(self) -> dict[str, Any]:
        """Per cluster: ``size``, ``priority_mass`` (Σp), ``probability`` (P(c)) and
        ``times_sampled``; plus the ``S_min``/``S_max`` now in force and ``P_min``."""
        s_min, s_max = self._bounds()
        state = self._state
        table = state.clusters
        w = np.zeros(table.shape[0])
        total, p_min = K.cluster_weights(state, s_min, w)
        clusters = {}
        for c, name in enumerate(self._cluster_names):
            n = int(table[c]["size"])
            root = 2 * int(table[c]["offset"]) + 1
            clusters[name] = {
                "size": n,
                "priority_mass": float(state.sum_tree[root]) if n else 0.0,
                "probability": float(w[c] / total) if n else 0.0,
                "times_sampled": int(table[c]["times_sampled"]),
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

    @staticmethod
    def _comparable(config: dict[str, Any]) -> dict[str, Any]:
        """PER and XAER are one engine (``type`` and the scheme's old name "none" do not
        matter), and one cluster ignores the clustering options."""
        config = {k: v for k, v in config.items() if k != "type"}
        scheme = config.get("scheme")
        if isinstance(scheme, str):
            config["scheme"] = SCHEME_ALIASES.get(scheme, scheme)
        if config.get("scheme") == "per":
            config = {k: v for k, v in config.items() if k not in _PER_INERT}
        return config

    def _arrays(self) -> dict[str, np.ndarray]:
        """Storage and stamps, then the engine's arrays under their saved names
        (``_state.SAVED_NAMES``: the names saved checkpoints and buffers carry)."""
        saved = S.saved_arrays(self._state)
        engine = {k: saved.pop(k) for k in ("_slot_cluster", "_slot_pos", "_free", "_ctr")}
        engine["_how_rewards"] = self._how_rewards
        engine["_how_stats"] = self._how_decay.view(np.float64)
        return {**super()._arrays(), **engine, **saved}

    def _set_arrays(self, arrays: dict[str, np.ndarray]) -> None:
        super()._set_arrays(arrays)
        self._how_rewards = np.array(arrays["_how_rewards"], copy=True)
        self._how_decay = np.array(arrays["_how_stats"], dtype=np.float64,
                                   copy=True).view(S.HOW_MEAN)
        self._state = S.state_from_saved(self._state.rules, self._stamp, arrays)

    _RESIZABLE = frozenset({"_off", "_cap", "_head", "_size", "_times", "_sum_t", "_min_t",
                            "_pos_slot"})

    def _row_limits(self, scalars: Any) -> dict[str, int]:
        """Two clusters per saved label and two more (HOW's), each owning at most
        ``capacity`` arena positions, in an arena of at most their sum or twice the
        capacity (``_resize``'s rule)."""
        names = scalars.get("label_names") if isinstance(scalars, dict) else None
        clusters = 2 * (len(names) if isinstance(names, list) else 0) + 2
        positions = max(clusters * self.capacity, 2 * self.capacity) + _FIRST_ARENA
        return {**dict.fromkeys(("_off", "_cap", "_head", "_size", "_times"), clusters),
                "_sum_t": 2 * positions, "_min_t": 2 * positions, "_pos_slot": positions}

    def _check_loaded(self) -> None:
        super()._check_loaded()
        if len(self._cluster_names) != self._state.clusters.shape[0]:
            raise ValueError(f"the state has {self._state.clusters.shape[0]} clusters, its "
                             f"labels make {len(self._cluster_names)}")
        if not 0 < self._max_priority <= MAX_PRIORITY:
            raise ValueError(f"max_priority {self._max_priority!r} must lie in (0, "
                             f"{MAX_PRIORITY:g}]")
        S.check_state(self._state, self._arena_top, MAX_PRIORITY)
        s_max = self._bounds()[1]
        if self._bounded and self.eviction == "bounded" and len(self) and \
                int(self._state.clusters["size"].max()) > s_max:
            raise ValueError(f"_size: a cluster holds more than S_max = {s_max}")
        if not 0 <= self._how_len <= self.how_window:
            raise ValueError(f"how_len {self._how_len} must lie in [0, {self.how_window}]")
        if not np.isfinite(self._how_rewards).all() or not np.isfinite(
                self._how_decay.view(np.float64)).all() or self._how_decay[0]["count"] < 0:
            raise ValueError("_how_rewards and _how_stats must be finite, the count >= 0")

    def _scalars(self) -> dict[str, Any]:
        return {"beta": self._beta, "how_len": self._how_len, "max_priority": self._max_priority,
                "arena_top": self._arena_top, "label_names": list(self._label_names)}

    def _set_scalars(self, scalars: dict[str, Any]) -> None:
        self.beta = scalars["beta"]
        self._how_len = int(scalars["how_len"])
        self._max_priority = float(scalars["max_priority"])
        self._arena_top = int(scalars["arena_top"])
        names = scalars["label_names"]
        if not isinstance(names, list) or not all(isinstance(x, str) and x for x in names) \
                or len(set(names)) != len(names) or (names and not self._why_on):
            raise ValueError(f"label_names must be distinct label strings (none unless the "
                             f"scheme is why or how+why), got {names!r:.80}")
        if self.labels is not None and tuple(names[:len(self.labels)]) != self.labels:
            raise ValueError(f"label_names {names!r:.80} do not start with the buffer's "
                             f"labels {self.labels}")
        self._label_names, self._label_ids = [], {}
        self._cluster_names = {"per": ["all"], "how": list(HOW_NAMES)}.get(self.scheme, [])
        self._register(names)
