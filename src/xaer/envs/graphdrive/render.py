"""Pillow rendering of a GraphDrive environment: roads coloured by their legality for this
vehicle at its current speed, visited roads, junctions, the car and its heading."""

from __future__ import annotations

import math

import numpy as np
from PIL import Image, ImageDraw

from xaer.cultures import Culture
from xaer.envs.graphdrive.kernels import (
    CLOSEST,
    CULTURE_MAX_SPEED,
    GOAL,
    HEADING,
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


def render_frame(
    tables: GraphDriveTables, state: EnvArrays, i: int = 0, size: int = 512
) -> np.ndarray:
    """An RGB frame (size, size, 3) uint8 of env ``i``."""
    scale = size / (MAP_SIZE + 2 * MARGIN)

    def px(x: float, y: float) -> tuple[float, float]:
        return (x + MARGIN) * scale, size - (y + MARGIN) * scale

    image = Image.new("RGB", (size, size), BACKGROUND)
    draw = ImageDraw.Draw(image)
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
    vehicle_bits = int(state.stat[i, VEHICLE]) << tables.n_road
    for r in range(nr):  # the legal speed range of each road for this vehicle
        a, b = ends[r]
        low, high = _limits(tables.culture, int(state.codes[i, r]) | vehicle_bits)
        mx, my = px(*(0.5 * (jxy[a] + jxy[b])))
        draw.text((mx + 2, my + 2), "x" if low is None else f"{low}-{high}", fill=(90, 90, 90))
    radius = 1.0 * scale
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
    combo = int(state.codes[i, current]) | vehicle_bits
    low, high = _limits(tables.culture, combo)
    allowed = "impassable" if low is None else f"legal {low}-{high}"
    text = (
        f"step {int(state.stat[i, STEPS])}  speed {speed:.0f}  road {current}: {allowed}  "
        f"junction {int(state.stat[i, CLOSEST])}"
    )
    draw.text((4, 4), text, fill=(0, 0, 0))
    legend = [("legal now", LEGAL), ("wrong speed", WRONG_SPEED), ("impassable", IMPASSABLE),
              ("visited", VISITED)]
    x0 = 4
    for label, colour in legend:
        draw.rectangle([x0, size - 14, x0 + 10, size - 4], fill=colour)
        draw.text((x0 + 14, size - 15), label, fill=(0, 0, 0))
        x0 += 20 + 7 * len(label)
    return np.asarray(image, dtype=np.uint8)
