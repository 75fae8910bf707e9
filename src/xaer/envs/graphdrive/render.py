"""Pillow rendering of a GraphDrive environment: roads coloured by their legality for this
vehicle at its current speed, visited roads, junctions, the car and its heading, and each
road's legal speed range, placed beside the road clear of every junction."""

from __future__ import annotations

import functools
import math
from collections import OrderedDict

import numpy as np
from PIL import Image, ImageDraw

from xaer.cultures import Culture
from xaer.envs.drawing import LegendEntry, draw_legend, frame_font
from xaer.envs.graphdrive.kernels import (
    CLOSEST,
    CULTURE_MAX_SPEED,
    GOAL,
    HEADING,
    JUNCTION_RADIUS,
    MIN_SPEED,
    NJ,
    NR,
    ROAD,
    SPEED,
    SPEED_RANGE,
    STEPS,
    VEHICLE,
    EnvArrays,
    GraphDriveTables,
    X,
    Y,
)
from xaer.envs.graphdrive.roadnet import MAP_SIZE

LEGAL = (40, 160, 70)
WRONG_SPEED = (240, 150, 20)
IMPASSABLE = (200, 40, 40)
VISITED = (150, 190, 255)
JUNCTION = (225, 225, 225)
JUNCTION_VISITED = (175, 175, 175)
GOAL_OUTLINE = (40, 90, 220)
CAR = (20, 20, 20)
BACKGROUND = (255, 255, 255)
MARGIN = 2.0  # metres shown around the map


def _limits(culture: Culture, combo: int) -> tuple[int | None, int | None]:
    """``culture.speed_limits`` of a packed (road, vehicle) combo, from the compiled tables."""
    low, high = culture.compiled.speed_limits(combo)
    return (None, None) if low < 0 else (int(low), int(high))


def road_legality(tables: GraphDriveTables, state: EnvArrays, i: int) -> list[str]:
    """For each road of env ``i``: ``"legal"`` at the current speed, ``"impassable"`` for this
    vehicle at any speed (docs/cultures.md speed limits), or ``"wrong_speed"``."""
    speed = CULTURE_MAX_SPEED * (state.car[i, SPEED] - MIN_SPEED) / SPEED_RANGE
    interval = int(np.searchsorted(tables.rules.thresholds, speed, side="left"))
    vehicle_bits = int(state.stat[i, VEHICLE]) << tables.n_road
    out = []
    for r in range(int(state.stat[i, NR])):
        combo = int(state.codes[i, r]) | vehicle_bits
        if tables.rules.ok[combo, interval]:
            out.append("legal")
        elif _limits(tables.culture, combo)[0] is None:
            out.append("impassable")
        else:
            out.append("wrong_speed")
    return out


# where a road's label may go: fractions along the road (middle first), and on either side
# of it, the label's box just clear of the road line and then further out (pixels, nearest
# first); the first spot clear of every junction, of the labels already placed and of the
# text bands at the top and bottom wins; on the road line itself only as a last resort
_ALONG = np.array([0.5, 0.42, 0.58, 0.34, 0.66, 0.26, 0.74, 0.18, 0.82])
_BESIDE = np.array([3.0, 8.0, 14.0, 22.0, 32.0, 44.0, 58.0])
LABEL_GAP = 1.5  # pixels kept between a label's box and a junction's circle
TEXT_BAND = 16  # pixels at the top (status line) and bottom (legend) kept free of labels
LABEL_INK = (70, 70, 70)


def _scale(size: int) -> float:
    return size / (MAP_SIZE + 2 * MARGIN)


def _pixels(xy: np.ndarray, size: int) -> np.ndarray:
    """Map coordinates (metres, y up) of ``xy[..., 2]`` as pixel coordinates (y down)."""
    scale = _scale(size)
    out = (np.asarray(xy, dtype=np.float64) + MARGIN) * scale
    out[..., 1] = size - out[..., 1]
    return out


def junction_circles(state: EnvArrays, i: int = 0, size: int = 512) -> tuple[np.ndarray, float]:
    """(pixel centres (NJ, 2), pixel radius) of the junction discs of env ``i``'s frame."""
    nj = int(state.stat[i, NJ])
    return _pixels(state.jxy[i, :nj], size), JUNCTION_RADIUS * _scale(size)


def box_circle_clearance(boxes: np.ndarray, centres: np.ndarray, radius: float) -> np.ndarray:
    """Distance from each box (``[..., 4]``: left, top, right, bottom) to the nearest circle
    edge (``centres`` (M, 2), one ``radius``), broadcast over the boxes' leading axes;
    negative where a box and a circle overlap."""
    boxes = np.asarray(boxes, dtype=np.float64)
    if not len(centres):
        return np.full(boxes.shape[:-1], np.inf)
    middle = 0.5 * (boxes[..., None, :2] + boxes[..., None, 2:])
    half = 0.5 * (boxes[..., None, 2:] - boxes[..., None, :2])
    gap = np.maximum(np.abs(middle - centres) - half, 0.0)  # per axis, 0 inside the box
    return np.sqrt((gap * gap).sum(axis=-1).min(axis=-1)) - radius


