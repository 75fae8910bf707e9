"""The run folder, the one module that knows its files: their names and columns, their
writers and typed readers, the lock, and the summary folder that ``xaer summarize`` makes
of a run (the checkpoint format itself is :mod:`xaer.training.checkpoints`).

A run folder holds (see docs/training.md, "Run folder")::

    config.yaml         the full resolved TrainConfig
    episodes.csv        step,return,length,<one column per explanation label>
    clusters.csv        step,cluster,size,priority_mass,p_cluster,samples
    metrics.csv         step,gradient_steps,loss,q_mean,td_error_mean,td_error_max,...
    status.json         {"steps_done": int, "total_steps": int, "complete": bool}
    checkpoints/latest.pt
    tb/                 TensorBoard scalars (when tensorboard is installed)

A summary folder keeps ``config.yaml`` and ``status.json`` and, in place of the logs,
``regions.csv``, ``quantiles.csv``, ``curve.csv``, ``iterations.csv``, ``labels.csv`` and a
``clusters.csv`` of cluster shares (their contents: :mod:`xaer.analysis.summary`). Other
modules reach these files only through this one's functions (tested).

The CSV files are appended to as training runs and flushed at every checkpoint; a checkpoint
records their byte lengths, row counts and digests so that a resumed run first cuts away rows
written after it, and only where the kept rows are the ones it left
(:func:`check_log_prefixes`).
"""

from __future__ import annotations

import contextlib
import csv
import dataclasses
import fcntl
import hashlib
import io
import json
import logging
import os
import shutil
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from xaer import folder_io
from xaer.training.config import ConfigError, TrainConfig
from xaer.training.provenance import differs, provenance

_log = logging.getLogger("xaer.train")

CONFIG = "config.yaml"
EPISODES = "episodes.csv"
CLUSTERS = "clusters.csv"
METRICS = "metrics.csv"
STATUS = "status.json"
CHECKPOINTS = "checkpoints"
LATEST = "latest.pt"
PREVIOUS = "previous.pt"  # the checkpoint before the latest, kept as a fallback
TENSORBOARD = "tb"
EPISODE_COLUMNS = ("step", "return", "length")
CLUSTER_COLUMNS = ("step", "cluster", "size", "priority_mass", "p_cluster", "samples")
# One row per log_interval (docs/training.md, "Run folder"); the learner's columns are empty
# before the first gradient step, the episode columns when no episode ended since the last row.
METRIC_COLUMNS = ("step", "gradient_steps", "loss", "q_mean", "td_error_mean", "td_error_max",
                  "importance_weight_mean", "buffer_fill", "clusters", "episode_return",
                  "episode_length", "steps_per_second")
_METRIC_INTS = ("step", "gradient_steps", "clusters")
EVALUATION = "evaluation.csv"  # what older versions of ``xaer evaluate`` wrote into the folder

# A summary folder (``xaer summarize``, :mod:`xaer.analysis.summary`) keeps the run's config
# and status files, and these tables in place of its logs.
REGIONS = "regions.csv"
QUANTILES = "quantiles.csv"
CURVE = "curve.csv"
ITERATIONS = "iterations.csv"
LABELS = "labels.csv"
SHARES = CLUSTERS  # a summary's cluster shares (another schema, the run folder's name)
# Their columns (labels.csv: LABEL_COLUMNS, then one per label).
REGION_COLUMNS = ("region", "start_step", "end_step", "episodes", "median", "q25", "q75", "mean")
QUANTILE_POINTS = 101  # order statistics kept per region, so that summaries can be pooled
QUANTILE_COLUMNS = ("region", *(f"q{k}" for k in range(QUANTILE_POINTS)))
CURVE_COLUMNS = ("end_step", "median", "q25", "q75", "mean", "count")
ITERATION_COLUMNS = ("end_step", "episodes", "reward_mean")
LABEL_COLUMNS = ("end_step", "steps")
SHARE_COLUMNS = ("step", "cluster", "buffer_share", "sample_share")
# The tables :func:`read_table` and :func:`write_summary` know, by what they hold.
TABLES = {"episodes": EPISODES, "clusters": CLUSTERS, "metrics": METRICS, "regions": REGIONS,
          "quantiles": QUANTILES, "curve": CURVE, "iterations": ITERATIONS, "labels": LABELS,
          "shares": SHARES}
SUMMARY_TABLES = ("regions", "quantiles", "curve", "iterations", "labels", "shares")
# Bounds a reader accepts, so that what it prints and allocates stays bounded: steps (the
# analysis allocates per training iteration of 1024 steps) and episode returns (no task pays
# more; a larger mean would print as hundreds of digits).
MAX_STEPS = 10**10
MAX_RETURN = 1e15
# What a run folder and a summary folder must hold, in words (for error messages).
RUN_LAYOUT = f"{CONFIG} and {EPISODES}"
SUMMARY_LAYOUT = f"{CONFIG}, {REGIONS} and {CURVE}"


