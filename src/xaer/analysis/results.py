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

from xaer import folder_io

CONFIG_FILE = "config.yaml"
EPISODES_FILE = "episodes.csv"
STATUS_FILE = "status.json"
REGIONS_FILE = "regions.csv"
QUANTILES_FILE = "quantiles.csv"
CURVE_FILE = "curve.csv"
CLUSTERS_FILE = "clusters.csv"
LABELS_FILE = "labels.csv"
ITERATIONS_FILE = "iterations.csv"
ITERATION_COLUMNS = ("end_step", "episodes", "reward_mean")
REGION_COLUMNS = ("region", "start_step", "end_step", "episodes", "median", "q25", "q75", "mean")
CURVE_COLUMNS = ("end_step", "median", "q25", "q75", "mean", "count")
QUANTILE_POINTS = 101  # order statistics kept per region, so that summaries can be pooled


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
class RunCurve:
    """A run's identity (task, algo, variant, seed) and its episode-return curve."""

    path: Path
    env_id: str
    algo: str
    variant: str
    seed: int
    total_steps: int
    steps_done: int
    complete: bool
    steps: np.ndarray
    returns: np.ndarray
    lengths: np.ndarray
    config: dict[str, Any] = field(repr=False)
    provenance: list[dict[str, Any]] = field(default_factory=list, repr=False)

    @property
    def task(self) -> tuple[str, str]:
        """The (algo, env_id) pair that names a row of the results table."""
        return self.algo, self.env_id


@dataclass(frozen=True)
class RunSummary:
    """A summary folder: a run's identity, its per-region statistics (``regions.csv`` and
    ``quantiles.csv``), its binned learning curve (``curve.csv``) and its iteration curve
    (``iterations.csv``; summaries made before it existed have none)."""

    path: Path
    env_id: str
    algo: str
    variant: str
    seed: int
    total_steps: int
    steps_done: int
    complete: bool
    regions: BinStats = field(repr=False)
    curve: BinStats = field(repr=False)
    config: dict[str, Any] = field(repr=False)
    provenance: list[dict[str, Any]] = field(default_factory=list, repr=False)
    iterations: IterationCurve | None = field(default=None, repr=False)  # older: None

    @property
    def task(self) -> tuple[str, str]:
        """The (algo, env_id) pair that names a row of the results table."""
        return self.algo, self.env_id


Result = RunCurve | RunSummary


def is_run_dir(path: Path) -> bool:
    """Whether ``path`` holds a run (a config and an episodes file)."""
    return (path / CONFIG_FILE).is_file() and (path / EPISODES_FILE).is_file()


def is_summary_dir(path: Path) -> bool:
    """Whether ``path`` holds a run summary (a config, a regions file and a curve file)."""
    return all((path / name).is_file() for name in (CONFIG_FILE, REGIONS_FILE, CURVE_FILE))


def find_runs(root: str | Path) -> list[Path]:
    """Every run folder at or below ``root``, sorted."""
    root = Path(root)
    if not root.exists():
        raise FileNotFoundError(f"no such folder: {root}")
    if is_run_dir(root):
        return [root]
    return sorted(p.parent for p in root.rglob(CONFIG_FILE) if is_run_dir(p.parent))


def find_results(root: str | Path) -> list[Path]:
    """Every run folder and summary folder at or below ``root``, sorted."""
    root = Path(root)
    if not root.exists():
        raise FileNotFoundError(f"no such folder: {root}")
    if is_run_dir(root) or is_summary_dir(root):
        return [root]
    return sorted(p.parent for p in root.rglob(CONFIG_FILE)
                  if is_run_dir(p.parent) or is_summary_dir(p.parent))


