"""Reading finished or running training runs back: their config and episode curves, or the
compact summary folders that ``xaer summarize`` makes of them (see
:mod:`xaer.analysis.summary`). A *result* is either a :class:`RunCurve` (a run folder, every
episode) or a :class:`RunSummary` (a summary folder: per-region and per-bin statistics only)."""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from xaer.training import runs
from xaer.training.runs import (
    CURVE_COLUMNS,
    ITERATION_COLUMNS,
    MAX_RETURN,
    MAX_STEPS,
    QUANTILE_COLUMNS,
    QUANTILE_POINTS,
    REGION_COLUMNS,
)


@dataclass(frozen=True)
class BinStats:
    """Episode-return statistics per equal span of training steps (an episode counts in the span
    of the step at which it ended); NaN where a span has no episode."""

    total_steps: int
    episodes: np.ndarray
    mean: np.ndarray
    median: np.ndarray
    q25: np.ndarray
    q75: np.ndarray
    quantiles: np.ndarray | None = None  # (bins, QUANTILE_POINTS): see quantile_ranks

    @property
    def bins(self) -> int:
        """How many spans the steps are split into."""
        return len(self.episodes)

    @property
    def edges(self) -> np.ndarray:
        """The bins + 1 step boundaries of the spans."""
        return np.arange(self.bins + 1) * self.total_steps / self.bins


def quantile_ranks(n: int) -> np.ndarray:
    """The ranks (0-based, in ascending order of return) of a span's ``n`` episodes whose returns
    ``BinStats.quantiles`` keeps: QUANTILE_POINTS evenly spaced ones, so every rank when
    ``n <= QUANTILE_POINTS``."""
    return np.rint(np.linspace(0, max(n - 1, 0), QUANTILE_POINTS)).astype(np.int64)


@dataclass(frozen=True)
class IterationCurve:
    """A run's RLlib-style learning curve: per training iteration its last environment step,
    the episodes that ended in it, and ``episode_reward_mean`` (NaN before any episode
    ended). ``approximate`` where it was rebuilt from a binned curve, not from episodes."""

    end_steps: np.ndarray
    episodes: np.ndarray
    reward_mean: np.ndarray
    approximate: bool = False

    def __len__(self) -> int:
        return len(self.end_steps)


@dataclass(frozen=True)
class RunIdentity:
    """What a run folder and its summary both say of a run: where it is, its task, algo,
    variant and seed, how far it got, and its config."""

    path: Path
    env_id: str
    algo: str
    variant: str
    seed: int
    total_steps: int
    steps_done: int
    complete: bool
    config: dict[str, Any] = field(repr=False)
    provenance: list[dict[str, Any]] = field(default_factory=list, repr=False, kw_only=True)

    @property
    def task(self) -> tuple[str, str]:
        """The (algo, env_id) pair that names a row of the results table."""
        return self.algo, self.env_id


@dataclass(frozen=True)
class RunCurve(RunIdentity):
    """A run's identity and its episode-return curve."""

    steps: np.ndarray
    returns: np.ndarray
    lengths: np.ndarray


@dataclass(frozen=True)
class RunSummary(RunIdentity):
    """A summary folder: a run's identity, its per-region statistics (``regions.csv`` and
    ``quantiles.csv``), its binned learning curve (``curve.csv``) and its iteration curve
    (``iterations.csv``; summaries made before it existed have none)."""

    regions: BinStats = field(repr=False)
    curve: BinStats = field(repr=False)
    iterations: IterationCurve | None = field(default=None, repr=False)  # older: None


Result = RunCurve | RunSummary


def _identity(path: Path) -> dict[str, Any]:
    """The config and status of a run or summary folder, as :class:`RunIdentity` fields."""
    config_path, config = runs.read_config_mapping(path)
    missing = [k for k in ("env_id", "algo", "total_steps") if k not in config]
    if missing:
        raise ValueError(f"{config_path}: missing {missing}")
    for name in ("env_id", "algo", "variant", "replay"):
        value = config.get(name)
        if (value is not None or name in ("env_id", "algo")) and (
                not isinstance(value, str) or not value):
            raise ValueError(f"{config_path}: {name} must be a non-empty string, got "
                             f"{repr(value)[:80]}")
    total_steps = _whole(config, "total_steps", config_path, 1)
    for name, least in (("seed", 0), ("num_envs", 1), ("learning_starts", 0)):
        if config.get(name) is not None:
            _whole(config, name, config_path, least)
    try:
        status = runs.read_status(path, total_steps)
    except runs.CheckpointError as exc:
        raise ValueError(str(exc)) from None
    return {
        "path": path,
        "env_id": str(config["env_id"]),
        "algo": str(config["algo"]),
        "variant": str(config.get("variant", config.get("replay", "?"))),
        "seed": _whole(config, "seed", config_path, 0) if config.get("seed") is not None
        else 0,
        "total_steps": total_steps,
        "complete": status.complete,
        "config": config,
        "provenance": status.provenance,
        "status": status,
    }


