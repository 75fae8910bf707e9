"""Explanation-aware experience replay (XAER, docs/replay.md): one cluster per explanation,
cluster sizes kept within the ξ bounds, cluster-then-transition sampling, joint IS weights;
the clustered engine (``clustered.py``) with all its options."""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from typing import Any

import gymnasium as gym

from xaer.replay.clustered import ClusteredReplay
from xaer.replay.options import BUFFER_DEFAULTS, ReplayOptions


class XAReplayBuffer(ClusteredReplay):
    """The XAER buffer: prioritised replay over clusters of explanations.

    ``scheme``: ``"how"`` (clusters ``better``/``worse``: reward above / not above the mean
    of the last ``how_window`` rewards, its own included), ``"why"`` (one cluster per
    label), ``"how+why"`` (clusters ``"<label>|better"`` / ``"<label>|worse"``) or ``"per"``
    (one cluster: exactly ``PrioritizedReplayBuffer``; ``"none"`` is accepted for it). A
    transition with several candidate labels joins the smallest candidate cluster
    (``cluster_choice="min"``, ties at random), the largest (``"max"``) or a random one.
    ``xi`` (ξ >= 1) sets the size bounds ``S_min = floor(max(1, N/(C·ξ)))``, ``S_max =
    ceil(min(N, S_min + (ξ-1)·C·S_min))`` over C non-empty clusters; ``drop`` says which
    transition leaves first (``"oldest"`` or ``"lowest_priority"``). ``eviction="bounded"``
    (default) keeps every cluster within those bounds as stated above: a cluster at S_max
    loses its own oldest. ``eviction="reference"`` is the paper's public code exactly: a
    cluster at S_max or a full buffer loses the oldest transition among the clusters holding
    at least S_min, wherever it is (so a cluster can overshoot S_max), and the bounds are
    recomputed only when a cluster appears or empties (and S_min only when S_max changes).
    ``how_mean``: ``"window"`` (the mean of the last ``how_window`` rewards) or ``"decay"``
    (the reference code's decaying running mean). Clusters are drawn by
    ``cluster_priority``: ``"sum"`` (Σp), ``"avg"`` (Σp/size), ``"weighted_avg"`` (avg ×
    min(1, size/S_min)) or ``None`` (uniform, the "sans simplicity" ablation); transitions
    inside by priority. Weights are ``(P_min / (P(c)·P(τ|c))) ** beta`` with P_min the
    smallest joint probability stored.

    With ``labels=`` (the task's label tuple) ``explanations`` may be a uint64 array of bit
    masks (bit i = ``labels[i]``), as vector environments emit: the fast path, with no Python
    loop per transition; strings must then be among ``labels``. Without ``labels`` clusters
    are created as new labels appear.

    Example::

        buf = XAReplayBuffer(obs_space, act_space, 2**14, scheme="how+why", xi=3, seed=0)
        buf.add(obs, action, reward, next_obs, terminated,
                explanations=[("moving_forward",), ("not_visiting_new_roads",)])
        batch = buf.sample(256)              # batch.clusters: ids into buf.cluster_names
        buf.update_priorities(batch.indices, td_errors)
    """

    # The leading parameters of every buffer (see BaseBuffer.__init__), then XAER's options.
    def __init__(
        self,
        observation_space: gym.Space,
        action_space: gym.Space,
        capacity: int,
        options: ReplayOptions | None = None,
        labels: Sequence[str] | None = None,
        seed: int | None = None,
        **overrides: Any,
    ) -> None:
        """``options`` (default :data:`~xaer.replay.options.BUFFER_DEFAULTS`) with any of its
        fields given as a keyword instead (``scheme="why", xi=3``); every option must be set
        (:meth:`ReplayOptions.filled` fills the unset ones)."""
        base = BUFFER_DEFAULTS if options is None else options
        if not isinstance(base, ReplayOptions):
            raise TypeError(f"options must be a ReplayOptions, got {type(base).__name__} "
                            "(give the scheme and the other options as keywords)")
        unknown = sorted(set(overrides) - set(ReplayOptions.names()))
        if unknown:
            raise TypeError(f"XAReplayBuffer got unknown options {unknown}; the options are "
                            f"{', '.join(ReplayOptions.names())}")
        if overrides:
            base = dataclasses.replace(base, **overrides)
        super().__init__(observation_space, action_space, capacity, base, labels, seed)
