"""Storage shared by every buffer: preallocated contiguous arrays built from Gymnasium spaces,
input validation that rejects a bad batch before anything changes, and the batch type."""

from __future__ import annotations

import hashlib
import json
import math
import zipfile
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from xaer.replay._kernels import write_rows


@dataclass(frozen=True)
class ReplayBatch:
    """A sampled batch (leading dimension = batch size).

    ``weights`` are the importance-sampling weights (ones for uniform replay); ``indices``
    identify the sampled transitions for ``update_priorities``; ``clusters`` (XAER only) are
    cluster ids, named by ``buffer.cluster_names``."""

    obs: np.ndarray
    action: np.ndarray
    reward: np.ndarray
    next_obs: np.ndarray
    terminated: np.ndarray
    weights: np.ndarray
    indices: np.ndarray
    clusters: np.ndarray | None = None


def _space_layout(space: gym.Space, what: str) -> tuple[tuple[int, ...], np.dtype]:
    """Per-transition shape and dtype of a space's values."""
    if isinstance(space, gym.spaces.Discrete):
        return (), np.dtype(np.int64)
    if isinstance(space, gym.spaces.Box | gym.spaces.MultiBinary | gym.spaces.MultiDiscrete):
        return tuple(int(n) for n in space.shape), np.dtype(space.dtype)
    raise TypeError(
        f"{what} must be a Box, Discrete, MultiBinary or MultiDiscrete space, got "
        f"{type(space).__name__}; flatten Dict/Tuple spaces first "
        "(gymnasium.wrappers.FlattenObservation)"
    )


class BufferStateError(ValueError):
    """A saved buffer state (``load_state_dict``, ``load``) that does not fit this buffer or
    breaks its invariants; the message names the array or value and what is wrong. The
    buffer keeps the state it had."""


#: The largest priority a buffer stores: sums over a buffer of them stay finite.
MAX_PRIORITY = 1e100


def checked_priority_update(indices: Any, td_errors: Any, eps: float, alpha: float,
                            capacity: int, next_stamp: int) -> tuple[np.ndarray, np.ndarray]:
    """``indices`` (as int64) and ``td_errors`` (as float64) of an ``update_priorities`` call,
    after the checks every prioritised buffer makes: 1-D and matching, finite TD errors, no
    priority above MAX_PRIORITY, and indices as ``sample`` returns them (``stamp · capacity +
    slot``, non-negative, of a transition stored at some time: stamp below ``next_stamp``)."""
    td = np.asarray(td_errors)
    idx = np.asarray(indices)
    if td.ndim != 1 or td.dtype.kind not in "biuf":
        raise ValueError(f"td_errors must be a 1-D real array, got {td.dtype} {td.shape}")
    if idx.ndim != 1 or idx.dtype.kind not in "iu":
        raise ValueError(f"indices must be a 1-D integer array, got {idx.dtype} {idx.shape}")
    if idx.shape != td.shape:
        raise ValueError(f"indices has {idx.shape[0]} entries but td_errors has "
                         f"{td.shape[0]}")
    if not td.size:
        return idx.astype(np.int64, copy=False), td.astype(np.float64, copy=False)
    largest = float(np.max(np.abs(td)))
    if math.isfinite(largest) and (largest + eps) ** alpha > MAX_PRIORITY:
        at = int(np.argmax(np.abs(td)))
        raise ValueError(f"td_errors[{at}] = {td[at]:g} gives a priority above "
                         f"{MAX_PRIORITY:g} (sums over the buffer would overflow): "
                         "the learner has diverged")
    not_finite = ~np.isfinite(td)
    negative = idx < 0
    never_stored = idx // capacity >= next_stamp
    bad = not_finite | negative | never_stored
    if bad.any():
        at = int(np.argmax(bad))
        if not_finite[at]:
            raise ValueError(f"td_errors contains NaN or infinite values (first at {at})")
        if negative[at]:
            raise ValueError(f"indices must be non-negative (as returned by sample); "
                             f"got {idx[at]} at {at}")
        raise ValueError(f"index {idx[at]} at {at} refers to a transition never stored")
    return idx.astype(np.int64, copy=False), td.astype(np.float64, copy=False)


