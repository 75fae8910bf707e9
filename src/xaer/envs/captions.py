"""Captions for recorded frames: a strip under each frame saying the step, its reward, the
episode's return so far and the step's explanation labels (``info["explanation"]``).

``env.render()`` draws a state; a caption tells the transition that led to it, which only
the loop stepping the env knows, so ``xaer.envs.recording`` adds the strip to the frames it
saves and every env's ``render()`` keeps its own frame shape.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from PIL import Image, ImageDraw, ImageFont

from xaer.envs.drawing import Font

FONT_SIZE = 13
PAD = 4  # pixels around the text
MIN_WIDTH = 360  # narrower frames are centred on a strip this wide
MAX_LINES = 6  # the step line and up to 5 lines of labels; longer explanations end in "..."
BACKGROUND = (244, 244, 244)
RULE = (170, 170, 170)
INK = (20, 20, 20)
POSITIVE = (20, 120, 40)
NEGATIVE = (190, 30, 30)


def explanation_of(info: Any) -> tuple[str, ...] | None:
    """The labels in a step's ``info["explanation"]`` (a label or a sequence of labels), or
    None where the info has none."""
    if not isinstance(info, dict) or info.get("explanation") is None:
        return None
    found = info["explanation"]
    if isinstance(found, str):
        return (found,)
    try:
        return tuple(str(label) for label in found)
    except TypeError:
        return (str(found),)


def join_labels(labels: Sequence[str]) -> str:
    """Labels in one line, in their order, those sharing a ``prefix:`` grouped under it:
    ``("moving_forward", "p:a", "p:b")`` gives ``"moving_forward; p: a, b"``."""
    groups: dict[str, list[str]] = {}
    for label in labels:
        prefix, colon, rest = label.partition(":")
        if colon and rest:
            groups.setdefault(prefix + ":", []).append(rest)
        else:
            groups.setdefault(label, [])
    return "; ".join(f"{key} {', '.join(rests)}" if rests else key
                     for key, rests in groups.items())


@dataclass(frozen=True)
class Caption:
    """What the caption of one frame says: ``reward`` and ``explanation`` are None on an
    episode's first frame (after ``reset``), ``explanation`` also where the env's info
    carries none; ``total`` is the episode's return up to this frame."""

    episode: int
    step: int
    reward: float | None
    total: float
    explanation: tuple[str, ...] | None

    def head(self) -> list[tuple[str, tuple[int, int, int]]]:
        """The first line in (text, colour) pieces; the reward is green above 0, red below."""
        what = "reset" if self.reward is None else f"reward {self.reward:+.3f}"
        colour = INK
        if self.reward is not None and self.reward > 0:
            colour = POSITIVE
        elif self.reward is not None and self.reward < 0:
            colour = NEGATIVE
        return [(f"episode {self.episode}  step {self.step}  ", INK), (what, colour),
                (f"  return {self.total:+.3f}", INK)]

    def label(self) -> str:
        """The second line: ``label: a`` or ``labels: a; b``, labels that share a prefix
        before ``:`` written once (``not_following_regulation: roadworks, rain_above_60``, by
        :func:`join_labels`); ``label: none`` for an empty explanation, ``label: -`` on a
        reset frame or where the env gives no explanation."""
        if self.reward is None or self.explanation is None:
            return "label: -"
        if not self.explanation:
            return "label: none"
        name = "label" if len(self.explanation) == 1 else "labels"
        return f"{name}: {join_labels(self.explanation)}"

    def lines(self) -> list[str]:
        """The caption's text, unwrapped: the step line and the label line."""
        return ["".join(text for text, _ in self.head()), self.label()]

    @property
    def text(self) -> str:
        return "\n".join(self.lines())


@functools.cache
def caption_font() -> Font:
    """Pillow's default font at ``FONT_SIZE`` (its bitmap font where there is no FreeType)."""
    try:
        return ImageFont.load_default(FONT_SIZE)
    except (ImportError, OSError, TypeError):
        return ImageFont.load_default()


def wrap(text: str, font: Font, width: float) -> list[str]:
    """``text`` in lines at most ``width`` pixels wide, broken after ", " or a space where
    possible, else inside a word."""
    lines: list[str] = []
    line = ""
    for word in _words(text):
        if font.getlength(line + word) <= width or not line:
            line += word
        else:
            lines.append(line.rstrip())
            line = word.lstrip()
        while font.getlength(line) > width and len(line) > 1:  # one word wider than a line
            cut = max(1, _fit(line, font, width))
            lines.append(line[:cut])
            line = line[cut:]
    lines.append(line.rstrip())
    return lines


def _words(text: str) -> list[str]:
    words, start = [], 0
    for i, char in enumerate(text):
        if char == " ":
            words.append(text[start:i + 1])
            start = i + 1
    words.append(text[start:])
    return [w for w in words if w]


def _fit(text: str, font: Font, width: float) -> int:
    """How many leading characters of ``text`` fit in ``width`` pixels."""
    low, high = 0, len(text)
    while low < high:
        mid = (low + high + 1) // 2
        if font.getlength(text[:mid]) <= width:
            low = mid
        else:
            high = mid - 1
    return low


def _line_height(font: Font) -> int:
    left, top, right, bottom = font.getbbox("Ag|")
    return int(bottom - top) + 3


def caption_frames(frames: Sequence[np.ndarray], captions: Sequence[Caption]) -> list[np.ndarray]:
    """Each frame with its caption as a strip underneath, all of one shape: as wide as the
    widest frame (``MIN_WIDTH`` at least; narrower frames centred) and as tall as the
    tallest frame plus the strip the longest caption needs (``MAX_LINES`` lines at most)."""
    if len(frames) != len(captions):
        raise ValueError(f"{len(frames)} frames but {len(captions)} captions")
    if not frames:
        return []
    font = caption_font()
    width = max(MIN_WIDTH, *(f.shape[1] for f in frames))
    height = max(f.shape[0] for f in frames)
    text_width = width - 2 * PAD
    labels = [wrap(c.label(), font, text_width) for c in captions]
    rows = min(MAX_LINES, 1 + max(len(lines) for lines in labels))
    line = _line_height(font)
    strip_height = 2 * PAD + rows * line
    out = []
    for frame, caption, label in zip(frames, captions, labels, strict=True):
        canvas = np.full((height + strip_height, width, 3), 255, dtype=np.uint8)
        h, w = frame.shape[:2]
        left = (width - w) // 2
        canvas[:h, left:left + w] = frame[..., :3]
        strip = Image.new("RGB", (width, strip_height), BACKGROUND)
        draw = ImageDraw.Draw(strip)
        draw.line([(0, 0), (width, 0)], fill=RULE)
        x = float(PAD)
        for text, colour in caption.head():
            draw.text((x, PAD), text, fill=colour, font=font)
            x += font.getlength(text)
        if len(label) > rows - 1:  # too long: the last line kept says there is more
            label = [*label[:rows - 2], _ellipsis(label[rows - 2], font, text_width)]
        for k, text in enumerate(label):
            draw.text((PAD, PAD + (k + 1) * line), text, fill=INK, font=font)
        canvas[height:] = np.asarray(strip, dtype=np.uint8)
        out.append(canvas)
    return out


def _ellipsis(text: str, font: Font, width: float) -> str:
    while text and font.getlength(text + " ...") > width:
        text = text[:-1]
    return text + " ..."