@dataclass(frozen=True)
class GridRun:
    """One run of a grid: its config and its folder (both grid backends take these)."""

    config: TrainConfig
    run_dir: Path


@dataclass(frozen=True)
class RunRecord:
    """What a run folder records of a run, as its checkpoints repeat it: the resolved
    config as plain data (``TrainConfig.to_dict``) and the provenance entries."""

    config: dict[str, Any]
    provenance: list[dict[str, Any]]


LinkError = folder_io.LinkError  # a link in place of a run folder's file or folder: refused


class RunBusyError(RuntimeError):
    """The run folder is held by another process (its lock names the holder's PID)."""


LOCK = ".lock"


@contextlib.contextmanager
def run_lock(folder: str | Path, what: str = "run") -> Iterator[None]:
    """Hold ``folder``'s lock file for the block: one writer per run (or per grid root).

    ``fcntl.flock`` on ``folder/.lock``, so a process that dies frees it; a second holder is
    a :class:`RunBusyError` naming the first one's PID. The lock file records the holder's
    PID and stays behind (empty of meaning once unlocked).
    """
    path = Path(folder) / LOCK
    fd = _open_no_follow(path, os.O_RDWR | os.O_CREAT)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.pread(fd, 32, 0).decode(errors="replace").strip() or "unknown"
            raise RunBusyError(f"{folder} is in use by process {holder} (another xaer "
                               f"{what}); wait for it to finish or stop it") from None
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
        yield
    finally:
        os.close(fd)  # closing releases the lock


def clear_run(run_dir: str | Path) -> None:
    """Empty a run folder for a new run, holding its lock meanwhile: a run that another
    process is training there is never deleted (a :class:`RunBusyError` instead)."""
    run_dir = Path(run_dir)
    with run_lock(run_dir, "train or resume"):
        for entry in run_dir.iterdir():
            if entry.name == LOCK:
                continue
            if entry.is_dir() and not entry.is_symlink():
                shutil.rmtree(entry)
            else:
                entry.unlink()


def _open_no_follow(path: Path, flags: int, dir_fd: int | None = None) -> int:
    """``os.open`` that refuses a symbolic link at ``path`` (a :class:`LinkError`)."""
    return folder_io.open_no_follow(path, flags, dir_fd=dir_fd)


def open_for_writing(path: str | Path, append: bool = False) -> Any:
    """A UTF-8 text file opened for writing (or appending) without following a symbolic
    link."""
    flags = os.O_WRONLY | os.O_CREAT | (os.O_APPEND if append else os.O_TRUNC)
    return os.fdopen(_open_no_follow(Path(path), flags), "a" if append else "w", newline="",
                     encoding="utf-8")


# Every file and folder a run folder may hold (none of them may be a link).
RUN_FILES = (LOCK, CONFIG, CONFIG + ".tmp", EPISODES, CLUSTERS, METRICS, STATUS,
             STATUS + ".tmp", EVALUATION)


def check_no_links(run_dir: str | Path) -> None:
    """Refuse (:class:`LinkError`) a run folder holding a symbolic link in place of any of
    its files or folders (``checkpoints/`` and ``tb/`` and everything in them included)."""
    folder_io.check_no_links(run_dir, RUN_FILES, trees=(CHECKPOINTS, TENSORBOARD))


class CheckpointError(RuntimeError):
    """What a resume needs of a run folder is missing, unreadable, corrupt or of another run:
    its checkpoint (:mod:`xaer.training.checkpoints`), its status, or its logs' rows."""


# -- config and status -----------------------------------------------------------------------


def write_config(run_dir: str | Path, config: TrainConfig) -> None:
    """Write the run's resolved config to ``config.yaml`` (atomically, never through a link)."""
    _write_config_record(run_dir, config.to_dict())


def _write_config_record(run_dir: str | Path, record: Mapping[str, Any]) -> None:
    import yaml

    atomic_write(Path(run_dir) / CONFIG, yaml.safe_dump(dict(record), sort_keys=False
                                                               ).encode())


def read_config(run_dir: str | Path) -> TrainConfig:
    """The :class:`TrainConfig` stored in a run folder, read as its record
    (:func:`xaer.training.compat.recorded`)."""
    path = Path(run_dir) / CONFIG
    if not folder_io.lexists(path):
        raise ConfigError(f"{run_dir} is not a run folder: {CONFIG} is missing")
    try:
        text = folder_io.read_text(path, folder_io.CONFIG_LIMIT, "a run's config.yaml holds")
    except folder_io.FolderError as exc:
        raise ConfigError(str(exc)) from None
    return TrainConfig.from_yaml_text(text, path, record=True)