def checked_added_priorities(priorities: Any, b: int) -> np.ndarray:
    """The ``priorities`` given to ``add`` for ``b`` transitions as float64, after the checks
    every prioritised buffer makes (shape, finite, positive, at most MAX_PRIORITY)."""
    prio = np.asarray(priorities, dtype=np.float64)
    if prio.shape != (b,):
        raise ValueError(f"priorities must have shape ({b},), got {prio.shape}")
    if not np.all(np.isfinite(prio)) or np.any(prio <= 0):
        raise ValueError("priorities must be finite and positive")
    if b and prio.max() > MAX_PRIORITY:
        raise ValueError(f"priorities must be at most {MAX_PRIORITY:g}, got "
                         f"{prio.max():g} (sums over the buffer would overflow)")
    return prio


def checked_explanations(explanations: Any, b: int, labels: Sequence[str] | None,
                         scheme: str) -> np.ndarray | None:
    """The explanations a clustering buffer's ``add`` got for ``b`` transitions, checked: as
    uint64 bit masks where they were given so (by a buffer built with ``labels``), else None
    for a sequence of ``b`` label tuples, left to the buffer to read."""
    if explanations is None:
        raise ValueError(f"scheme {scheme!r} needs explanations: a sequence of {b} tuples of "
                         "label strings (or uint64 masks with labels=)")
    if isinstance(explanations, np.ndarray) and explanations.dtype.kind in "iu":
        if labels is None:
            raise ValueError("bit-mask explanations need the buffer built with labels=")
        if explanations.shape != (b,):
            raise ValueError(f"explanations masks must have shape ({b},), got "
                             f"{explanations.shape}")
        if explanations.dtype.kind == "i" and explanations.size and explanations.min() < 0:
            raise ValueError("explanation masks must be non-negative")
        return explanations.astype(np.uint64, copy=False)
    if isinstance(explanations, str | bytes) or not isinstance(explanations, Sequence):
        raise ValueError("explanations must be a sequence of tuples of label strings")
    if len(explanations) != b:
        raise ValueError(f"explanations has {len(explanations)} entries, expected {b}")
    return None


def checked_labels(labels: Any) -> tuple[str, ...] | None:
    """A clustering buffer's ``labels=`` (the task's labels, bit ``i`` of a mask naming
    ``labels[i]``) as a tuple, checked: distinct non-empty strings, at most 64; None stays
    None."""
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


def check_positive_int(value: Any, name: str) -> int:
    """``value`` as an int >= 1, or a clear error."""
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < 1:
        raise ValueError(f"{name} must be a positive integer, got {value!r}")
    return int(value)


