"""The run folder: its layout, its writers and readers, and checkpoints.

A run folder holds (see docs/training.md, "Run folder")::

    config.yaml         the full resolved TrainConfig
    episodes.csv        step,return,length,<one column per explanation label>
    clusters.csv        step,cluster,size,priority_mass,p_cluster,samples
    metrics.csv         step,gradient_steps,loss,q_mean,td_error_mean,td_error_max,...
    status.json         {"steps_done": int, "total_steps": int, "complete": bool}
    checkpoints/latest.pt
    tb/                 TensorBoard scalars (when tensorboard is installed)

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
import importlib
import io
import json
import logging
import os
import pickle
import shutil
import zipfile
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from xaer import folder_io
from xaer.training.config import RESUME_SETTINGS, ConfigError, TrainConfig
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
CHECKPOINT_FORMAT = "xaer-checkpoint"
# 3: version 2 behind a header line carrying the SHA-256 of the rest of the file; 2: only
# tensors, arrays and plain values (read with torch's weights_only), env state as arrays (still
# read, without a checksum to verify); 1 pickled the vector env (refused).
CHECKPOINT_VERSION = 3
READABLE_VERSIONS = (2, 3)
HEADER = b"XAER-CHECKPOINT 3 sha256="
# Reading a checkpoint holds the file, its archive and the tensors and arrays built from it:
# a checkpoint is refused unread when this many times its size exceeds the memory left.
LOAD_EXPANSION = 3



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
             STATUS + ".tmp", "evaluation.csv")


def check_no_links(run_dir: str | Path) -> None:
    """Refuse (:class:`LinkError`) a run folder holding a symbolic link in place of any of
    its files or folders (``checkpoints/`` and ``tb/`` and everything in them included)."""
    folder_io.check_no_links(run_dir, RUN_FILES, trees=(CHECKPOINTS, TENSORBOARD))


class CheckpointError(RuntimeError):
    """A checkpoint that is missing, unreadable, corrupt or belongs to another run."""


class DamagedCheckpointError(CheckpointError):
    """A checkpoint that fails its checksum, or cannot be read at all: damage, not intent,
    so resume may fall back to the checkpoint before it."""


# -- config and status -----------------------------------------------------------------------


def write_config(run_dir: str | Path, config: TrainConfig) -> None:
    """Write the run's resolved config to ``config.yaml`` (atomically, never through a link)."""
    _write_config_record(run_dir, config.to_dict())


def _write_config_record(run_dir: str | Path, record: Mapping[str, Any]) -> None:
    import yaml

    _atomic_write_bytes(Path(run_dir) / CONFIG, yaml.safe_dump(dict(record), sort_keys=False
                                                               ).encode())


def read_config(run_dir: str | Path) -> TrainConfig:
    """The :class:`TrainConfig` stored in a run folder, read as its record (:func:`recorded`)."""
    path = Path(run_dir) / CONFIG
    if not folder_io.lexists(path):
        raise ConfigError(f"{run_dir} is not a run folder: {CONFIG} is missing")
    try:
        text = folder_io.read_text(path, folder_io.CONFIG_LIMIT, "a run's config.yaml holds")
    except folder_io.FolderError as exc:
        raise ConfigError(str(exc)) from None
    return recorded(TrainConfig.from_yaml_text(text, path))


def recorded(config: TrainConfig) -> TrainConfig:
    """``config`` as it means when a run folder records it (``config.yaml``, a checkpoint's
    copy). A record is resolved (:meth:`TrainConfig.resolved`), so it holds every
    hyperparameter of its agent: one it lacks was added after the run was written. Where the
    agent's ``earlier_defaults`` (``xaer.agents.EARLIER_DEFAULTS``) name it, its default is not
    what the run did and the record takes the value that is (TD3's ``target_update``:
    ``"delayed"``), so the run resumes exactly as before, and ``train(read_config(run_dir))``
    repeats it; other options' defaults do that themselves. A config that is no record (a
    YAML file given to ``xaer train --config``, the command line, a grid's cells) is not read
    so: a new run takes today's defaults."""
    from xaer.agents import EARLIER_DEFAULTS

    earlier = EARLIER_DEFAULTS.get(config.algo or "", {})
    missing = {name: value for name, value in earlier.items() if name not in config.agent}
    if not missing:
        return config
    return dataclasses.replace(config, agent={**config.agent, **missing})


