"""A culture compiled into lookup tables: O(1), vectorised verdicts equal to the dialogue game.

The verdict depends only on the boolean properties and on which speed interval (between
consecutive thresholds of the culture's conditions) the speed falls into, so one table
entry per (property combination, speed interval) holds the whole answer.
"""

from __future__ import annotations

from typing import Protocol

import numpy as np

from xaer.cultures.framework import Argument, Verdict

MAX_TABLE_BITS = 24  # compiled tables hold 2**bits x intervals entries
MAX_ARGUMENTS = 63  # holding sets are int64 bit masks
MIN_LIMIT_SPEEDS = tuple(range(0, 50, 10))  # where a road's minimum legal speed is looked for
MAX_LIMIT_SPEEDS = tuple(range(0, 130, 10))  # where its maximum legal speed is looked for
LIMIT_SPEEDS = np.asarray(MAX_LIMIT_SPEEDS, dtype=np.int64)


class Compilable(Protocol):
    """What the tables are built from: a culture's properties, arguments, speed thresholds
    and the verdict of each set of holding arguments (``xaer.cultures.Culture`` is one)."""

    name: str
    road_properties: tuple[str, ...]
    vehicle_properties: tuple[str, ...]
    arguments: tuple[str, ...]
    speed_thresholds: tuple[float, ...]
    compilable: bool

    def argument(self, key: str) -> Argument:
        """The argument named ``key``."""
        ...

    def verdict_from_mask(self, holds: int) -> Verdict:
        """The verdict when exactly the arguments of the bit mask ``holds`` hold."""
        ...