class BaseBuffer:
    """Preallocated transition storage of ``capacity`` slots and the common ``add`` checks.

    Subclasses choose the slots of new transitions in their ``add`` and decide how to
    sample."""

    #: Whether ``add`` needs the transitions' explanations (labels) to place them; the loop
    #: passes them only then.
    needs_explanations: bool = False

    _STORED = ("obs", "action", "reward", "next_obs", "terminated")
    _SAVED = ("obs", "next_obs", "action", "reward", "terminated", "_stamp")

    # Every buffer's constructor starts (observation_space, action_space, capacity, ...), its
    # own options after: training.builders builds any buffer class as cls(spaces, capacity=...).
    def __init__(
        self,
        observation_space: gym.Space,
        action_space: gym.Space,
        capacity: int,
        seed: int | None = None,
    ) -> None:
        self.capacity = check_positive_int(capacity, "capacity")
        if self.capacity >= 2**31:
            raise ValueError(f"capacity must be below 2**31, got {capacity}")
        self.observation_space = observation_space
        self.action_space = action_space
        self._obs_shape, self._obs_dtype = _space_layout(observation_space, "observation_space")
        self._act_shape, self._act_dtype = _space_layout(action_space, "action_space")
        n = self.capacity
        self.obs = np.zeros((n, *self._obs_shape), dtype=self._obs_dtype)
        self.next_obs = np.zeros((n, *self._obs_shape), dtype=self._obs_dtype)
        self.action = np.zeros((n, *self._act_shape), dtype=self._act_dtype)
        self.reward = np.zeros(n, dtype=np.float32)
        self.terminated = np.zeros(n, dtype=np.bool_)
        for arr in (self.obs, self.next_obs, self.action, self.reward, self.terminated):
            arr.fill(0)  # touch every page now: memory is committed up front, no page
            # faults in the middle of training, and out-of-memory shows at construction
        # insertion number of the transition in each slot (-1: free); indices embed it
        self._stamp = np.full(n, -1, dtype=np.int64)
        self.rng = np.random.default_rng(seed)

    # ------------------------------------------------------------------ storage helpers
    def stored_nbytes(self) -> int:
        """Bytes of the transition arrays themselves (obs, action, reward, next_obs,
        terminated)."""
        return sum(getattr(self, k).nbytes for k in self._STORED)

    def nbytes(self) -> int:
        """Bytes of every array the buffer holds (storage plus bookkeeping)."""
        return sum(v.nbytes for v in self._arrays().values())

    def _check_array(self, value: Any, name: str, shape: tuple[int, ...], dtype: np.dtype,
                     batch: int | None) -> np.ndarray:
        """``value`` as a C-contiguous array of ``dtype`` with shape (B, *shape)."""
        arr = np.asarray(value)
        if arr.dtype != dtype and (arr.dtype.kind not in "biuf"
                                   or not np.can_cast(arr.dtype, dtype, "same_kind")):
            raise TypeError(f"{name} has dtype {arr.dtype}, which cannot be stored as {dtype}")
        if arr.shape[1:] != shape or arr.ndim != len(shape) + 1:
            want = ("B", *shape)
            raise ValueError(f"{name} must have shape {want} (a batch), got {arr.shape}")
        if batch is not None and arr.shape[0] != batch:
            raise ValueError(f"{name} has {arr.shape[0]} rows, expected {batch} (as obs)")
        return np.ascontiguousarray(arr, dtype=dtype)

    def _check_transitions(self, obs, action, reward, next_obs, terminated):
        """Validated arrays of one batch, or a clear error (nothing is stored yet)."""
        obs = self._check_array(obs, "obs", self._obs_shape, self._obs_dtype, None)
        b = obs.shape[0]
        next_obs = self._check_array(next_obs, "next_obs", self._obs_shape, self._obs_dtype, b)
        action = self._check_array(action, "action", self._act_shape, self._act_dtype, b)
        reward = self._check_array(reward, "reward", (), np.dtype(np.float32), b)
        if not np.isfinite(reward).all():
            raise ValueError("reward contains NaN or infinite values")
        for name, values in (("obs", obs), ("next_obs", next_obs)):
            # a finite sum proves every value finite in one pass; otherwise look closer
            if values.dtype.kind == "f" and not np.isfinite(values.sum()) and \
                    not np.isfinite(values).all():
                row = int(np.flatnonzero(~np.isfinite(values.reshape(b, -1)).all(axis=1))[0])
                raise ValueError(f"{name} contains NaN or infinite values (first in row {row})")
        term = np.asarray(terminated)
        if term.shape != (b,) or term.dtype.kind not in "biuf":
            raise ValueError(f"terminated must be a boolean array of shape ({b},), got "
                             f"{term.dtype} {term.shape}")
        if term.dtype.kind != "b":
            if not ((term == 0) | (term == 1)).all():
                raise ValueError("terminated must hold only 0/1 or booleans")
            term = term.astype(np.bool_)
        return obs, action, reward, next_obs, term

    def _write(self, slots: np.ndarray, keep: np.ndarray, obs, action, reward, next_obs, term):
        """Copy the surviving transitions of a batch into their slots."""
        n, b = self.capacity, obs.shape[0]
        write_rows(slots, keep, self.obs.reshape(n, -1), obs.reshape(b, -1),
                   self.next_obs.reshape(n, -1), next_obs.reshape(b, -1),
                   self.action.reshape(n, -1), action.reshape(b, -1), self.reward, reward,
                   self.terminated, term)

    def _encode(self, slots: np.ndarray) -> np.ndarray:
        return self._stamp[slots] * self.capacity + slots

    def _decode(self, indices: Any, n: int | None = None) -> tuple[np.ndarray, np.ndarray]:
        """(slots, stamps) of sampled indices, or a clear error for malformed ones."""
        idx = np.asarray(indices)
        if idx.ndim != 1 or idx.dtype.kind not in "iu":
            raise ValueError(f"indices must be a 1-D integer array, got {idx.dtype} {idx.shape}")
        if n is not None and idx.shape[0] != n:
            raise ValueError(f"indices has {idx.shape[0]} entries but td_errors has {n}")
        idx = idx.astype(np.int64)
        if idx.size and idx.min() < 0:
            raise ValueError("indices must be non-negative (as returned by sample)")
        return (idx % self.capacity).astype(np.int64), idx // self.capacity

    def _check_batch_size(self, batch_size: Any) -> int:
        b = check_positive_int(batch_size, "batch_size")
        if b > len(self):
            raise ValueError(f"batch_size {b} is larger than the {len(self)} transitions stored")
        return b

    def _gather(self, slots: np.ndarray) -> tuple[np.ndarray, ...]:
        return (self.obs.take(slots, axis=0), self.action.take(slots, axis=0),
                self.reward.take(slots), self.next_obs.take(slots, axis=0),
                self.terminated.take(slots))

    def __len__(self) -> int:
        raise NotImplementedError

    # ------------------------------------------------------------------ persistence
    def _config(self) -> dict[str, Any]:
        return {
            "type": type(self).__name__,
            "capacity": self.capacity,
            "obs": [list(self._obs_shape), self._obs_dtype.str],
            "action": [list(self._act_shape), self._act_dtype.str],
        }

    @staticmethod
    def _comparable(config: dict[str, Any]) -> dict[str, Any]:
        """A saved ``_config`` as it is compared with this buffer's: what loads into a buffer
        is decided by the behaviour the settings give, not their spelling."""
        return config

    def _arrays(self) -> dict[str, np.ndarray]:
        """Every array of the buffer's state, by its saved name (subclasses add theirs)."""
        return {k: getattr(self, k) for k in self._SAVED}

    def _set_arrays(self, arrays: dict[str, np.ndarray]) -> None:
        """Take copies of ``arrays`` (checked against ``_arrays``) as the buffer's arrays."""
        for k in self._SAVED:
            setattr(self, k, np.array(arrays[k], copy=True))

    def _scalars(self) -> dict[str, Any]:
        return {}

    def state_dict(self) -> dict[str, Any]:
        """A deep copy of the buffer's whole state (arrays, counters, RNG): feeding it to
        ``load_state_dict`` of a buffer built alike reproduces all later samples."""
        return {
            "config": self._config(),
            "arrays": {k: v.copy() for k, v in self._arrays().items()},
            "scalars": json.loads(json.dumps(self._scalars())),
            "rng": json.loads(json.dumps(self.rng.bit_generator.state)),
        }

    # Saved arrays whose length the state decides (the rest have the shapes this buffer's
    # configuration gives them).
    _RESIZABLE: frozenset[str] = frozenset()

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore a state from ``state_dict`` into this buffer (same configuration).

        Every array is checked (dtype, shape, index ranges, counts, finiteness) before the
        compiled kernels see it: a state that does not fit raises :class:`BufferStateError`
        and leaves the buffer as it was."""
        try:
            config, arrays, scalars, rng = (state[k] for k in ("config", "arrays", "scalars",
                                                                "rng"))
        except (KeyError, TypeError):
            raise BufferStateError("not a replay-buffer state: expected keys config, arrays, "
                                   "scalars, rng") from None
        mine = self._config()
        try:
            same = self._comparable(json.loads(json.dumps(config))) == self._comparable(
                json.loads(json.dumps(mine)))
        except (TypeError, ValueError, AttributeError):
            same = False
        if not same:
            raise BufferStateError(f"state was saved by a buffer configured as {config}, "
                                   f"this buffer is {mine}")
        current = self._arrays()
        if not isinstance(arrays, dict) or set(arrays) != set(current):
            names = sorted(arrays) if isinstance(arrays, dict) else type(arrays).__name__
            raise BufferStateError(f"state arrays {names} do not match {sorted(current)}")
        for k, v in arrays.items():
            value = np.asarray(v)
            if value.dtype != current[k].dtype:
                raise BufferStateError(f"state array {k} has dtype {value.dtype}, "
                                       f"expected {current[k].dtype}")
            expected = current[k].shape if k not in self._RESIZABLE else None
            if expected is not None and value.shape != expected:
                raise BufferStateError(f"state array {k} has shape {value.shape}, expected "
                                       f"{expected}")
            if expected is None and value.ndim != current[k].ndim:
                raise BufferStateError(f"state array {k} has {value.ndim} dimensions, "
                                       f"expected {current[k].ndim}")
        before = dict(self.__dict__)
        try:
            bit_gen = type(self.rng.bit_generator)()
            bit_gen.state = rng
            self._set_arrays(arrays)
            self._set_scalars(scalars)
            self.rng = np.random.Generator(bit_gen)
            self._check_loaded()
        except (KeyError, TypeError, ValueError, OverflowError) as exc:
            self.__dict__.clear()
            self.__dict__.update(before)
            what = f"{type(exc).__name__}: {exc}" if isinstance(exc, KeyError | TypeError) \
                else str(exc)
            raise BufferStateError(f"state does not fit this buffer: {what}") from None

    def _check_loaded(self) -> None:
        """Raise ``ValueError`` naming the array of a just-loaded state that breaks an
        invariant (subclasses add their bookkeeping's)."""
        if not np.isfinite(self.reward).all():
            raise ValueError(f"reward holds non-finite values (slot "
                             f"{int(np.flatnonzero(~np.isfinite(self.reward))[0])})")
        if (self._stamp < -1).any():
            raise ValueError("_stamp holds values below -1")
        live = self._stamp >= 0
        for name in ("obs", "next_obs"):
            values = getattr(self, name)
            if values.dtype.kind == "f" and not np.isfinite(values[live]).all():
                raise ValueError(f"{name} holds non-finite values in stored transitions")
        space = self.action_space
        action = self.action[live]
        if isinstance(space, gym.spaces.Discrete) and action.size and (
                (action < space.start).any() or (action >= space.start + space.n).any()):
            raise ValueError(f"action holds values outside {space}")
        if action.dtype.kind == "f" and not np.isfinite(action).all():
            raise ValueError("action holds non-finite values in stored transitions")

    def _set_scalars(self, scalars: dict[str, Any]) -> None:
        del scalars

    def save(self, path: str | Path, extra: dict[str, Any] | None = None) -> None:
        """Write ``state_dict()`` to an uncompressed ``.npz`` file at ``path``, with the
        SHA-256 of its contents (``load`` verifies it) and ``extra``, plain JSON data of the
        caller's (``load`` returns it; the SB3 buffer keeps its ring position there)."""
        state = self.state_dict()
        meta = {**{k: state[k] for k in ("config", "scalars", "rng")}, "extra": extra or {}}
        meta["sha256"] = _digest(meta, state["arrays"])
        with open(path, "wb") as f:
            np.savez(f, __meta__=np.array(json.dumps(meta)), **state["arrays"])

    def load(self, path: str | Path) -> dict[str, Any]:
        """Restore this buffer from a file written by ``save`` (same configuration); return
        the ``extra`` data saved with it.

        The file is read as the buffer's own state only: entries it does not name are
        refused unread, and each entry's size (from the archive's directory) and each
        array's dtype and shape (from its header) are checked against this buffer's before
        anything is inflated or allocated, so a crafted file cannot make the buffer take
        more memory than its own state; its SHA-256 must match the one it records (a file
        damaged or changed since; files saved before it was recorded have none to check);
        then ``load_state_dict`` checks the values."""
        try:
            layouts = {k: (v.dtype, v.shape) for k, v in self._arrays().items()}
            with zipfile.ZipFile(path) as archive:
                entries = self._npz_entries(archive, path, set(layouts))
                meta = json.loads(str(self._read_entry(archive, entries, "__meta__", path,
                                                       None)))
                if not isinstance(meta, dict):
                    raise BufferStateError(f"{path} is not a buffer file written by save(): "
                                           "its __meta__ is not a JSON object")
                rows = self._row_limits(meta.get("scalars"))
                arrays = {k: self._read_entry(archive, entries, k, path, layouts[k],
                                              rows.get(k))
                          for k in entries if k != "__meta__"}
        except BufferStateError:
            raise
        except (OSError, ValueError, KeyError, EOFError, RecursionError, zipfile.BadZipFile,
                NotImplementedError) as exc:
            raise BufferStateError(f"{path} is not a buffer file written by save(): "
                                   f"{type(exc).__name__}: {exc}") from None
        recorded = meta.pop("sha256", None)
        if recorded is not None and recorded != _digest(meta, arrays):
            raise BufferStateError(f"{path} fails its SHA-256 check: the file was changed or "
                                   "damaged after it was written")
        extra = meta.pop("extra", {})
        if not isinstance(extra, dict):
            raise BufferStateError(f"{path}: its extra data is not a JSON object")
        self.load_state_dict({**meta, "arrays": arrays})
        return extra

    # Bytes a saved file's __meta__ (config, scalars, generator state) may hold, and those an
    # array entry may add to its data (the .npy header).
    _META_LIMIT = 16 << 20
    _HEADER_LIMIT = 16 << 10

    @staticmethod
    def _npz_entries(archive: zipfile.ZipFile, path: str | Path, names: set[str]
                     ) -> dict[str, zipfile.ZipInfo]:
        """The archive's entries by array name: exactly ``__meta__`` and the saved arrays
        ``names``, or a :class:`BufferStateError` naming what is extra or missing."""
        expected = {"__meta__", *names}
        entries: dict[str, zipfile.ZipInfo] = {}
        for info in archive.infolist():
            name = info.filename.removesuffix(".npy")
            if name not in expected or not info.filename.endswith(".npy") or name in entries:
                raise BufferStateError(f"{path} holds an entry {info.filename!r:.80} that a "
                                       "buffer file of this buffer does not; refused unread")
            entries[name] = info
        missing = sorted(expected - set(entries))
        if missing:
            raise BufferStateError(f"{path} lacks the arrays {missing}")
        return entries

    def _row_limits(self, scalars: Any) -> dict[str, int]:
        """The most rows each resizable saved array may have (``_RESIZABLE``), given the
        saved scalars: what this buffer's state could reach."""
        del scalars
        return {}

    def _read_entry(self, archive: zipfile.ZipFile, entries: dict[str, zipfile.ZipInfo],
                    name: str, path: str | Path, layout: tuple[np.dtype, tuple[int, ...]] | None,
                    max_rows: int | None = None) -> np.ndarray:
        """One array of a saved file, its size, dtype and shape checked before it is read:
        ``layout``, this buffer's (up to ``max_rows`` rows for a resizable array; None for
        ``__meta__``, a text scalar of at most ``_META_LIMIT`` bytes)."""
        info = entries[name]
        dtype: np.dtype | None
        shape: tuple[int, ...] = ()
        if layout is None:
            dtype, limit = None, self._META_LIMIT
        else:
            dtype, shape = layout
            largest = shape if max_rows is None else (max_rows, *shape[1:])
            limit = int(np.prod(largest, dtype=np.int64)) * dtype.itemsize
        if info.file_size > limit + self._HEADER_LIMIT:
            raise BufferStateError(f"{path}: entry {info.filename} would inflate to "
                                   f"{info.file_size:,} bytes, more than this buffer's "
                                   f"{name} takes ({limit:,}); refused unread")
        with archive.open(info) as f:
            version = np.lib.format.read_magic(f)
            if version not in ((1, 0), (2, 0)):
                raise BufferStateError(f"{path}: {name} has .npy format {version}")
            read_header = (np.lib.format.read_array_header_1_0 if version == (1, 0) else
                           np.lib.format.read_array_header_2_0)
            got_shape, fortran, got_dtype = read_header(f)
            if dtype is None:
                if got_dtype.kind != "U" or got_shape != () or got_dtype.itemsize > limit:
                    raise BufferStateError(f"{path}: __meta__ must be one text value of at "
                                           f"most {limit:,} bytes")
                dtype = got_dtype
            if got_dtype != dtype:
                raise BufferStateError(f"{path}: array {name} has dtype {got_dtype}, "
                                       f"expected {dtype}")
            fits = len(got_shape) == len(shape) and (
                got_shape == shape if max_rows is None else
                got_shape[1:] == shape[1:] and got_shape[0] <= max_rows)
            if not fits:
                want = shape if max_rows is None else (f"at most {max_rows}", *shape[1:])
                raise BufferStateError(f"{path}: array {name} has shape {got_shape}, "
                                       f"expected {want}")
            count = int(np.prod(got_shape, dtype=np.int64))
            data = f.read(count * dtype.itemsize)
        if len(data) != count * dtype.itemsize:
            raise BufferStateError(f"{path}: array {name} is cut short")
        return np.frombuffer(data, dtype=dtype).reshape(got_shape, order="F" if fortran
                                                        else "C")


def _digest(meta: dict[str, Any], arrays: dict[str, np.ndarray]) -> str:
    """The SHA-256 of a saved buffer: its metadata as canonical JSON, then each array's
    name, dtype, shape and bytes in name order."""
    digest = hashlib.sha256(json.dumps(meta, sort_keys=True).encode())
    for name in sorted(arrays):
        array = np.ascontiguousarray(arrays[name])
        digest.update(f"{name}:{array.dtype.str}:{array.shape}".encode())
        digest.update(array.reshape(-1).view(np.uint8).data)  # the bytes, not copied
    return digest.hexdigest()