def write_status(run_dir: str | Path, steps_done: int, total_steps: int, complete: bool,
                 provenance: list[dict[str, Any]] | None = None) -> None:
    """Write ``status.json`` atomically (a reader never sees half a file), with the run's
    provenance entries (``xaer.training.provenance``) where given."""
    data: dict[str, Any] = {"steps_done": int(steps_done), "total_steps": int(total_steps),
                            "complete": bool(complete)}
    if provenance is not None:
        data["provenance"] = provenance
    _atomic_write_bytes(Path(run_dir) / STATUS, json.dumps(data).encode())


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
    history = read_status(run_dir).get("provenance") or []
    now: dict[str, Any] = {"from_step": int(steps_done),
                           **provenance(config.agent.get("precision", "fp32"), config.device)}
    if settings:
        now["settings"] = {name: list(values) for name, values in settings.items()}
    if history:
        now["changed"] = differs(history[-1], now)
    history = [*history, now]
    write_status(run_dir, steps_done, config.total_steps, complete=False, provenance=history)
    return RunRecord(record, history)


def read_status(run_dir: str | Path, total_steps: int | None = None) -> dict[str, Any]:
    """``status.json`` of a run folder, read by schema (:func:`xaer.folder_io.check_status`:
    types checked, ``complete`` exactly when ``steps_done`` reached ``total_steps``, which
    must be the config's where given); a folder without one has done nothing yet."""
    path = Path(run_dir) / STATUS
    if not folder_io.lexists(path):
        return {"steps_done": 0, "total_steps": None, "complete": False}
    try:
        status = folder_io.load_json(folder_io.read_text(
            path, folder_io.STATUS_LIMIT, "a run's status.json holds"), path)
        return folder_io.check_status(status, path, total_steps)
    except folder_io.FolderError as exc:
        raise CheckpointError(str(exc)) from None


def is_complete(run_dir: str | Path) -> bool:
    """Whether the run in ``run_dir`` has finished its step budget."""
    return bool(read_status(run_dir)["complete"])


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


def read_episodes(run_dir: str | Path) -> dict[str, np.ndarray]:
    """``episodes.csv`` as columns: ``step``, ``return``, ``length`` and each label's counts."""
    return _read_csv(Path(run_dir) / EPISODES, floats=("return",))


def read_clusters(run_dir: str | Path) -> dict[str, np.ndarray]:
    """``clusters.csv`` as columns (``cluster`` as strings)."""
    return _read_csv(Path(run_dir) / CLUSTERS, floats=("priority_mass", "p_cluster"),
                     strings=("cluster",))


def read_metrics(run_dir: str | Path) -> dict[str, np.ndarray]:
    """``metrics.csv`` as columns (``step``, ``gradient_steps``, ``clusters`` as integers, the
    others as floats with NaN for empty fields)."""
    header, rows = folder_io.read_csv_rows(Path(run_dir) / METRICS)
    columns: dict[str, np.ndarray] = {}
    for i, name in enumerate(header):
        values = [row[i] for row in rows]
        if name in _METRIC_INTS:
            columns[name] = np.array(values, dtype=np.int64)
        else:
            columns[name] = np.array([v if v else "nan" for v in values], dtype=np.float64)
    return columns


def _read_csv(path: Path, floats: Sequence[str] = (), strings: Sequence[str] = ()
              ) -> dict[str, np.ndarray]:
    header, rows = folder_io.read_csv_rows(path)
    columns: dict[str, np.ndarray] = {}
    for i, name in enumerate(header):
        values = [row[i] for row in rows]
        if name in strings:
            columns[name] = np.array(values, dtype=str)
        elif name in floats:
            columns[name] = np.array(values, dtype=np.float64)
        else:
            columns[name] = np.array(values, dtype=np.int64)
    return columns


