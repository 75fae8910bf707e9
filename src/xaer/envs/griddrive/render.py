"""Drawing GridDrive frames with Pillow: legality per cell for the episode's vehicle, the
legal speed range of every cell, visited cells and the vehicle, over a footer with the
episode's status and a legend of these marks."""

from __future__ import annotations

from collections.abc import Hashable

import numpy as np
from PIL import Image, ImageDraw

from xaer.cultures import Culture
from xaer.envs.drawing import Font, LegendEntry, draw_legend, frame_font
from xaer.envs.griddrive.layout import N_SPEEDS, SIZE, SPEED_STEP

CELL = 40
FOOTER_ROW = 18
FOOTER = 2 * FOOTER_ROW  # the status line, then the legend
# GridDrive's palette, named as GraphDrive's (envs/graphdrive/render.py) where a colour means
# the same (legal, impassable): two pictures, cells and roads, each with its own colours.
LEGAL = (170, 215, 160)
IMPASSABLE = (120, 60, 60)
VISITED_TINT = (80, 120, 220)
GRID_LINE = (60, 60, 60)
VEHICLE = (250, 200, 30)
TEXT = (20, 20, 20)
TEXT_ON_DARK = (235, 235, 235)


def speed_limit_table(culture: Culture, vehicle_code: int) -> tuple[np.ndarray, np.ndarray]:
    """(minimum, maximum) legal speed per road code for one vehicle (``speed_limits`` of
    docs/cultures.md, from the compiled tables); -1 where the road is impassable."""
    compiled = culture.compiled
    combos = np.arange(1 << compiled.n_road) | (vehicle_code << compiled.n_road)
    return compiled.speed_limits(combos)


def _blend(a: tuple[int, ...], b: tuple[int, ...], t: float) -> tuple[int, ...]:
    return tuple(int(round((1 - t) * u + t * v)) for u, v in zip(a, b, strict=True))


class _Tables:
    """What a frame needs about one vehicle: legality and speed range per road code."""

    def __init__(self, culture: Culture, vehicle_code: int) -> None:
        self.lowest, self.highest = speed_limit_table(culture, vehicle_code)
        compiled = culture.compiled
        combos = np.arange(1 << compiled.n_road) | (vehicle_code << compiled.n_road)
        intervals = compiled.speed_intervals(SPEED_STEP * np.arange(N_SPEEDS))
        self.passable = compiled.ok[combos[:, None], intervals[None, :]].any(axis=1)


def _draw_cell(
    draw: ImageDraw.ImageDraw, font: Font, x: int,
    y: int, code: int, visited: bool, tables: _Tables, size: int,
) -> None:
    passable = bool(tables.passable[code])
    colour: tuple[int, ...] = LEGAL if passable else IMPASSABLE
    if visited:
        colour = _blend(colour, VISITED_TINT, 0.45)
    left, top = x * CELL, (size - 1 - y) * CELL
    draw.rectangle((left, top, left + CELL - 1, top + CELL - 1), fill=colour, outline=GRID_LINE)
    lo, hi = tables.lowest[code], tables.highest[code]
    label = f"{lo}-{hi}" if lo >= 0 else "x"
    ink = TEXT if passable else TEXT_ON_DARK
    draw.text((left + CELL / 2, top + CELL - 9), label, fill=ink, font=font, anchor="mm")


def _draw_legend(draw: ImageDraw.ImageDraw, top: int) -> None:
    """The legend row at pixel row ``top``: a swatch or mark, then its meaning, per entry."""
    middle = top + FOOTER_ROW / 2
    x = draw_legend(draw, [
        LegendEntry("legal at some speed", LEGAL, GRID_LINE),
        LegendEntry("impassable", IMPASSABLE, GRID_LINE),
        LegendEntry("visited", _blend(LEGAL, VISITED_TINT, 0.45), GRID_LINE),
        LegendEntry("vehicle", VEHICLE, (0, 0, 0), disc=True),
    ], 4, middle)
    draw.text((x, middle), "min-max: legal speeds (x: none)", fill=TEXT, font=frame_font(),
              anchor="lm")


class GridDriveRenderer:
    """Draws the frames of one GridDrive env, keeping the map layer of the current episode,
    so a frame redraws only the visited cells and the vehicle."""

    def __init__(self, culture: Culture) -> None:
        self.culture = culture
        self._cache: tuple[Hashable, Image.Image, _Tables] | None = None

    def frame(
        self, episode: Hashable, road_codes: np.ndarray, vehicle_code: int,
        visited: np.ndarray, position: tuple[int, int], steps: int, speed: int,
    ) -> np.ndarray:
        """The state of an episode as an RGB array (H, W, 3) uint8.

        ``episode`` identifies the episode (its map layer is drawn once); ``road_codes`` are
        the packed road properties of every cell (``x * 15 + y``) and ``visited`` the 15x15
        ``[x, y]`` visited cells. Rows of the picture are y (north up), columns x. A cell is
        green when some action speed is legal on it for this vehicle, dark red when none is;
        its text is the legal speed range ``min-max`` (``Culture.speed_limits``, ``x`` when
        impassable); visited cells are tinted blue; the vehicle is a yellow disc. Below the
        map, a status line (culture, step, speed, visited cells) and a legend of these marks.
        """
        font = frame_font()
        token = (episode, vehicle_code)
        if self._cache is None or self._cache[0] != token:
            tables = _Tables(self.culture, vehicle_code)
            base = Image.new("RGB", (SIZE * CELL, SIZE * CELL + FOOTER), (255, 255, 255))
            draw = ImageDraw.Draw(base)
            for x in range(SIZE):
                for y in range(SIZE):
                    code = int(road_codes[x * SIZE + y])
                    _draw_cell(draw, font, x, y, code, False, tables, SIZE)
            _draw_legend(draw, SIZE * CELL + FOOTER_ROW)
            self._cache = (token, base, tables)
        _, base, tables = self._cache
        image = base.copy()
        draw = ImageDraw.Draw(image)
        for x, y in np.argwhere(visited).tolist():
            _draw_cell(draw, font, x, y, int(road_codes[x * SIZE + y]), True, tables, SIZE)
        vx, vy = position
        cx, cy = vx * CELL + CELL / 2, (SIZE - 1 - vy) * CELL + CELL / 2 - 5
        r = CELL / 4
        draw.ellipse((cx - r, cy - r, cx + r, cy + r), fill=VEHICLE, outline=(0, 0, 0), width=2)
        footer = (
            f"{self.culture.name}  step {steps}  speed {speed}  visited {int(visited.sum())}"
        )
        draw.text((4, SIZE * CELL + 3), footer, fill=TEXT, font=font)
        return np.asarray(image, dtype=np.uint8)