def _whole(config: dict[str, Any], name: str, path: Path, least: int) -> int:
    """``config[name]`` as a whole number in ``[least, MAX_STEPS]`` (integral floats such as
    ``2e6`` accepted), or a ``ValueError`` naming the file and field."""
    value = config[name]
    try:
        number = float(value) if not isinstance(value, bool) else math.nan
    except (TypeError, ValueError, OverflowError):
        number = math.nan
    if not math.isfinite(number) or not number.is_integer() or number < least:
        kind = "a positive" if least else "a non-negative"
        raise ValueError(f"{path}: {name} must be {kind} whole number, got "
                         f"{repr(value)[:80]}")
    if number > MAX_STEPS:
        raise ValueError(f"{path}: {name} must be at most {MAX_STEPS:.0e}, got {value!r}")
    return int(number)


def load_run(path: str | Path) -> RunCurve:
    """Load a run folder's config, status and episode curve."""
    path = Path(path)
    if not runs.is_run_dir(path):
        raise FileNotFoundError(f"{path} is not a run folder (needs {runs.RUN_LAYOUT})")
    ident = _identity(path)
    status = ident.pop("status")
    episodes = runs.read_episodes(path, labels=False)
    _check_episodes(episodes, ident, status)
    steps = episodes.steps
    last = int(steps[-1]) if len(steps) else 0
    return RunCurve(
        **ident,
        steps_done=status.steps_done if status.written else last,
        steps=steps,
        returns=episodes.returns,
        lengths=episodes.lengths,
    )