# -- checkpoints -----------------------------------------------------------------------------


def checkpoint_path(run_dir: str | Path) -> Path:
    """Where the latest checkpoint of a run lives."""
    return Path(run_dir) / CHECKPOINTS / LATEST


@contextlib.contextmanager
def _checkpoint_dir(run_dir: str | Path, create: bool = False) -> Iterator[int]:
    """A descriptor of the run's ``checkpoints/`` folder, opened without following a link
    (checkpoint files are opened, renamed and removed relative to it)."""
    fd = folder_io.open_dir(Path(run_dir) / CHECKPOINTS, create=create)
    try:
        yield fd
    finally:
        os.close(fd)


def has_checkpoint(run_dir: str | Path) -> bool:
    """Whether ``run_dir`` holds a checkpoint to resume from (the latest, or the one
    before it); a ``checkpoints/`` that is a link is a :class:`LinkError`."""
    if not folder_io.lexists(Path(run_dir) / CHECKPOINTS):
        return False
    with _checkpoint_dir(run_dir) as folder:
        return folder_io.is_file(LATEST, folder) or folder_io.is_file(PREVIOUS, folder)


def save_checkpoint(run_dir: str | Path, state: Mapping[str, Any]) -> Path:
    """Write ``state`` as the run's latest checkpoint, atomically (old one kept until done).

    ``state`` may hold only what :func:`load_checkpoint` reads back without running code:
    tensors, NumPy arrays and scalars, and containers of plain Python values; anything else
    is a :class:`CheckpointError` here, before a file is written.
    """
    import torch

    path = checkpoint_path(run_dir)
    payload = {"format": CHECKPOINT_FORMAT, "version": CHECKPOINT_VERSION, **state}
    buffer = io.BytesIO()
    torch.save(payload, buffer)
    data = buffer.getvalue()
    try:
        _safe_load(io.BytesIO(data))
    except Exception as exc:  # the unpickler names the type it refused
        raise CheckpointError(
            f"cannot checkpoint {run_dir}: the state holds something other than tensors, "
            f"arrays and plain values ({exc}); agents, buffers and envs must return those "
            "from state_dict()") from None
    header = HEADER + hashlib.sha256(data).hexdigest().encode() + b"\n"
    tmp = LATEST + ".tmp"
    with _checkpoint_dir(run_dir, create=True) as folder:
        _write_durably(path.with_name(tmp), [header, data], folder)
        if folder_io.is_file(LATEST, folder):
            os.replace(LATEST, PREVIOUS, src_dir_fd=folder, dst_dir_fd=folder)
        os.replace(tmp, LATEST, src_dir_fd=folder, dst_dir_fd=folder)
    return path


def config_differences(saved: Any, config: TrainConfig) -> list[str]:
    """``field: checkpoint's → config's`` for each field where a checkpoint's config differs
    from ``config`` (a dict field's keys one by one), both read as a config and a record (so
    a value spelled by an earlier version, as replay ``none`` for ``per``, is the same value,
    and an option added since takes its earlier value, :func:`recorded`); the settings a
    resume may change (``RESUME_SETTINGS``) aside. Empty when they are the same run."""
    try:
        before = recorded(TrainConfig.from_dict(saved)).to_dict()
    except (ConfigError, TypeError) as exc:
        return [f"its config cannot be read ({str(exc)[:200]})"]
    after = config.to_dict()
    out = []
    for key in after:
        old, new = before.get(key), after[key]
        if key in RESUME_SETTINGS or old == new:
            continue
        if isinstance(old, dict) and isinstance(new, dict):
            out += [f"{key}.{k}: {old.get(k)!r:.60} → {new.get(k)!r:.60}"
                    for k in sorted(set(old) | set(new)) if old.get(k) != new.get(k)]
        else:
            out.append(f"{key}: {old!r:.60} → {new!r:.60}")
    return out


