"""GridDrive's fixed rules and layouts: grid and action sizes, counter streams, where each
part lies in the flat observation, and the order (hence the mask bits) of the labels.

The environment (``xaer.envs.griddrive.env``), its compiled kernels
(``xaer.envs.griddrive.kernels``) and its renderer (``xaer.envs.griddrive.render``) all
import these from here, so none of them imports another for a constant.
"""

from __future__ import annotations

import numpy as np

from xaer.cultures import Culture
from xaer.envs.labels import MOVING_FORWARD, NOT_VISITING_NEW_ROADS, ticket_label

SIZE = 15
N_CELLS = SIZE * SIZE
N_DIRECTIONS = 4
N_SPEEDS = 12
N_ACTIONS = N_DIRECTIONS * N_SPEEDS
SPEED_STEP = 10
MAX_SPEED = 120.0
MAX_STEPS = 32
DIRECTIONS = ("N", "S", "E", "W")
#: (dx, dy) of each direction: N y+1, S y-1, E x+1, W x-1.
MOVES = np.array([(0, 1), (0, -1), (1, 0), (-1, 0)], dtype=np.int64)
#: Counter streams of ``xaer.rng`` for the parts of an episode.
STREAM_ROADS = 1
STREAM_VEHICLE = 2
STREAM_START = 3
OBS_MODES = ("flat", "dict")

#: The labels every culture's GridDrive emits, before its ticket labels.
LEADING_LABELS = (MOVING_FORWARD, NOT_VISITING_NEW_ROADS)
#: Mask bits (``xaer.envs.labels``) of the two non-ticket labels in ``explanation_labels``.
MOVING_FORWARD_MASK = np.uint64(1 << LEADING_LABELS.index(MOVING_FORWARD))
NOT_VISITING_NEW_ROADS_MASK = np.uint64(1 << LEADING_LABELS.index(NOT_VISITING_NEW_ROADS))


def cell_index(x: int, y: int) -> int:
    """The index of cell (x, y) in row-major ``[x, y]`` order (the ``xaer.rng`` counter)."""
    return x * SIZE + y


def action_to_move(action: int) -> tuple[int, int]:
    """(direction index, speed on the culture scale) of an action."""
    return action // N_SPEEDS, SPEED_STEP * (action % N_SPEEDS)


def observation_layout(n_road: int, n_vehicle: int) -> dict[str, slice]:
    """Where each part lies in the flat observation: ``vehicle`` (properties, then speed /
    120), ``roads`` (the N, S, E, W neighbours' road properties), ``map`` (15x15x2 visited and
    current position, C order over ``[x, y, channel]``) and ``position`` (x / 14, y / 14)."""
    sizes = {
        "vehicle": n_vehicle + 1,
        "roads": N_DIRECTIONS * n_road,
        "map": N_CELLS * 2,
        "position": 2,
    }
    layout, start = {}, 0
    for name, size in sizes.items():
        layout[name] = slice(start, start + size)
        start += size
    return layout


def explanation_labels(culture: Culture) -> tuple[str, ...]:
    """Every label a GridDrive task with this culture can emit, in a fixed order."""
    tickets = tuple(ticket_label(k) for k in culture.compiled.ticket_arguments)
    return (*LEADING_LABELS, *tickets)