def _check_episodes(episodes: runs.EpisodeLog, ident: dict[str, Any],
                    status: runs.RunStatus) -> None:
    """Steps within the run (up to ``steps_done`` once complete, else to the last vector
    step of ``total_steps``) and lengths no longer than it (the log's own checks are
    :func:`xaer.training.runs.read_episodes`'); a ``ValueError`` naming the file and row
    otherwise."""
    n = int(ident["config"].get("num_envs") or 1)
    last = status.steps_done if ident["complete"] else -(-ident["total_steps"] // n) * n
    problems = [
        (episodes.steps > last, f"step is beyond the run's last step ({last:,})"),
        (episodes.lengths > max(last, 1), "length must be a whole number of steps within the "
         "run"),
    ]
    for bad, message in problems:
        if bad.any():
            row = int(np.flatnonzero(bad)[0])
            got = [str(episodes.steps[row]), f"{episodes.returns[row]:.7g}",
                   str(episodes.lengths[row])]
            raise ValueError(f"{episodes.path}, row {row + 2}: {message}, got {got}")


def load_summary(path: str | Path) -> RunSummary:
    """Load a summary folder's config, status, region statistics and binned curve."""
    path = Path(path)
    if not runs.is_summary_dir(path):
        raise FileNotFoundError(f"{path} is not a summary folder (needs "
                                f"{runs.SUMMARY_LAYOUT})")
    ident = _identity(path)
    status = ident.pop("status")
    total = ident["total_steps"]
    regions = read_columns(path, "regions", REGION_COLUMNS)
    quantiles = None
    if runs.has_table(path, "quantiles"):
        table = read_columns(path, "quantiles", QUANTILE_COLUMNS)
        quantiles = np.stack([table[n] for n in QUANTILE_COLUMNS[1:]], axis=1)
    curve = read_columns(path, "curve", CURVE_COLUMNS)
    for name, table, counts in (("regions", regions, "episodes"), ("curve", curve, "count")):
        _check_bins(runs.table_path(path, name), table, counts)
    iterations = None
    if runs.has_table(path, "iterations"):
        iterations = _read_iterations(path, total)
    return RunSummary(
        **ident,
        steps_done=status.steps_done,
        regions=BinStats(total, regions["episodes"].astype(np.int64), regions["mean"],
                         regions["median"], regions["q25"], regions["q75"], quantiles),
        curve=BinStats(total, curve["count"].astype(np.int64), curve["mean"], curve["median"],
                       curve["q25"], curve["q75"]),
        iterations=iterations,
    )


def _read_iterations(folder: Path, total_steps: int) -> IterationCurve:
    """A summary's iteration curve: end steps increasing up to the run's total, counts
    non-negative, a mean wherever an episode had ended by then."""
    path = runs.table_path(folder, "iterations")
    table = read_columns(folder, "iterations", ITERATION_COLUMNS)
    ends, counts, means = (table[c] for c in ITERATION_COLUMNS)
    problems = [
        (~np.isfinite(ends)) | (ends < 1) | (ends > total_steps) | (ends != np.rint(ends)),
        np.concatenate([[False], np.diff(ends) <= 0]),
        (~np.isfinite(counts)) | (counts < 0) | (counts != np.rint(counts)),
        np.isnan(means) & (np.cumsum(np.nan_to_num(counts)) > 0) | np.isinf(means)
        | (np.abs(means) > MAX_RETURN),
    ]
    what = ("end_step must be a whole step in [1, total_steps]", "end_step must increase",
            "episodes must be a non-negative count",
            "reward_mean must be finite once an episode has ended, within ±1e15")
    for bad, message in zip(problems, what, strict=True):
        if bad.any():
            row = int(np.flatnonzero(bad)[0])
            raise ValueError(f"{path}, row {row + 2}: {message}")
    return IterationCurve(ends.astype(np.int64), counts.astype(np.int64), means)


def _check_bins(path: Path, table: dict[str, np.ndarray], counts: str) -> None:
    """Counts finite and non-negative; every statistic finite where a bin has episodes."""
    n = table[counts]
    if not np.all(np.isfinite(n)) or np.any(n < 0):
        row = int(np.flatnonzero(~np.isfinite(n) | (n < 0))[0])
        raise ValueError(f"{path}, row {row + 2}: {counts} must be a non-negative count, "
                         f"got {n[row]}")
    for column in ("mean", "median", "q25", "q75"):
        bad = np.flatnonzero((n > 0) & ~np.isfinite(table[column]))
        if len(bad):
            raise ValueError(f"{path}, row {int(bad[0]) + 2}: {column} must be finite where "
                             f"episodes ended, got {table[column][bad[0]]}")
        bad = np.flatnonzero(np.abs(table[column]) > MAX_RETURN)
        if len(bad):
            raise ValueError(f"{path}, row {int(bad[0]) + 2}: {column} must lie within "
                             f"±{MAX_RETURN:.0e}, got {table[column][bad[0]]:.3g}")


def load_result(path: str | Path) -> Result:
    """Load a run folder or a summary folder (a folder that is both loads as the run)."""
    path = Path(path)
    if not path.is_dir():
        raise FileNotFoundError(f"no such folder: {path}")
    if runs.is_run_dir(path):
        return load_run(path)
    if runs.is_summary_dir(path):
        return load_summary(path)
    raise ValueError(f"{path} is neither a run folder ({runs.RUN_LAYOUT}) nor a summary "
                     f"folder ({runs.SUMMARY_LAYOUT})")


def load_results(roots: Iterable[str | Path]) -> list[Result]:
    """Every run and summary folder under ``roots``; a summary of a run also given is an error,
    since its seed would count twice."""
    paths = [p for root in roots for p in runs.find_results(root)]
    results = [load_result(p) for p in dict.fromkeys(paths)]
    run_folders = {yaml.safe_dump(r.config): r.path for r in results if isinstance(r, RunCurve)}
    for r in results:
        twin = run_folders.get(yaml.safe_dump(r.config)) if isinstance(r, RunSummary) else None
        if twin is not None:
            raise ValueError(f"{r.path} is a summary of {twin} (same config.yaml); give roots "
                             f"that hold each run once")
    return results


def read_columns(folder: Path, table: str, columns: Iterable[str]) -> dict[str, np.ndarray]:
    """Float columns of a folder's ``table`` (a key of :data:`xaer.training.runs.TABLES`) by
    name (an empty cell is NaN); every name must be there."""
    path, header, rows = runs.read_table(folder, table)
    missing = [c for c in columns if c not in header]
    if missing:
        raise ValueError(f"{path}: missing columns {missing}")
    out = {}
    for name in columns:
        i = header.index(name)
        try:
            out[name] = np.array([float(r[i]) if r[i] else np.nan for r in rows],
                                 dtype=np.float64)
        except ValueError as exc:
            raise ValueError(f"{path}: column {name} is not numbers ({exc})") from None
    return out