def load_checkpoint(run_dir: str | Path, config: TrainConfig | None = None) -> dict[str, Any]:
    """Read the run's latest checkpoint; raise :class:`CheckpointError` if it is unusable.

    The file's SHA-256 is checked against the one its header records (a checkpoint changed
    or damaged after it was written is refused), then it is read with torch's
    ``weights_only`` unpickler, NumPy's array and scalar reconstructors allowed besides:
    tensors, arrays and plain values only, so that opening someone else's run folder cannot
    run code. With ``config``, the checkpoint must have been written by a run of that same
    config. If the latest checkpoint fails, the one before it (``previous.pt``) is used when
    it passes, with a warning.
    """
    path = checkpoint_path(run_dir)
    previous = path.with_name(PREVIOUS)
    if not has_checkpoint(run_dir):
        raise CheckpointError(f"no checkpoint at {path}; nothing to resume")
    with _checkpoint_dir(run_dir) as folder:
        try:
            return _load_checkpoint_file(folder, path, run_dir, config)
        except DamagedCheckpointError as exc:
            if not folder_io.is_file(PREVIOUS, folder):
                raise
            try:
                payload = _load_checkpoint_file(folder, previous, run_dir, config)
            except CheckpointError:
                raise exc from None
            _log.warning("%s; resuming from the checkpoint before it, %s", exc, previous)
            return payload


def _load_checkpoint_file(folder: int, path: Path, run_dir: str | Path,
                          config: TrainConfig | None) -> dict[str, Any]:
    """One checkpoint file of the ``checkpoints/`` folder open at ``folder``, its checksum
    verified (version 3), read as tensors and arrays."""
    if folder_io.lexists(path.name, folder) and not folder_io.is_file(path.name, folder):
        if os.path.islink(path):
            raise folder_io.link_error(path)
        raise CheckpointError(f"{path} is not a regular file")
    if not folder_io.is_file(path.name, folder):
        raise DamagedCheckpointError(f"no checkpoint at {path}")
    try:
        raw = folder_io.read_bytes(path.name, folder_io.available_memory() // LOAD_EXPANSION,
                                   f"1/{LOAD_EXPANSION} of the memory this machine has left "
                                   "(reading a checkpoint takes about that many times its "
                                   "size)", dir_fd=folder)
    except folder_io.FolderError as exc:
        raise CheckpointError(f"checkpoint {exc}") from None
    if not raw:
        raise DamagedCheckpointError(f"checkpoint {path} is empty (0 bytes)")
    checked = raw.startswith(HEADER)
    if checked:
        line, _, data = raw.partition(b"\n")
        expected = line[len(HEADER):].decode(errors="replace")
        if hashlib.sha256(data).hexdigest() != expected:
            raise DamagedCheckpointError(f"checkpoint {path} fails its SHA-256 check: the "
                                         "file was changed or damaged after it was written")
    else:
        data = raw
    del raw
    _check_archive(data, path)
    try:
        payload = _safe_load(io.BytesIO(data))
    except pickle.UnpicklingError as exc:
        if "Unsupported global" in str(exc):  # a real pickle naming code to run
            raise CheckpointError(
                f"{path} holds objects beyond tensors, arrays and plain values; it is not "
                "loaded, since reading it could run code (a checkpoint of an older xaer, or "
                f"not an xaer checkpoint): {exc}") from None
        raise DamagedCheckpointError(f"checkpoint {path} is corrupt or unreadable: "
                                     f"{exc or type(exc).__name__}") from None
    except Exception as exc:  # a truncated or overwritten file raises many kinds of errors
        raise DamagedCheckpointError(f"checkpoint {path} is corrupt or unreadable: "
                                     f"{exc or type(exc).__name__}") from None
    del data
    try:
        folder_io.check_tree(payload, path)
    except folder_io.FolderError as exc:
        raise CheckpointError(f"checkpoint {exc}") from None
    if not isinstance(payload, dict) or payload.get("format") != CHECKPOINT_FORMAT:
        raise CheckpointError(f"{path} is not an xaer checkpoint")
    version = payload.get("version")
    if version not in READABLE_VERSIONS or (version == CHECKPOINT_VERSION) != checked:
        raise CheckpointError(
            f"{path} has checkpoint version {version!r}"
            f"{'' if checked else ' without a checksum header'}; this xaer reads versions "
            f"{', '.join(map(str, READABLE_VERSIONS))} (3 with its SHA-256 header)"
        )
    differences = [] if config is None else config_differences(payload.get("config"), config)
    if differences:
        raise CheckpointError(
            f"checkpoint {path} was written by a run with another config than "
            f"{Path(run_dir) / CONFIG} ({'; '.join(differences)}); refusing to mix them")
    return payload