def write_status(run_dir: str | Path, steps_done: int, total_steps: int, complete: bool,
                 provenance: list[dict[str, Any]] | None = None) -> None:
    """Write ``status.json`` atomically (a reader never sees half a file), with the run's
    provenance entries (``xaer.training.provenance``) where given."""
    data: dict[str, Any] = {"steps_done": int(steps_done), "total_steps": int(total_steps),
                            "complete": bool(complete)}
    if provenance is not None:
        data["provenance"] = provenance
    atomic_write(Path(run_dir) / STATUS, json.dumps(data).encode())


def record_start(run_dir: str | Path, config: TrainConfig, steps_done: int,
                 new: bool, settings: Mapping[str, Sequence[Any]] | None = None) -> RunRecord:
    """Record in the run folder that this process trains the run from ``steps_done`` on: a
    ``new`` run's ``config.yaml``, then ``status.json`` with the run's provenance entries:
    those the folder holds, and this process's, appended at every start, so that each
    interruption shows; a resume's entry names under ``changed`` what differs from the
    entry before it (another machine, other code or libraries; empty where nothing did).
    ``settings``: the run settings a resume changed (``RESUME_SETTINGS``, name -> [before,
    now]), written to ``config.yaml`` and kept in the entry under ``settings``."""
    record = config.to_dict()
    if new or settings:
        _write_config_record(run_dir, record)
    history = read_status(run_dir).provenance
    now: dict[str, Any] = {"from_step": int(steps_done),
                           **provenance(config.agent.get("precision", "fp32"), config.device)}
    if settings:
        now["settings"] = {name: list(values) for name, values in settings.items()}
    if history:
        now["changed"] = differs(history[-1], now)
    history = [*history, now]
    write_status(run_dir, steps_done, config.total_steps, complete=False, provenance=history)
    return RunRecord(record, history)


@dataclass(frozen=True)
class RunStatus:
    """``status.json``: how far the run is, and its provenance entries (one per start of
    training, :mod:`xaer.training.provenance`). ``written`` is False for a folder without one,
    which has done nothing yet (a summary made of such a run has none either)."""

    steps_done: int
    total_steps: int | None
    complete: bool
    provenance: list[dict[str, Any]] = dataclasses.field(default_factory=list)
    written: bool = True


def read_status(run_dir: str | Path, total_steps: int | None = None) -> RunStatus:
    """``status.json`` of a run or summary folder, read by schema (types checked, ``complete``
    exactly when ``steps_done`` reached ``total_steps``, which must be the config's where
    given; a :class:`CheckpointError` naming the file and field otherwise)."""
    path = Path(run_dir) / STATUS
    if not folder_io.lexists(path):
        return RunStatus(0, None, False, written=False)
    try:
        status = folder_io.load_json(folder_io.read_text(
            path, folder_io.STATUS_LIMIT, "a run's status.json holds"), path)
        _check_status(status, path, total_steps)
    except folder_io.FolderError as exc:
        raise CheckpointError(str(exc)) from None
    return RunStatus(status["steps_done"], status.get("total_steps"), status["complete"],
                     list(status.get("provenance") or []))


def _check_status(status: Any, path: Path, total_steps: int | None) -> None:
    """``status.json``'s fields checked by schema: ``steps_done`` a non-negative integer,
    ``total_steps`` a positive integer (or null before a run starts), ``complete`` a boolean
    that is true exactly when ``steps_done`` reached ``total_steps``, ``provenance`` a list of
    objects; with ``total_steps`` given (the run's config), the status's must equal it. Any
    breach is a :class:`~xaer.folder_io.FolderError` naming the file and field."""
    def bad(want: str, got: Any) -> folder_io.FolderError:
        return folder_io.FolderError(f"{path} is malformed: it needs {want}, got "
                                     f"{repr(got)[:80]}")

    if not isinstance(status, dict):
        raise bad("a non-negative integer steps_done, a positive integer total_steps and a "
                  "boolean complete (a JSON object)", status)
    steps, total, complete = (status.get(k) for k in ("steps_done", "total_steps", "complete"))
    if not _is_count(steps):
        raise bad("a non-negative integer steps_done", steps)
    if total is not None and (not _is_count(total) or total < 1):
        raise bad("a positive integer total_steps", total)
    if not isinstance(complete, bool):
        raise bad("a boolean complete (true or false)", complete)
    if total_steps is not None and total is not None and total != total_steps:
        raise folder_io.FolderError(f"{path}: total_steps is {total:,} but the run's "
                                    f"{CONFIG} says {total_steps:,}")
    if total is None and complete:
        raise folder_io.FolderError(f"{path}: complete is true without a total_steps")
    if total is not None and complete != (steps >= total):
        raise folder_io.FolderError(f"{path}: complete is {str(complete).lower()} but "
                                    f"steps_done is {steps:,} of total_steps {total:,}")
    history = status.get("provenance", [])
    if history is not None and (not isinstance(history, list) or not all(
            isinstance(entry, dict) for entry in history)):
        raise bad("a list of objects as provenance", history)