def place_labels(
    segments: np.ndarray, extents: np.ndarray, centres: np.ndarray, radius: float,
    bounds: tuple[float, float, float, float], gap: float = LABEL_GAP,
) -> np.ndarray:
    """Boxes (R, 4: left, top, right, bottom) for R labels, label ``r`` of width and height
    ``extents[r]`` beside segment ``segments[r]`` ((2, 2) pixel end points), clear of every
    circle (``centres``, ``radius``, by ``gap`` pixels) and inside ``bounds`` (left, top,
    right, bottom) where some candidate spot is, and clear of the labels placed before it
    where that is possible too.

    Candidates are spots along each segment (``_ALONG``) beside it on either side
    (``_BESIDE``: gaps between the box and the segment), then on it, all tested at once with
    NumPy; the roads are then placed one by one, each
    at its first candidate clear of the circles, the bounds and the labels before it, else its
    first clear of the circles and the bounds, else the one furthest from any circle.
    """
    segments = np.asarray(segments, dtype=np.float64).reshape(-1, 2, 2)
    extents = np.asarray(extents, dtype=np.float64).reshape(-1, 2)
    if not len(segments):
        return np.zeros((0, 4))
    a, b = segments[:, 0], segments[:, 1]
    direction = b - a
    length = np.maximum(np.linalg.norm(direction, axis=1, keepdims=True), 1e-9)
    normal = np.stack([-direction[:, 1], direction[:, 0]], axis=1) / length
    # how far the box reaches across the road from its centre, so ``_BESIDE`` is the gap
    support = 0.5 * (extents[:, 0] * np.abs(normal[:, 0]) + extents[:, 1] * np.abs(normal[:, 1]))
    beside = support[:, None] + _BESIDE[None, :]
    across = np.concatenate([np.stack([beside, -beside], axis=2).reshape(len(segments), -1),
                             np.zeros((len(segments), 1))], axis=1)  # (R, C)
    along = a[:, None, None, :] + _ALONG[None, :, None, None] * direction[:, None, None, :]
    spot = along + across[:, None, :, None] * normal[:, None, None, :]
    # (R, K, 2), K = along x across: beside the road at the middle first, nearest first
    spot = np.concatenate([spot[:, :, :-1].reshape(len(segments), -1, 2), spot[:, :, -1]],
                          axis=1)
    half = 0.5 * extents[:, None, :]
    boxes = np.concatenate([spot - half, spot + half], axis=-1)  # (R, K, 4)
    clear = box_circle_clearance(boxes, centres, radius)
    left, top, right, bottom = bounds
    inside = ((boxes[..., 0] >= left) & (boxes[..., 1] >= top) & (boxes[..., 2] <= right)
              & (boxes[..., 3] <= bottom))
    free = (clear > gap) & inside
    placed = np.zeros((len(segments), 4))
    for r in range(len(segments)):
        ok = free[r].copy()
        if r:
            before = placed[:r]
            overlap = ((boxes[r, :, None, 0] < before[:, 2]) & (before[:, 0] < boxes[r, :, None, 2])
                       & (boxes[r, :, None, 1] < before[:, 3])
                       & (before[:, 1] < boxes[r, :, None, 3])).any(axis=1)
            ok &= ~overlap
        if ok.any():
            k = int(np.argmax(ok))
        elif free[r].any():
            k = int(np.argmax(free[r]))
        else:
            k = int(np.argmax(np.where(inside[r], clear[r], clear[r] - 1e6)))
        placed[r] = boxes[r, k]
    return placed


Label = tuple[str, tuple[float, float, float, float]]
# road_labels of the last maps drawn (they hold for a whole episode): key -> (tables, labels)
_LABELS: OrderedDict[tuple[int, bytes, int], tuple[GraphDriveTables, list[Label]]] = OrderedDict()
_LABELS_KEPT = 64


def road_labels(
    tables: GraphDriveTables, state: EnvArrays, i: int = 0, size: int = 512
) -> list[Label]:
    """(text, pixel box) of each road's label in env ``i``'s frame: its legal speed range for
    this vehicle (``min-max``, ``x`` where impassable), placed by :func:`place_labels`. They
    depend on the map and the vehicle only, so the last maps' labels are kept."""
    nj, nr = int(state.stat[i, NJ]), int(state.stat[i, NR])
    key = (id(tables), b"".join([state.jxy[i, :nj].tobytes(), state.ends[i, :nr].tobytes(),
                                 state.codes[i, :nr].tobytes(), state.stat[i, VEHICLE].tobytes()]),
           size)
    kept = _LABELS.get(key)
    if kept is not None and kept[0] is tables:
        _LABELS.move_to_end(key)
        return list(kept[1])
    labels = _road_labels(tables, state, i, size)
    _LABELS[key] = (tables, labels)
    while len(_LABELS) > _LABELS_KEPT:
        _LABELS.popitem(last=False)
    return list(labels)