def _check_archive(data: bytes, path: Path) -> None:
    """Refuse, before torch reads it, a checkpoint archive whose entries could inflate past
    the file: ``torch.save`` stores every entry uncompressed, so a compressed entry (a
    storage record deflated from gigabytes) or entries larger in all than the file are not
    its work."""
    try:
        with zipfile.ZipFile(io.BytesIO(data)) as archive:
            entries = archive.infolist()
    except (zipfile.BadZipFile, OSError, ValueError, EOFError) as exc:
        raise DamagedCheckpointError(f"checkpoint {path} is corrupt or unreadable: not a "
                                     f"torch archive ({exc})") from None
    for entry in entries:
        if entry.compress_type != zipfile.ZIP_STORED or entry.compress_size != entry.file_size:
            raise CheckpointError(f"checkpoint {path} holds a compressed entry "
                                  f"{entry.filename!r:.80} (inflating to {entry.file_size:,} "
                                  "bytes), which torch.save never writes; refused unread")
    if sum(entry.file_size for entry in entries) > len(data):
        raise CheckpointError(f"checkpoint {path} declares entries larger than the file; "
                              "refused unread")


def _safe_load(source: Any) -> Any:
    """``torch.load`` of tensors, NumPy arrays and scalars, and plain Python values only."""
    import torch

    with torch.serialization.safe_globals(_numpy_globals()):
        return torch.load(source, map_location="cpu", weights_only=True)


def _numpy_globals() -> list[Any]:
    """What pickles of NumPy arrays, dtypes and scalars name: their reconstructors, which
    build arrays of plain numbers from bytes (an object array's items need other globals,
    which stay refused), and ``bytes``, which pickle calls for an empty array's data."""
    # numpy._core.multiarray from NumPy 2 on; numpy.core.multiarray in NumPy 1.26, where
    # numpy._core (once another library imports it) is only a shim
    multiarray = importlib.import_module(
        "numpy._core.multiarray" if np.lib.NumpyVersion(np.__version__) >= "2.0.0"
        else "numpy.core.multiarray")
    dtypes = [type(np.dtype(code)) for code in "?bBhHiIlLqQefdgFDGSU"]
    return [multiarray._reconstruct, multiarray.scalar, np.ndarray, np.dtype, *dtypes, bytes]


def _atomic_write_bytes(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` through a temporary file and a rename (a reader never sees
    half a file); a failed write (a full disk) removes the temporary file and names it."""
    tmp = path.with_name(path.name + ".tmp")
    _write_durably(tmp, [data])
    os.replace(tmp, path)


def _write_durably(path: Path, chunks: Sequence[bytes], folder: int | None = None) -> None:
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


def remove_temporaries(run_dir: str | Path) -> None:
    """Remove the temporary files a write that failed or was killed left in a run folder
    (``status.json.tmp``, ``config.yaml.tmp``, ``checkpoints/latest.pt.tmp``), so that they
    take no space from the next attempt; called when a run starts, under its lock."""
    run_dir = Path(run_dir)
    for name in (STATUS + ".tmp", CONFIG + ".tmp"):
        if folder_io.is_file(run_dir / name):
            os.unlink(run_dir / name)
    if folder_io.lexists(run_dir / CHECKPOINTS):
        with _checkpoint_dir(run_dir) as folder:
            if folder_io.is_file(LATEST + ".tmp", folder):
                os.unlink(LATEST + ".tmp", dir_fd=folder)