def _is_count(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool) and value >= 0


def is_complete(run_dir: str | Path) -> bool:
    """Whether the run in ``run_dir`` has finished its step budget."""
    return read_status(run_dir).complete


def holds_run(folder: str | Path) -> bool:
    """Whether ``folder`` holds a run already (its ``config.yaml``, written when it starts)."""
    return (Path(folder) / CONFIG).exists()


def status_path(run_dir: str | Path) -> Path:
    """Where a run's status lives (for messages that tell what to remove or mend)."""
    return Path(run_dir) / STATUS


def tensorboard_dir(run_dir: str | Path) -> Path:
    """The folder of a run's TensorBoard scalars."""
    return Path(run_dir) / TENSORBOARD


def remove_tensorboard(run_dir: str | Path) -> None:
    """Remove a run's TensorBoard scalars (a run trained again from step 0 would show its
    curves twice)."""
    if tensorboard_dir(run_dir).is_dir():
        shutil.rmtree(tensorboard_dir(run_dir))


# -- episodes.csv, clusters.csv and metrics.csv ---------------------------------------------


class CsvLog:
    """An append-only CSV file with a fixed header, cut back to a byte length on resume."""

    def __init__(self, path: str | Path, columns: Sequence[str], truncate_to: int | None = None):
        self.path = Path(path)
        self.columns = tuple(columns)
        header = ",".join(self.columns) + "\n"
        if truncate_to is None:
            self._file = open_for_writing(self.path)
            self._file.write(header)
            self._digest, self.rows = hashlib.sha256(header.encode()), 0
        else:
            if not folder_io.lexists(self.path):
                raise CheckpointError(f"{self.path} is missing; cannot resume the run")
            fd = _open_no_follow(self.path, os.O_RDWR | os.O_APPEND)
            try:
                size = os.fstat(fd).st_size
                first = os.pread(fd, len(header) + 1, 0).split(b"\n", 1)[0] + b"\n"
                if first != header.encode():
                    raise CheckpointError(f"{self.path} has header "
                                          f"{first.decode(errors='replace').strip()!r:.200}, "
                                          f"expected {header.strip()!r}")
                if size < truncate_to:
                    raise CheckpointError(f"{self.path} is shorter ({size} bytes) than the "
                                          f"checkpoint recorded ({truncate_to} bytes)")
                self._digest, self.rows = _prefix_digest(self.path, truncate_to)
                os.ftruncate(fd, truncate_to)
                self._file = os.fdopen(fd, "a", newline="", encoding="utf-8")
            except BaseException:
                os.close(fd)
                raise

    def write_text(self, text: str) -> None:
        """Append already formatted rows (each ending in a newline)."""
        try:
            self._file.write(text)
        except OSError as exc:
            raise write_error(exc, self.path) from None
        self._digest.update(text.encode())
        self.rows += text.count("\n")

    def prefix(self) -> dict[str, Any]:
        """The rows written so far and the SHA-256 of the file's bytes up to them (what a
        checkpoint records, to check on resume that the file it cuts is the one it left)."""
        return {"rows": self.rows, "sha256": self._digest.hexdigest()}

    def flush(self) -> int:
        """Flush to disk; return the file's byte length (recorded by checkpoints)."""
        try:
            self._file.flush()
            os.fsync(self._file.fileno())
        except OSError as exc:
            raise write_error(exc, self.path) from None
        return self._file.tell()

    def close(self) -> None:
        """Flush and close the file (closed even when the flush fails, which is raised)."""
        if self._file.closed:
            return
        try:
            self._file.flush()
        except OSError as exc:
            raise write_error(exc, self.path) from None
        finally:
            with contextlib.suppress(OSError):  # a failed flush fails again on close
                self._file.close()


LOG_FILES = {"episodes": EPISODES, "clusters": CLUSTERS, "metrics": METRICS}