def _identity(path: Path) -> dict[str, Any]:
    """The config and status of a run or summary folder, as :class:`RunCurve` fields."""
    config = folder_io.load_yaml(folder_io.read_text(
        path / CONFIG_FILE, folder_io.CONFIG_LIMIT, "a run's config.yaml holds"),
        path / CONFIG_FILE) or {}
    if not isinstance(config, dict):
        raise ValueError(f"{path / CONFIG_FILE}: expected a mapping of fields, got "
                         f"{type(config).__name__}")
    missing = [k for k in ("env_id", "algo", "total_steps") if k not in config]
    if missing:
        raise ValueError(f"{path / CONFIG_FILE}: missing {missing}")
    for name in ("env_id", "algo", "variant", "replay"):
        value = config.get(name)
        if (value is not None or name in ("env_id", "algo")) and (
                not isinstance(value, str) or not value):
            raise ValueError(f"{path / CONFIG_FILE}: {name} must be a non-empty string, got "
                             f"{repr(value)[:80]}")
    total_steps = _whole(config, "total_steps", path / CONFIG_FILE, 1)
    for name, least in (("seed", 0), ("num_envs", 1), ("learning_starts", 0)):
        if config.get(name) is not None:
            _whole(config, name, path / CONFIG_FILE, least)
    status: dict[str, Any] = {}
    if folder_io.lexists(path / STATUS_FILE):
        status = folder_io.check_status(folder_io.load_json(folder_io.read_text(
            path / STATUS_FILE, folder_io.STATUS_LIMIT, "a run's status.json holds"),
            path / STATUS_FILE), path / STATUS_FILE, total_steps)
    return {
        "path": path,
        "env_id": str(config["env_id"]),
        "algo": str(config["algo"]),
        "variant": str(config.get("variant", config.get("replay", "?"))),
        "seed": _whole(config, "seed", path / CONFIG_FILE, 0) if config.get("seed") is not None
        else 0,
        "total_steps": total_steps,
        "complete": status.get("complete", False),
        "config": config,
        "provenance": list(status.get("provenance") or []),
        "status": status,
    }


# Bounds a reader accepts, so that what it prints and allocates stays bounded: steps (the
# analysis allocates per training iteration of 1024 steps) and episode returns (no task pays
# more; a larger mean would print as hundreds of digits).
MAX_STEPS = 10**10
MAX_RETURN = 1e15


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
    if not is_run_dir(path):
        raise FileNotFoundError(f"{path} is not a run folder (needs {CONFIG_FILE} and "
                                f"{EPISODES_FILE})")
    ident = _identity(path)
    status = ident.pop("status")
    header, rows = folder_io.read_csv_rows(path / EPISODES_FILE, columns=3)
    if header[:3] != ["step", "return", "length"]:
        raise ValueError(f"{path / EPISODES_FILE}: header must start with step,return,length")
    try:
        table = np.array(rows, dtype=np.float64).reshape(-1, 3)
    except ValueError as exc:
        raise ValueError(f"{path / EPISODES_FILE}: not numbers ({exc})") from None
    bad = np.flatnonzero(~np.isfinite(table).all(axis=1))
    if len(bad):
        raise ValueError(f"{path / EPISODES_FILE}, row {int(bad[0]) + 2}: step, return and "
                         f"length must be finite numbers, got {rows[int(bad[0])]}")
    _check_episodes(path / EPISODES_FILE, table, rows, ident, status)
    return RunCurve(
        **ident,
        steps_done=int(status.get("steps_done", table[-1, 0] if len(table) else 0)),
        steps=table[:, 0].astype(np.int64),
        returns=table[:, 1],
        lengths=table[:, 2].astype(np.int64),
    )


