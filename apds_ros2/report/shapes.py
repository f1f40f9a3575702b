"""The composition diagram's vocabulary: shapes (boxes, text, arrows) on a pixel grid, the
styles they are drawn in, and a box laid out top-down. The layout (``report.layout``) makes
them, the renderers (``report.diagram``) draw them, so SVG and PNG show one picture.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

MONO = 'DejaVu Sans Mono'
SANS = 'DejaVu Sans'
CHAR = 0.602        # DejaVu Sans Mono advance, in em


@dataclass(frozen=True)
class Rect:
    x: float
    y: float
    w: float
    h: float
    stroke: str = '#333333'
    fill: str = 'none'
    width: float = 1.5
    dash: bool = False
    radius: float = 0.0


@dataclass(frozen=True)
class Text:
    x: float
    y: float                    # baseline
    text: str
    size: float = 13.0
    weight: str = 'normal'
    color: str = '#1a1a1a'
    anchor: str = 'start'       # start | middle | end
    mono: bool = True
    rotate: float = 0.0         # degrees, clockwise on screen (SVG's sense)


@dataclass(frozen=True)
class Arrow:
    points: tuple[tuple[float, float], ...]
    color: str = '#333333'
    width: float = 1.6
    dash: bool = False


@dataclass
class Drawing:
    width: float
    height: float
    shapes: list[Any] = field(default_factory=list)


COLOURS = {'in': '#1f5fa8', 'out': '#b03a2e', 'internal': '#2e7d32', 'clock': '#7f7f7f'}
BOX = {'ECS': ('#fdf6e3', '#8a6d1d'), 'APDS': ('#f4f8fb', '#2b4c6f'),
       'machine': ('#ffffff', '#2b4c6f'), 'MANAGER': ('#fafafa', '#888888')}
TITLE, BODY, SMALL = 17.0, 13.0, 12.0
LINE = 17.0          # line height of BODY text
SMALL_LINE = 15.0
PAD = 14.0
ARROW_SPACING = 30.0
HEAD_LENGTH, HEAD_HALF_WIDTH = 10.0, 4.5


def text_width(text: str, size: float) -> float:
    return len(text) * CHAR * size


def wrap(items: Sequence[str], chars: int, sep: str = ', ') -> list[str]:
    """``items`` joined by ``sep`` into lines of at most ``chars`` characters (an item longer
    than a line gets one of its own)."""
    lines: list[str] = []
    line = ''
    for i, item in enumerate(items):
        piece = item + (sep.rstrip() if i < len(items) - 1 else '')
        candidate = piece if not line else line + ' ' + piece
        if line and len(candidate) > chars:
            lines.append(line)
            line = piece
        else:
            line = candidate
    if line:
        lines.append(line)
    return lines


class Box:
    """A box being laid out: content rows are added top-down."""

    def __init__(self, x: float, y: float, w: float) -> None:
        self.x, self.y, self.w = x, y, w
        self.cursor = y + PAD
        self.shapes: list[Any] = []

    @property
    def right(self) -> float:
        return self.x + self.w

    def title(self, text: str, note: str = '') -> None:
        self.cursor += TITLE
        self.shapes.append(Text(self.x + PAD, self.cursor, text, TITLE, 'bold', mono=False))
        if note:
            self.shapes.append(Text(self.right - PAD, self.cursor, note, SMALL, color='#555555',
                                    anchor='end'))
        self.cursor += 8

    def rows(self, label: str, items: Sequence[str], label_chars: int = 13,
             color: str = '#1a1a1a', sep: str = ', ') -> None:
        if not items:
            return
        chars = int((self.w - 2 * PAD) / (CHAR * BODY)) - label_chars
        for i, line in enumerate(wrap(items, chars, sep)):
            self.cursor += LINE
            if i == 0:
                self.shapes.append(Text(self.x + PAD, self.cursor, label, BODY, 'bold',
                                        color='#444444'))
            self.shapes.append(Text(self.x + PAD + label_chars * CHAR * BODY, self.cursor, line,
                                    BODY, color=color))
        self.cursor += 3

    def states(self, states: Sequence[str], initial: str, label_chars: int = 13) -> None:
        h = 24.0
        top = self.cursor + 6
        self.shapes.append(Text(self.x + PAD, top + 16.5, 'states', BODY, 'bold',
                                color='#444444'))
        x = self.x + PAD + label_chars * CHAR * BODY + 26
        for s in states:
            w = text_width(s, BODY) + 22
            first = s == initial
            if first:
                self.shapes.append(Arrow(((x - 24, top + h / 2), (x, top + h / 2)),
                                         color='#1a1a1a', width=1.4))
            self.shapes.append(Rect(x, top, w, h, stroke='#1a1a1a', fill='#eef3f8',
                                    width=2.4 if first else 1.2, radius=h / 2))
            self.shapes.append(Text(x + w / 2, top + 16.5, s, BODY, anchor='middle'))
            x += w + (38 if s != states[-1] else 0)
        self.cursor = top + h + 6

    def gap(self, dy: float) -> None:
        self.cursor += dy

    def close(self, min_height: float, stroke: str, fill: str, dash: bool = False,
              width: float = 2.0) -> Rect:
        h = max(self.cursor + PAD - self.y, min_height)
        rect = Rect(self.x, self.y, self.w, h, stroke=stroke, fill=fill, width=width, dash=dash,
                    radius=8)
        self.shapes.insert(0, rect)
        return rect


def arrow_head(p: tuple[float, float], q: tuple[float, float]) -> tuple[tuple[float, float], ...]:
    """Triangle of an arrow head pointing from p to q, tip at q."""
    dx, dy = q[0] - p[0], q[1] - p[1]
    n = math.hypot(dx, dy) or 1.0
    ux, uy = dx / n, dy / n
    bx, by = q[0] - ux * HEAD_LENGTH, q[1] - uy * HEAD_LENGTH
    return ((q[0], q[1]), (bx - uy * HEAD_HALF_WIDTH, by + ux * HEAD_HALF_WIDTH),
            (bx + uy * HEAD_HALF_WIDTH, by - ux * HEAD_HALF_WIDTH))


def shaft(points: Sequence[tuple[float, float]]) -> list[tuple[float, float]]:
    """The polyline of an arrow, stopped at the base of its head."""
    pts = list(points)
    p, q = pts[-2], pts[-1]
    dx, dy = q[0] - p[0], q[1] - p[1]
    n = math.hypot(dx, dy) or 1.0
    pts[-1] = (q[0] - dx / n * HEAD_LENGTH * 0.9, q[1] - dy / n * HEAD_LENGTH * 0.9)
    return pts
