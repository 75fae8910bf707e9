"""What the GridDrive and GraphDrive renderers draw alike: Pillow's default font and a
legend row of swatches and marks, each followed by its meaning."""

from __future__ import annotations

import functools
from collections.abc import Sequence
from typing import NamedTuple

from PIL import ImageDraw, ImageFont

Font = ImageFont.ImageFont | ImageFont.FreeTypeFont
INK = (20, 20, 20)
SWATCH = 10  # pixels, a legend mark's width and height


class LegendEntry(NamedTuple):
    """One mark of a legend: its meaning, fill, outline, and shape (a box or a disc)."""

    label: str
    fill: tuple[int, ...]
    outline: tuple[int, ...] | None = None
    disc: bool = False
    outline_width: int = 1


@functools.cache
def frame_font() -> Font:
    """The frames' font (Pillow's default, loaded once)."""
    return ImageFont.load_default()


def draw_legend(draw: ImageDraw.ImageDraw, entries: Sequence[LegendEntry], left: float,
                middle: float) -> float:
    """The entries from ``left`` along the pixel row ``middle``; returns where a next one
    would start."""
    x = left
    half = SWATCH / 2
    for entry in entries:
        box = (x, middle - half, x + SWATCH, middle + half)
        if entry.disc:
            draw.ellipse(box, fill=entry.fill, outline=entry.outline, width=entry.outline_width)
        else:
            draw.rectangle(box, fill=entry.fill, outline=entry.outline,
                           width=entry.outline_width)
        draw.text((x + SWATCH + 4, middle), entry.label, fill=INK, font=frame_font(), anchor="lm")
        x += SWATCH + 16 + int(draw.textlength(entry.label, font=frame_font()))
    return x