class RunLogFiles:
    """A run's three CSV logs, opened together: ``episodes.csv`` (one row per finished
    episode, a column per explanation label), ``clusters.csv`` and ``metrics.csv`` (one
    snapshot per ``log_interval``). ``offsets`` (from :meth:`flush`, as a checkpoint holds
    them) reopens a resumed run's files cut back to where that checkpoint left them."""

    def __init__(self, run_dir: str | Path, labels: Sequence[str],
                 offsets: Mapping[str, int] | None = None) -> None:
        cut = offsets or {}
        run_dir = Path(run_dir)
        self.episodes = CsvLog(run_dir / EPISODES, (*EPISODE_COLUMNS, *labels),
                               truncate_to=cut.get("episodes"))
        self.clusters = CsvLog(run_dir / CLUSTERS, CLUSTER_COLUMNS,
                               truncate_to=cut.get("clusters"))
        self.metrics = CsvLog(run_dir / METRICS, METRIC_COLUMNS, truncate_to=cut.get("metrics"))

    def write_episodes(self, step: int, returns: np.ndarray, lengths: np.ndarray,
                       label_counts: np.ndarray) -> None:
        """Rows for the episodes that ended at env step ``step`` (:func:`format_episode_rows`)."""
        self.episodes.write_text(format_episode_rows(step, returns, lengths, label_counts))

    def write_snapshot(self, step: int, stats: Mapping[str, Mapping[str, Any]],
                       metrics: Mapping[str, float | int | None]) -> None:
        """The clusters' rows and the metrics row of one snapshot at env step ``step``."""
        self.clusters.write_text(format_cluster_rows(step, stats))
        self.metrics.write_text(format_metrics_row(metrics))

    def flush(self) -> dict[str, int]:
        """Flush the files to disk; their byte lengths, for a checkpoint."""
        return {name: getattr(self, name).flush() for name in LOG_FILES}

    def prefixes(self) -> dict[str, dict[str, Any]]:
        """Each file's rows so far and their SHA-256 (:meth:`CsvLog.prefix`), for a checkpoint."""
        return {name: getattr(self, name).prefix() for name in LOG_FILES}

    def close(self) -> None:
        """Close the three files (each one, even when another fails; the first error raised)."""
        with contextlib.ExitStack() as stack:
            for name in reversed(tuple(LOG_FILES)):
                stack.callback(getattr(self, name).close)


def check_log_prefixes(run_dir: str | Path, lengths: Any, prefixes: Any) -> None:
    """Refuse (:class:`CheckpointError`, naming the file) to resume a run whose CSV logs are
    not what its checkpoint left: each log's cut at the recorded byte length must fall on a
    row boundary, and where the checkpoint records it (``prefixes``, from
    :meth:`CsvLog.prefix`; checkpoints written before it hold none and get the boundary
    check only) the kept rows must be as many as recorded with the recorded SHA-256. Checked
    before any file is cut, so a refused resume loses nothing."""
    if not isinstance(lengths, dict):
        raise CheckpointError(f"the checkpoint of {run_dir} holds no log lengths")
    for name, file in LOG_FILES.items():
        length = lengths.get(name)
        if isinstance(length, bool) or not isinstance(length, int) or length < 0:
            raise CheckpointError(f"the checkpoint of {run_dir} records a length "
                                  f"{length!r:.40} for {file}, not a byte count")
        path = Path(run_dir) / file
        if not folder_io.lexists(path):
            raise CheckpointError(f"{path} is missing; cannot resume the run")
        digest, rows = _prefix_digest(path, length)
        record = prefixes.get(name) if isinstance(prefixes, dict) else None
        if prefixes is not None and (not isinstance(record, dict) or record.get("rows") != rows
                                     or record.get("sha256") != digest.hexdigest()):
            want = record.get("rows") if isinstance(record, dict) else "?"
            raise CheckpointError(
                f"{path}: its first {length:,} bytes are not the {want} rows the checkpoint "
                f"recorded (they hold {rows:,} rows with another SHA-256): the log was changed "
                "since; refusing to resume rather than continue from other rows")


def _prefix_digest(path: Path, length: int) -> tuple[Any, int]:
    """The SHA-256 (a running hash) of the first ``length`` bytes of the log at ``path`` and
    the rows they hold after the header; a cut that is not on a row boundary, or a file
    shorter than ``length``, is a :class:`CheckpointError`."""
    fd = _open_no_follow(path, os.O_RDONLY | os.O_NONBLOCK)
    with os.fdopen(fd, "rb") as f:
        size = os.fstat(fd).st_size
        if size < length:
            raise CheckpointError(f"{path} is shorter ({size} bytes) than the checkpoint "
                                  f"recorded ({length} bytes)")
        digest, lines, last, left = hashlib.sha256(), 0, b"", length
        while left:
            chunk = f.read(min(left, 1 << 20))
            if not chunk:
                raise CheckpointError(f"{path} shrank while it was read")
            digest.update(chunk)
            lines += chunk.count(b"\n")
            last, left = chunk[-1:], left - len(chunk)
    if last != b"\n":
        raise CheckpointError(f"{path}: the checkpoint's cut at byte {length:,} falls inside "
                              "a row (the log was changed since); refusing to resume rather "
                              "than merge two rows")
    return digest, lines - 1


