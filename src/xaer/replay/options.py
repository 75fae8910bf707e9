"""Every option of xaer's replay buffers in one record, with its default, its help text and
its check: the buffers, the SB3 buffer and a run's config all take them from here.

Four options may be left unset (None) in a run's config, where the run's preset or algorithm
decides them: ``scheme`` (HOW+WHY, or HOW for a task without explanations), ``xi`` (1 for DQN
and TD3, 3 for SAC), ``eviction`` and ``how_mean``. A buffer needs every option set;
:data:`BUFFER_DEFAULTS` holds what a buffer built directly takes for them.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

SCHEMES = ("uniform", "per", "how", "why", "how+why")
# "none" (no explanation clusters: the one-cluster XAER buffer) is PER; it stays accepted.
SCHEME_ALIASES = {"none": "per"}
CLUSTER_PRIORITIES = ("sum", "avg", "weighted_avg", None)
CLUSTER_CHOICES = ("min", "max", "random")
DROPS = ("oldest", "lowest_priority")
EVICTIONS = ("bounded", "reference")
HOW_MEANS = ("window", "decay")
UNSET_ALLOWED = ("scheme", "xi", "eviction", "how_mean")


def _option(default: Any, text: str, choices: tuple | None = None) -> Any:
    return field(default=default, metadata={"help": text, "choices": choices})


@dataclass(frozen=True)
class ReplayOptions:
    """The options of a replay buffer (docs/replay.md); invalid values are a ``ValueError``
    naming the option. ``scheme`` "none" is read as "per", the same algorithm."""

    scheme: str | None = _option(
        None, "uniform, per (prioritised replay; alias none: the one-cluster XAER buffer), or "
        "an XAER scheme: how, why, how+why; null means how+why, or how for an env without "
        "explanations", SCHEMES)
    xi: float | None = _option(
        None, "XAER cluster size proportion, at least 1; null takes 1 for DQN and TD3, 3 for "
        "SAC")
    alpha: float = _option(0.6, "priority exponent of prioritised replay")
    beta: float = _option(0.4, "importance-sampling exponent of prioritised replay")
    eps: float = _option(1e-6, "offset added to |TD error| before the priority exponent")
    cluster_priority: str | None = _option(
        "sum", "how a cluster's draw probability comes from its priorities: sum, avg, "
        "weighted_avg, or null for uniform cluster draws", CLUSTER_PRIORITIES)
    cluster_choice: str = _option(
        "min", "the cluster of a transition with several labels: min or max (by size), or "
        "random", CLUSTER_CHOICES)
    how_window: int = _option(256, "rewards in HOW's running mean")
    drop: str = _option("oldest", "which transition a full buffer evicts: oldest or "
                        "lowest_priority", DROPS)
    eviction: str | None = _option(None, "XAER eviction rule, bounded or reference; null "
                                   "takes the preset's", EVICTIONS)
    how_mean: str | None = _option(None, "HOW's running mean, window or decay; null takes the "
                                   "preset's", HOW_MEANS)

    def __post_init__(self) -> None:
        if isinstance(self.scheme, str) and self.scheme in SCHEME_ALIASES:
            object.__setattr__(self, "scheme", SCHEME_ALIASES[self.scheme])
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if value is None and f.name in UNSET_ALLOWED:
                continue
            choices = f.metadata["choices"]
            if choices is not None and value not in choices:
                shown = [c for c in choices if c is not None]
                extra = " (None: uniform cluster draws)" if None in choices else ""
                raise ValueError(f"unknown {f.name} {value!r}; choose one of {shown}{extra}")
        if self.xi is not None:
            _number("xi", self.xi, low=1.0)
        _number("alpha", self.alpha, low=0.0)
        _number("beta", self.beta, low=0.0)
        _number("eps", self.eps, low=0.0, strict=True)
        if isinstance(self.how_window, bool) or not isinstance(
                self.how_window, int | np.integer) or self.how_window < 1:
            raise ValueError(f"how_window must be a positive integer, got {self.how_window!r}")

    @staticmethod
    def help(name: str) -> str:
        """The one-line help of option ``name``."""
        return str(_FIELDS[name].metadata["help"])

    @staticmethod
    def names() -> tuple[str, ...]:
        """The options' names, in order."""
        return tuple(_FIELDS)

    @property
    def needs_explanations(self) -> bool:
        """Whether the buffer's clusters are the transitions' labels (WHY, HOW+WHY)."""
        return self.scheme in ("why", "how+why")

    def filled(self, **values: Any) -> ReplayOptions:
        """A copy with the unset options taken from ``values``, then from
        :data:`BUFFER_DEFAULTS`."""
        unset = {name: values.get(name, getattr(BUFFER_DEFAULTS, name))
                 for name in UNSET_ALLOWED if getattr(self, name) is None}
        return dataclasses.replace(self, **unset)

    def require_set(self) -> ReplayOptions:
        """``self``, or a ``ValueError`` naming an option left unset."""
        unset = [name for name in UNSET_ALLOWED if getattr(self, name) is None]
        if unset:
            raise ValueError(f"replay options {unset} are unset; a buffer needs a value for "
                             "each (ReplayOptions.filled gives the defaults)")
        return self

    def to_dict(self) -> dict[str, Any]:
        """Plain data: option name -> value."""
        return dataclasses.asdict(self)


def _number(name: str, value: Any, low: float, strict: bool = False) -> None:
    if isinstance(value, bool) or not isinstance(value, int | float | np.integer | np.floating) \
            or not math.isfinite(value) or value < low or (strict and value == low):
        relation = ">" if strict else ">="
        raise ValueError(f"{name} must be a finite number {relation} {low:g}, got {value!r}")


_FIELDS = {f.name: f for f in dataclasses.fields(ReplayOptions)}

BUFFER_DEFAULTS = ReplayOptions(scheme="how+why", xi=1.0, eviction="bounded", how_mean="window")
"""The options of a buffer built directly (and of the modern preset): HOW+WHY, ξ = 1, the
bounded eviction rule, HOW's windowed mean."""
