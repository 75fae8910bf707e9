"""Explanation labels: the strings every task emits, and their bit-mask encoding for
vectorised environments (bit i of a mask means ``labels[i]``)."""

from __future__ import annotations

from collections.abc import Iterable, Sequence

import numpy as np

MOVING_FORWARD = "moving_forward"
NOT_VISITING_NEW_ROADS = "not_visiting_new_roads"
TICKET_PREFIX = "not_following_regulation:"
MAX_LABELS = 64


def ticket_label(argument: str) -> str:
    """The label of a ticket whose compact explanation names ``argument``."""
    return TICKET_PREFIX + argument


def encode(explanation: Iterable[str], labels: Sequence[str]) -> int:
    """The bit mask of one explanation (a tuple of label strings)."""
    mask = 0
    for label in explanation:
        try:
            mask |= 1 << labels.index(label)
        except ValueError:
            known = list(labels)
            raise ValueError(f"unknown explanation label {label!r}; known: {known}") from None
    return mask


def decode(mask: int, labels: Sequence[str]) -> tuple[str, ...]:
    """The explanation (tuple of label strings, in ``labels`` order) of one bit mask."""
    mask = int(mask)
    if mask >> len(labels):
        raise ValueError(f"mask {mask:#x} has bits beyond the {len(labels)} known labels")
    return tuple(label for i, label in enumerate(labels) if mask >> i & 1)


def decode_masks(masks: np.ndarray, labels: Sequence[str]) -> list[tuple[str, ...]]:
    """Decode an array of masks (e.g. a vector env's ``info["explanation"]``) to tuples."""
    table: dict[int, tuple[str, ...]] = {}
    out = []
    for m in np.asarray(masks, dtype=np.uint64).tolist():
        if m not in table:
            table[m] = decode(m, labels)
        out.append(table[m])
    return out
