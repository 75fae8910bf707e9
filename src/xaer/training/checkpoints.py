"""A run's checkpoints: their format, the writer the training loop calls, and how one is read
back into a freshly built run (agent, buffer, vector env, global RNGs, loop state).

A checkpoint is ``checkpoints/latest.pt`` of the run folder (:mod:`xaer.training.runs` owns
the layout; the one before the latest stays as ``previous.pt``): a header line carrying the
SHA-256 of the rest, then a ``torch.save`` archive of tensors, NumPy arrays and plain values
only, so that reading someone else's run folder cannot run code. It holds the run's config
record, the loop's state, the agent's, the buffer's, the vector env's
(:mod:`xaer.training.env_state`), the global RNGs' and the log files' lengths and digests.
"""

from __future__ import annotations

import hashlib
import importlib
import io
import logging
import os
import pickle
import random
import zipfile
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from xaer import folder_io
from xaer.training import runs
from xaer.training.config import RESUME_SETTINGS, ConfigError, TrainConfig
from xaer.training.env_state import EnvStateError, env_state, load_env_state
from xaer.training.loop import LoopState

if TYPE_CHECKING:  # xaer.agents imports torch and xaer.replay numba: only once a run starts
    import gymnasium as gym

    from xaer.agents.protocol import AgentProtocol
    from xaer.replay.protocol import ReplayBufferProtocol
    from xaer.training.run_logs import RunLogs

_log = logging.getLogger("xaer.train")

CheckpointError = runs.CheckpointError  # the run folder's error for an unusable resume state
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


class DamagedCheckpointError(CheckpointError):
    """A checkpoint that fails its checksum, or cannot be read at all: damage, not intent,
    so resume may fall back to the checkpoint before it."""


def checkpoint_path(run_dir: str | Path) -> Path:
    """Where the latest checkpoint of a run lives."""
    return Path(run_dir) / runs.CHECKPOINTS / runs.LATEST


def has_checkpoint(run_dir: str | Path) -> bool:
    """Whether ``run_dir`` holds a checkpoint to resume from (the latest, or the one
    before it); a ``checkpoints/`` that is a link is a :class:`LinkError`."""
    if not folder_io.lexists(Path(run_dir) / runs.CHECKPOINTS):
        return False
    with runs.checkpoint_folder(run_dir) as folder:
        return folder_io.is_file(runs.LATEST, folder) or folder_io.is_file(runs.PREVIOUS, folder)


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
    tmp = runs.LATEST + ".tmp"
    with runs.checkpoint_folder(run_dir, create=True) as folder:
        runs.write_durably(path.with_name(tmp), [header, data], folder)
        if folder_io.is_file(runs.LATEST, folder):
            os.replace(runs.LATEST, runs.PREVIOUS, src_dir_fd=folder, dst_dir_fd=folder)
        os.replace(tmp, runs.LATEST, src_dir_fd=folder, dst_dir_fd=folder)
    return path


def config_differences(saved: Any, config: TrainConfig) -> list[str]:
    """``field: checkpoint's → config's`` for each field where a checkpoint's config differs
    from ``config`` (a dict field's keys one by one), both read as a config and a record (so
    a value spelled by an earlier version, as replay ``none`` for ``per``, is the same value,
    and an option added since takes its earlier value, :func:`xaer.training.compat.recorded`);
    the settings a resume may change (``RESUME_SETTINGS``) aside. Empty when they are the
    same run."""
    try:
        before = TrainConfig.from_dict(saved, record=True).to_dict()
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
    previous = path.with_name(runs.PREVIOUS)
    if not has_checkpoint(run_dir):
        raise CheckpointError(f"no checkpoint at {path}; nothing to resume")
    with runs.checkpoint_folder(run_dir) as folder:
        try:
            return _load_checkpoint_file(folder, path, run_dir, config)
        except DamagedCheckpointError as exc:
            if not folder_io.is_file(runs.PREVIOUS, folder):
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
            f"{Path(run_dir) / runs.CONFIG} ({'; '.join(differences)}); refusing to mix them")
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