def _check_episodes(path: Path, table: np.ndarray, rows: list[list[str]],
                    ident: dict[str, Any], status: dict[str, Any]) -> None:
    """Steps whole, non-decreasing and within the run (up to ``steps_done`` once complete,
    else to the last vector step of ``total_steps``); lengths whole and non-negative; returns
    within ``MAX_RETURN``; a ``ValueError`` naming the file and row otherwise."""
    steps, returns, lengths = table.T
    n = int(ident["config"].get("num_envs") or 1)
    last = status["steps_done"] if ident["complete"] else -(-ident["total_steps"] // n) * n
    problems = [
        ((steps < 0) | (steps != np.rint(steps)), "step must be a non-negative whole number"),
        (np.concatenate([[False], np.diff(steps) < 0]), "step must not decrease"),
        (steps > last, f"step is beyond the run's last step ({last:,})"),
        ((lengths < 0) | (lengths != np.rint(lengths)) | (lengths > max(last, 1)),
         "length must be a whole number of steps within the run"),
        (np.abs(returns) > MAX_RETURN, f"return must lie within ±{MAX_RETURN:.0e}"),
    ]
    for bad, message in problems:
        if bad.any():
            row = int(np.flatnonzero(bad)[0])
            raise ValueError(f"{path}, row {row + 2}: {message}, got {rows[row]}")


def load_summary(path: str | Path) -> RunSummary:
    """Load a summary folder's config, status, region statistics and binned curve."""
    path = Path(path)
    if not is_summary_dir(path):
        raise FileNotFoundError(f"{path} is not a summary folder (needs {CONFIG_FILE}, "
                                f"{REGIONS_FILE} and {CURVE_FILE})")
    ident = _identity(path)
    status = ident.pop("status")
    total = ident["total_steps"]
    regions = read_csv_columns(path / REGIONS_FILE, REGION_COLUMNS)
    quantiles = None
    if (path / QUANTILES_FILE).is_file():
        names = ("region", *(f"q{k}" for k in range(QUANTILE_POINTS)))
        table = read_csv_columns(path / QUANTILES_FILE, names)
        quantiles = np.stack([table[n] for n in names[1:]], axis=1)
    curve = read_csv_columns(path / CURVE_FILE, CURVE_COLUMNS)
    for name, table, counts in ((REGIONS_FILE, regions, "episodes"), (CURVE_FILE, curve, "count")):
        _check_bins(path / name, table, counts)
    iterations = None
    if (path / ITERATIONS_FILE).is_file():
        iterations = _read_iterations(path / ITERATIONS_FILE, total)
    return RunSummary(
        **ident,
        steps_done=int(status.get("steps_done", 0)),
        regions=BinStats(total, regions["episodes"].astype(np.int64), regions["mean"],
                         regions["median"], regions["q25"], regions["q75"], quantiles),
        curve=BinStats(total, curve["count"].astype(np.int64), curve["mean"], curve["median"],
                       curve["q25"], curve["q75"]),
        iterations=iterations,
    )


def _read_iterations(path: Path, total_steps: int) -> IterationCurve:
    """A summary's iteration curve: end steps increasing up to the run's total, counts
    non-negative, a mean wherever an episode had ended by then."""
    table = read_csv_columns(path, ITERATION_COLUMNS)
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
    if is_run_dir(path):
        return load_run(path)
    if is_summary_dir(path):
        return load_summary(path)
    raise ValueError(f"{path} is neither a run folder ({CONFIG_FILE} and {EPISODES_FILE}) nor "
                     f"a summary folder ({CONFIG_FILE}, {REGIONS_FILE} and {CURVE_FILE})")


def load_results(roots: Iterable[str | Path]) -> list[Result]:
    """Every run and summary folder under ``roots``; a summary of a run also given is an error,
    since its seed would count twice."""
    paths = [p for root in roots for p in find_results(root)]
    results = [load_result(p) for p in dict.fromkeys(paths)]
    runs = {yaml.safe_dump(r.config): r.path for r in results if isinstance(r, RunCurve)}
    for r in results:
        twin = runs.get(yaml.safe_dump(r.config)) if isinstance(r, RunSummary) else None
        if twin is not None:
            raise ValueError(f"{r.path} is a summary of {twin} (same config.yaml); give roots "
                             f"that hold each run once")
    return results


def read_csv(path: str | Path) -> tuple[list[str], list[list[str]]]:
    """A CSV file's header and its non-empty rows, as text."""
    return folder_io.read_csv_rows(path)


def read_csv_columns(path: Path, columns: Iterable[str]) -> dict[str, np.ndarray]:
    """Float columns of a CSV file by name (an empty cell is NaN); every name must be there."""
    header, rows = read_csv(path)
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