def format_episode_rows(
    step: int, returns: np.ndarray, lengths: np.ndarray, label_counts: np.ndarray
) -> str:
    """CSV rows of finished episodes that ended at global env step ``step``.

    ``returns`` (E,), ``lengths`` (E,), ``label_counts`` (E, L) integer counts of steps that
    carried each label. Returns are written with 7 significant digits.
    """
    if len(returns) == 0:
        return ""
    head = [f"{step},{r:.7g},{n}" for r, n in zip(returns.tolist(), lengths.tolist(), strict=True)]
    if label_counts.shape[1] == 0:
        return "\n".join(head) + "\n"
    tails = label_counts.astype(str)
    rows = [h + "," + ",".join(t) for h, t in zip(head, tails.tolist(), strict=True)]
    return "\n".join(rows) + "\n"


def format_cluster_rows(step: int, stats: Mapping[str, Mapping[str, Any]]) -> str:
    """CSV rows of one snapshot of cluster statistics: cluster name -> its figures."""
    out = io.StringIO()
    writer = csv.writer(out, lineterminator="\n")
    for name, s in stats.items():
        writer.writerow([step, name, int(s["size"]), f"{float(s['priority_mass']):.7g}",
                         f"{float(s['p_cluster']):.7g}", int(s["samples"])])
    return out.getvalue()


def format_metrics_row(values: Mapping[str, float | int | None]) -> str:
    """One ``metrics.csv`` row: integers as they are, floats with 7 significant digits,
    a missing (None) value as an empty field."""
    cells = []
    for name in METRIC_COLUMNS:
        value = values.get(name)
        if value is None:
            cells.append("")
        elif name in _METRIC_INTS:
            cells.append(str(int(value)))
        else:
            cells.append(f"{float(value):.7g}")
    return ",".join(cells) + "\n"


@dataclass(frozen=True)
class EpisodeLog:
    """``episodes.csv``: per finished episode the env step it ended at, its return and length,
    and (read with ``labels``) how many of its steps carried each explanation label."""

    path: Path
    steps: np.ndarray  # (E,) int64, non-decreasing
    returns: np.ndarray  # (E,) float64
    lengths: np.ndarray  # (E,) int64
    labels: tuple[str, ...]
    label_counts: np.ndarray | None  # (E, L) int64; None when read without labels

    def label(self, name: str) -> np.ndarray:
        """How many steps of each episode carried the label ``name`` (E,)."""
        if self.label_counts is None or name not in self.labels:
            raise KeyError(f"{self.path} holds no counts of label {name!r}"
                           + ("" if self.label_counts is not None else " (read without labels)"))
        return self.label_counts[:, self.labels.index(name)]


def read_episodes(run_dir: str | Path, labels: bool = True) -> EpisodeLog:
    """A run's ``episodes.csv``, checked: a header starting ``step,return,length``, finite
    numbers, steps whole, non-negative and non-decreasing, lengths whole and non-negative,
    returns within ``MAX_RETURN``; a ``ValueError`` naming the file and row otherwise.
    Without ``labels`` only the first three columns are read (a large log reads faster)."""
    path = Path(run_dir) / EPISODES
    header, rows = folder_io.read_csv_rows(path, columns=None if labels else 3)
    if header[:3] != list(EPISODE_COLUMNS):
        raise ValueError(f"{path}: header must start with step,return,length")
    width = len(header) if labels else 3
    try:
        table = np.array(rows, dtype=np.float64).reshape(-1, width)
    except ValueError as exc:
        raise ValueError(f"{path}: not numbers ({exc})") from None
    bad = np.flatnonzero(~np.isfinite(table[:, :3]).all(axis=1))
    if len(bad):
        raise ValueError(f"{path}, row {int(bad[0]) + 2}: step, return and length must be "
                         f"finite numbers, got {rows[int(bad[0])][:3]}")
    steps, returns, lengths = table[:, 0], table[:, 1], table[:, 2]
    problems = [
        ((steps < 0) | (steps > MAX_STEPS) | (steps != np.rint(steps)),
         "step must be a non-negative whole number"),
        (np.concatenate([[False], np.diff(steps) < 0]), "step must not decrease"),
        ((lengths < 0) | (lengths > MAX_STEPS) | (lengths != np.rint(lengths)),
         "length must be a whole number of steps within the run"),
        (np.abs(returns) > MAX_RETURN, f"return must lie within ±{MAX_RETURN:.0e}"),
    ]
    for wrong, message in problems:
        if wrong.any():
            row = int(np.flatnonzero(wrong)[0])
            raise ValueError(f"{path}, row {row + 2}: {message}, got {rows[row][:3]}")
    return EpisodeLog(path, steps.astype(np.int64), returns.copy(), lengths.astype(np.int64),
                      tuple(header[3:]) if labels else (),
                      table[:, 3:].astype(np.int64) if labels else None)