class CompiledCulture:
    """Verdict tables of a culture.

    Entry ``[combo, interval]`` gives ``ok`` and ``explanation_id``, where ``combo`` packs
    road properties in the low bits and vehicle properties above them, and ``interval`` is
    ``searchsorted(speed_thresholds, speed, side="left")``. ``explanations[id]`` is the
    compact explanation as a tuple of argument keys (id 0 is the empty explanation).
    """

    def __init__(self, culture: Compilable) -> None:
        self.culture = culture
        self.n_road = len(culture.road_properties)
        self.n_vehicle = len(culture.vehicle_properties)
        bits = self.n_road + self.n_vehicle
        if not culture.compilable:
            raise ValueError(
                f"culture {culture.name!r} ({bits} boolean properties, "
                f"{len(culture.arguments)} arguments) is too large to compile: at most "
                f"{MAX_TABLE_BITS} properties and {MAX_ARGUMENTS} arguments"
            )
        self.speed_thresholds = np.asarray(culture.speed_thresholds, dtype=np.float64)
        self.n_intervals = len(self.speed_thresholds) + 1
        self.interval_speeds = self._interval_representatives()

        combos = np.arange(1 << bits, dtype=np.int64)
        road = (combos[:, None] >> np.arange(self.n_road)) & 1
        vehicle = (combos[:, None] >> (self.n_road + np.arange(self.n_vehicle))) & 1
        holds = self._holding_masks(road.astype(bool), vehicle.astype(bool))

        unique_masks, inverse = np.unique(holds, return_inverse=True)
        explanations: list[tuple[str, ...]] = [()]
        explanation_ids: dict[tuple[str, ...], int] = {(): 0}
        unique_ok = np.empty(len(unique_masks), dtype=bool)
        unique_expl = np.empty(len(unique_masks), dtype=np.int32)
        verdicts = []
        for u, mask in enumerate(unique_masks.tolist()):
            verdict = culture.verdict_from_mask(mask)
            verdicts.append(verdict)
            unique_ok[u] = verdict.ok
            if verdict.explanation not in explanation_ids:
                explanation_ids[verdict.explanation] = len(explanations)
                explanations.append(verdict.explanation)
            unique_expl[u] = explanation_ids[verdict.explanation]
        inverse = inverse.reshape(holds.shape)
        #: the full verdicts (with dialogues), one per distinct set of holding arguments, and
        #: the index of each table entry's verdict
        self.verdicts: tuple[Verdict, ...] = tuple(verdicts)
        self.verdict_index: np.ndarray = inverse.astype(np.int32)
        self._verdict_rows = self.verdict_index.tolist()  # plain lists: fast scalar lookups
        self.ok: np.ndarray = unique_ok[inverse]
        self.explanation_id: np.ndarray = unique_expl[inverse]
        self.explanations: tuple[tuple[str, ...], ...] = tuple(explanations)
        index = {k: i for i, k in enumerate(culture.arguments)}
        self.explanation_masks = np.array(
            [sum(1 << index[k] for k in e) for e in self.explanations], dtype=np.uint64
        )
        ticket_ids = np.unique(self.explanation_id[~self.ok])
        self.ticket_arguments: tuple[str, ...] = tuple(
            k for k in culture.arguments if any(k in self.explanations[i] for i in ticket_ids)
        )

    def _interval_representatives(self) -> np.ndarray:
        t = self.speed_thresholds
        if len(t) == 0:
            return np.zeros(1)
        return np.concatenate([t, [t[-1] + 1.0]])

    def _holding_masks(self, road: np.ndarray, vehicle: np.ndarray) -> np.ndarray:
        culture = self.culture
        rp = {p: j for j, p in enumerate(culture.road_properties)}
        vp = {p: j for j, p in enumerate(culture.vehicle_properties)}
        speeds = self.interval_speeds
        masks = np.zeros((road.shape[0], self.n_intervals), dtype=np.int64)
        for i, key in enumerate(culture.arguments):
            arg = culture.argument(key)
            cond = arg.condition
            true = np.ones((road.shape[0], self.n_intervals), dtype=bool)
            if not arg.motion:
                for p in cond.road:
                    true &= road[:, rp[p], None]
                for p in cond.not_road:
                    true &= ~road[:, rp[p], None]
                for p in cond.vehicle:
                    true &= vehicle[:, vp[p], None]
                for p in cond.not_vehicle:
                    true &= ~vehicle[:, vp[p], None]
                if cond.speed_le is not None:
                    true &= (speeds <= cond.speed_le)[None, :]
                if cond.speed_gt is not None:
                    true &= (speeds > cond.speed_gt)[None, :]
            masks |= true.astype(np.int64) << i
        return masks

    def verdict(self, combo: int, interval: int) -> Verdict:
        """The full verdict of one table entry."""
        return self.verdicts[self._verdict_rows[combo][interval]]

    def speed_limits(self, combos: np.ndarray | int) -> tuple[np.ndarray, np.ndarray]:
        """(minimum, maximum) legal speed of each packed combo as docs/cultures.md defines them
        (first of 0..40, largest multiple of 10 up to 120); -1 where impassable."""
        ok = self.ok[np.asarray(combos)[..., None], self.speed_intervals(LIMIT_SPEEDS)]
        n_min = len(MIN_LIMIT_SPEEDS)
        passable = ok[..., :n_min].any(axis=-1)
        lowest = np.where(passable, LIMIT_SPEEDS[np.argmax(ok[..., :n_min], axis=-1)], -1)
        highest = np.where(passable, LIMIT_SPEEDS[-1 - np.argmax(ok[..., ::-1], axis=-1)], -1)
        return lowest.astype(np.int64), highest.astype(np.int64)

    # -- indexing ------------------------------------------------------------------------

    def road_codes(self, roads: np.ndarray) -> np.ndarray:
        """Pack bool roads of shape (..., n_road) into integer codes (low bits of a combo)."""
        return _pack(self._checked_bits(roads, "roads", self.n_road))

    def vehicle_codes(self, vehicles: np.ndarray) -> np.ndarray:
        """Pack bool vehicles of shape (..., n_vehicle) into the high bits of a combo."""
        return _pack(self._checked_bits(vehicles, "vehicles", self.n_vehicle)) << self.n_road

    def _checked_bits(self, bits: np.ndarray, what: str, n: int) -> np.ndarray:
        """``bits`` as an array whose last dimension is this culture's ``n`` properties."""
        bits = np.asarray(bits)
        if bits.shape[-1:] != (n,):
            raise ValueError(f"{what} must have last dimension {n} (culture "
                             f"{self.culture.name!r}), got shape {bits.shape}")
        return bits

    def speed_intervals(self, speeds: np.ndarray) -> np.ndarray:
        """The speed interval index of each speed (culture 0-120 scale)."""
        speeds = np.asarray(speeds, dtype=np.float64)
        if not np.all(np.isfinite(speeds)):
            raise ValueError("speeds must be finite")
        return np.searchsorted(self.speed_thresholds, speeds, side="left")

    def lookup(self, combos: np.ndarray, speeds: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(ok, explanation_id) for packed combos and speeds (broadcast together)."""
        intervals = self.speed_intervals(speeds)
        return self.ok[combos, intervals], self.explanation_id[combos, intervals]

    def judge_batch(
        self, roads: np.ndarray, vehicles: np.ndarray, speeds: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """Vectorised ``Culture.judge``: bool roads (N, n_road), vehicles (N, n_vehicle),
        speeds (N,) -> (ok (N,), explanation_id (N,))."""
        combos = self.road_codes(roads) | self.vehicle_codes(vehicles)
        return self.lookup(combos, speeds)


def _pack(bits: np.ndarray) -> np.ndarray:
    """Bool rows (..., k) as int64 codes with bit j = column j."""
    packed = np.packbits(bits.astype(bool, copy=False), axis=-1, bitorder="little")
    codes = np.zeros(packed.shape[:-1], dtype=np.int64)
    for byte in range(packed.shape[-1]):
        codes |= packed[..., byte].astype(np.int64) << (8 * byte)
    return codes