# -- writing and restoring a run's checkpoints ---------------------------------------------


class Checkpoints:
    """Writes a run's checkpoints and its status.json, for the training loop (which calls
    :meth:`save` with its state); :func:`load_checkpoint` and :func:`restore_checkpoint` read
    one back.

    ``record``: what the run folder records of the run (:func:`xaer.training.runs.record_start`),
    repeated in every checkpoint. A vector env whose state is not plain data (see
    ``xaer.training.env_state``) is checkpointed without it, with one warning: a resumed run
    resets it.
    """

    def __init__(self, run_dir: Path, record: runs.RunRecord, agent: AgentProtocol,
                 buffer: ReplayBufferProtocol, envs: gym.vector.VectorEnv,
                 logs: RunLogs) -> None:
        self.run_dir, self.record = run_dir, record
        self.agent, self.buffer, self.envs, self.logs = agent, buffer, envs, logs
        self._total_steps = int(record.config["total_steps"])
        self._warned = False

    def save(self, state: LoopState) -> None:
        """Write the latest checkpoint of the run at ``state``, then status.json."""
        save_checkpoint(self.run_dir, {
            "config": self.record.config, "loop": state.state_dict(), "rng": rng_state(),
            "agent": self.agent.state_dict(), "buffer": self.buffer.state_dict(),
            "envs": self._env_state(), "logs": self.logs.flush(),
            "log_prefixes": self.logs.prefixes(),
        })
        runs.write_status(self.run_dir, state.steps_done, self._total_steps,
                          complete=state.steps_done >= self._total_steps,
                          provenance=self.record.provenance)

    def _env_state(self) -> dict[str, Any] | None:
        try:
            return env_state(self.envs)
        except EnvStateError as exc:
            if not self._warned:
                _log.warning("the vector env of %s cannot be checkpointed as arrays (%s): its "
                             "checkpoints hold no env state, so a resumed run resets the envs "
                             "and starts new episodes", self.run_dir, exc)
                self._warned = True
            return None


def restore_checkpoint(checkpoint: dict[str, Any], run_dir: Path, config: TrainConfig,
                       agent: AgentProtocol, buffer: ReplayBufferProtocol,
                       envs: gym.vector.VectorEnv) -> tuple[LoopState, dict[str, int]]:
    """Load a checkpoint into a freshly built agent, buffer and vector env; the loop's state
    and the log files' lengths. Envs checkpointed without their state are reset."""
    try:
        agent.load_state_dict(checkpoint["agent"])
        buffer.load_state_dict(checkpoint["buffer"])
        state = LoopState.from_state_dict(checkpoint["loop"])
        state.check(config, envs)
        offsets = dict(checkpoint["logs"])
        if checkpoint["envs"] is None:
            _log.warning("the checkpoint of %s holds no env state (its vector env is not "
                         "arrays): the envs are reset and start new episodes", run_dir)
            obs, _ = envs.reset(seed=config.seed + state.steps_done)
            state.start_new_episodes(obs)
        else:
            load_env_state(envs, checkpoint["envs"])
        set_rng_state(checkpoint["rng"])
    except (KeyError, TypeError, ValueError, RuntimeError) as exc:
        raise CheckpointError(f"checkpoint of {run_dir} does not fit this run: "
                              f"{type(exc).__name__}: {exc}") from None
    return state, offsets


def rng_state() -> dict[str, Any]:
    """The global RNGs of Python, NumPy and torch (libraries may draw from them)."""
    import torch

    return {"python": random.getstate(), "numpy": np.random.get_state(),  # noqa: NPY002
            "torch": torch.get_rng_state()}


def set_rng_state(state: dict[str, Any]) -> None:
    """Put the global RNGs back as :func:`rng_state` found them."""
    import torch

    random.setstate(state["python"])
    np.random.set_state(state["numpy"])  # noqa: NPY002
    torch.set_rng_state(state["torch"])