@dataclass(frozen=True)
class ClusterLog:
    """``clusters.csv``: per logged step, each cluster's size, priority mass, probability of
    being drawn, and the batches drawn from it so far (one row per cluster and step)."""

    path: Path
    steps: np.ndarray  # (R,) int64
    clusters: np.ndarray  # (R,) str
    sizes: np.ndarray  # (R,) int64
    priority_mass: np.ndarray  # (R,) float64
    p_cluster: np.ndarray  # (R,) float64
    samples: np.ndarray  # (R,) int64


def read_clusters(run_dir: str | Path) -> ClusterLog | None:
    """A run's ``clusters.csv`` (None when the folder has none); a header without the
    columns this version writes is a ``ValueError`` naming the file."""
    path = Path(run_dir) / CLUSTERS
    if not path.is_file():
        return None
    header, rows = folder_io.read_csv_rows(path)
    needed = ("step", "cluster", "size", "samples")  # the columns every version wrote
    if any(c not in header for c in needed):
        raise ValueError(f"{path}: header must hold {list(needed)}")
    text = np.array(rows, dtype=str).reshape(-1, len(header))

    def column(name: str, dtype: type) -> np.ndarray:
        if name not in header:
            return np.full(len(text), np.nan)
        return text[:, header.index(name)].astype(dtype)

    return ClusterLog(path, column("step", np.int64), text[:, header.index("cluster")],
                      column("size", np.float64).astype(np.int64),
                      column("priority_mass", np.float64), column("p_cluster", np.float64),
                      column("samples", np.float64).astype(np.int64))


@dataclass(frozen=True)
class MetricLog:
    """``metrics.csv`` by column (``METRIC_COLUMNS``): ``step``, ``gradient_steps`` and
    ``clusters`` as integers, the others as floats, NaN where a row has no value (the
    learner's before the first gradient step, the episodes' where none ended since)."""

    path: Path
    columns: dict[str, np.ndarray]

    def __getitem__(self, name: str) -> np.ndarray:
        return self.columns[name]


def read_metrics(run_dir: str | Path) -> MetricLog:
    """A run's ``metrics.csv``."""
    path = Path(run_dir) / METRICS
    header, rows = folder_io.read_csv_rows(path)
    columns: dict[str, np.ndarray] = {}
    for i, name in enumerate(header):
        values = [row[i] for row in rows]
        if name in _METRIC_INTS:
            columns[name] = np.array(values, dtype=np.int64)
        else:
            columns[name] = np.array([v if v else "nan" for v in values], dtype=np.float64)
    return MetricLog(path, columns)


def last_episode_step(run_dir: str | Path) -> int:
    """The step of the last row of a run's ``episodes.csv`` (0 when it has none or cannot be
    read): how far a running run is, read from the end of the file without reading it all."""
    path = Path(run_dir) / EPISODES
    try:
        with open(folder_io.open_no_follow(path, os.O_RDONLY | os.O_NONBLOCK), "rb") as f:
            f.seek(0, os.SEEK_END)
            f.seek(max(0, f.tell() - 4096))
            lines = f.read().splitlines()
    except OSError:
        return 0
    for line in reversed(lines):
        head = line.split(b",", 1)[0]
        if head.isdigit():
            return int(head)
    return 0


# -- finding run and summary folders, and a summary's files ----------------------------------


def is_run_dir(path: str | Path) -> bool:
    """Whether ``path`` holds a run (a config and an episodes file)."""
    return (Path(path) / CONFIG).is_file() and (Path(path) / EPISODES).is_file()


def is_summary_dir(path: str | Path) -> bool:
    """Whether ``path`` holds a run summary (a config, a regions file and a curve file)."""
    return all((Path(path) / name).is_file() for name in (CONFIG, REGIONS, CURVE))


def find_runs(root: str | Path) -> list[Path]:
    """Every run folder at or below ``root``, sorted."""
    return _find(root, is_run_dir)


def find_results(root: str | Path) -> list[Path]:
    """Every run folder and summary folder at or below ``root``, sorted."""
    return _find(root, lambda p: is_run_dir(p) or is_summary_dir(p))


def _find(root: str | Path, kind: Any) -> list[Path]:
    root = Path(root)
    if not root.exists():
        raise FileNotFoundError(f"no such folder: {root}")
    if kind(root):
        return [root]
    return sorted(p.parent for p in root.rglob(CONFIG) if kind(p.parent))