def _road_labels(tables: GraphDriveTables, state: EnvArrays, i: int, size: int) -> list[Label]:
    nr = int(state.stat[i, NR])
    combos = state.codes[i, :nr] | (int(state.stat[i, VEHICLE]) << tables.n_road)
    lowest, highest = tables.culture.compiled.speed_limits(combos)
    texts = ["x" if low < 0 else f"{low}-{high}"
             for low, high in zip(lowest.tolist(), highest.tolist(), strict=True)]
    extents = np.array([_extent(t) for t in texts]).reshape(-1, 2)
    segments = _pixels(state.jxy[i][state.ends[i, :nr]], size)  # (R, 2, 2)
    centres, radius = junction_circles(state, i, size)
    boxes = place_labels(segments, extents, centres, radius,
                         (0.0, float(TEXT_BAND), float(size), float(size - TEXT_BAND)))
    return [(t, (float(b[0]), float(b[1]), float(b[2]), float(b[3])))
            for t, b in zip(texts, boxes, strict=True)]


@functools.lru_cache(maxsize=1024)
def _extent(text: str) -> tuple[int, int]:
    """Width and height of the box of ``text`` drawn centred (anchor "mm"), one pixel of
    margin included."""
    left, top, right, bottom = ImageDraw.Draw(Image.new("RGB", (1, 1))).textbbox(
        (0, 0), text, font=frame_font(), anchor="mm")
    return int(2 * max(right, -left) + 2), int(2 * max(bottom, -top) + 2)


def render_frame(
    tables: GraphDriveTables, state: EnvArrays, i: int = 0, size: int = 512
) -> np.ndarray:
    """An RGB frame (size, size, 3) uint8 of env ``i``."""
    scale = _scale(size)

    def px(x: float, y: float) -> tuple[float, float]:
        return (x + MARGIN) * scale, size - (y + MARGIN) * scale

    image = Image.new("RGB", (size, size), BACKGROUND)
    draw = ImageDraw.Draw(image)
    font = frame_font()
    nj, nr = int(state.stat[i, NJ]), int(state.stat[i, NR])
    jxy = state.jxy[i]
    ends = state.ends[i]
    legality = road_legality(tables, state, i)
    colours = {"legal": LEGAL, "wrong_speed": WRONG_SPEED, "impassable": IMPASSABLE}
    width = max(2, int(0.25 * scale))
    for r in range(nr):
        if state.vroad[i, r]:
            a, b = ends[r]
            draw.line([px(*jxy[a]), px(*jxy[b])], fill=VISITED, width=3 * width)
    current = int(state.stat[i, ROAD])
    for r in range(nr):
        a, b = ends[r]
        w = 2 * width if r == current else width
        draw.line([px(*jxy[a]), px(*jxy[b])], fill=colours[legality[r]], width=w)
    radius = JUNCTION_RADIUS * scale
    goal = int(state.stat[i, GOAL])
    for j in range(nj):
        cx, cy = px(*jxy[j])
        fill = JUNCTION_VISITED if state.vjunc[i, j] else JUNCTION
        outline = GOAL_OUTLINE if j == goal else (120, 120, 120)
        draw.ellipse(
            [cx - radius, cy - radius, cx + radius, cy + radius],
            fill=fill,
            outline=outline,
            width=3 if j == goal else 1,
        )
    for text, (bx0, by0, bx1, by1) in road_labels(tables, state, i, size):
        draw.text((0.5 * (bx0 + bx1), 0.5 * (by0 + by1)), text, fill=LABEL_INK, font=font,
                  anchor="mm")
    # the car: a triangle pointing along its heading
    x, y, theta = state.car[i, X], state.car[i, Y], state.car[i, HEADING]
    length, half = 0.6, 0.3
    tip = (x + length * math.cos(theta), y + length * math.sin(theta))
    left = (x - 0.3 * math.cos(theta) - half * math.sin(theta),
            y - 0.3 * math.sin(theta) + half * math.cos(theta))
    right = (x - 0.3 * math.cos(theta) + half * math.sin(theta),
             y - 0.3 * math.sin(theta) - half * math.cos(theta))
    draw.polygon([px(*tip), px(*left), px(*right)], fill=CAR)
    speed = CULTURE_MAX_SPEED * (state.car[i, SPEED] - MIN_SPEED) / SPEED_RANGE
    combo = int(state.codes[i, current]) | int(state.stat[i, VEHICLE]) << tables.n_road
    low, high = _limits(tables.culture, combo)
    allowed = "impassable" if low is None else f"legal {low}-{high}"
    text = (
        f"step {int(state.stat[i, STEPS])}  speed {speed:.0f}  road {current}: {allowed}  "
        f"junction {int(state.stat[i, CLOSEST])}"
    )
    draw.text((4, 4), text, fill=(0, 0, 0), font=font)
    draw_legend(draw, [LegendEntry("legal now", LEGAL), LegendEntry("wrong speed", WRONG_SPEED),
                       LegendEntry("impassable", IMPASSABLE), LegendEntry("visited", VISITED),
                       LegendEntry("goal", JUNCTION, GOAL_OUTLINE, disc=True, outline_width=2)],
                4, size - 9)
    return np.asarray(image, dtype=np.uint8)