def read_config_mapping(folder: str | Path) -> tuple[Path, dict[str, Any]]:
    """A run or summary folder's ``config.yaml`` as it is written (a mapping of fields, read
    with bounds and no aliases; an earlier version's spelling kept), and its path."""
    path = Path(folder) / CONFIG
    config = folder_io.load_yaml(folder_io.read_text(
        path, folder_io.CONFIG_LIMIT, "a run's config.yaml holds"), path) or {}
    if not isinstance(config, dict):
        raise ValueError(f"{path}: expected a mapping of fields, got {type(config).__name__}")
    return path, config


def table_path(folder: str | Path, table: str) -> Path:
    """Where a run or summary folder keeps ``table`` (a key of :data:`TABLES`)."""
    return Path(folder) / TABLES[table]


def has_table(folder: str | Path, table: str) -> bool:
    """Whether the folder holds ``table`` (a key of :data:`TABLES`)."""
    return table_path(folder, table).is_file()


def read_table(folder: str | Path, table: str) -> tuple[Path, list[str], list[list[str]]]:
    """``table`` of a run or summary folder as text: its path, header and non-empty rows
    (:func:`xaer.folder_io.read_csv_rows`)."""
    path = table_path(folder, table)
    header, rows = folder_io.read_csv_rows(path)
    return path, header, rows


def write_summary(run_dir: str | Path, target: str | Path,
                  tables: Mapping[str, str | None]) -> None:
    """Make ``target`` the summary folder of the run in ``run_dir``: its config and status
    copied, and each of ``tables`` (keys of :data:`SUMMARY_TABLES`, CSV text) written; a
    table given as None is removed where an earlier summary left one."""
    unknown = sorted(set(tables) - set(SUMMARY_TABLES))
    if unknown:
        raise ValueError(f"not tables of a summary: {unknown}")
    run_dir, target = Path(run_dir), Path(target)
    target.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(run_dir / CONFIG, target / CONFIG)
    if (run_dir / STATUS).is_file():
        shutil.copyfile(run_dir / STATUS, target / STATUS)
    for table, text in tables.items():
        path = table_path(target, table)
        if text is not None:
            path.write_text(text)
        elif path.is_file():
            path.unlink()


def atomic_write(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` through a temporary file and a rename (a reader never sees
    half a file); a failed write (a full disk) removes the temporary file and names it."""
    tmp = path.with_name(path.name + ".tmp")
    write_durably(tmp, [data])
    os.replace(tmp, path)


def write_durably(path: Path, chunks: Sequence[bytes], folder: int | None = None) -> None:
    """Write ``chunks`` to the new file ``path`` (opened by its name in the directory open
    at ``folder`` where given), flushed and synced; on failure remove it and raise the
    ``OSError`` naming ``path``."""
    where = Path(path.name) if folder is not None else path
    fd = _open_no_follow(where, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, dir_fd=folder)
    try:
        with os.fdopen(fd, "wb") as f:
            for chunk in chunks:
                f.write(chunk)
            f.flush()
            os.fsync(f.fileno())
    except OSError as exc:
        with contextlib.suppress(OSError):
            os.unlink(where, dir_fd=folder)
        raise write_error(exc, path) from None


def write_error(exc: OSError, path: Path) -> OSError:
    """``exc`` (a full disk, a file too large) as an ``OSError`` that names ``path`` and says
    what stays."""
    return OSError(exc.errno, f"{exc.strerror or exc} writing {path} (the run's last "
                   "checkpoint is intact; free space, then resume)")


@contextlib.contextmanager
def checkpoint_folder(run_dir: str | Path, create: bool = False) -> Iterator[int]:
    """A descriptor of the run's ``checkpoints/`` folder, opened without following a link
    (:mod:`xaer.training.checkpoints` opens, renames and removes its files relative to it)."""
    fd = folder_io.open_dir(Path(run_dir) / CHECKPOINTS, create=create)
    try:
        yield fd
    finally:
        os.close(fd)


def remove_temporaries(run_dir: str | Path) -> None:
    """Remove the temporary files a write that failed or was killed left in a run folder
    (``status.json.tmp``, ``config.yaml.tmp``, ``checkpoints/latest.pt.tmp``), so that they
    take no space from the next attempt; called when a run starts, under its lock."""
    run_dir = Path(run_dir)
    for name in (STATUS + ".tmp", CONFIG + ".tmp"):
        if folder_io.is_file(run_dir / name):
            os.unlink(run_dir / name)
    if folder_io.lexists(run_dir / CHECKPOINTS):
        with checkpoint_folder(run_dir) as folder:
            if folder_io.is_file(LATEST + ".tmp", folder):
                os.unlink(LATEST + ".tmp", dir_fd=folder)
