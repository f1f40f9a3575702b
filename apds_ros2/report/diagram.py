"""The APDS composition machine as a picture: SVG (written as text) and PNG (matplotlib).

Report question 2: "a diagram illustrating the APDS composition machine, containing the AGV,
SS, and DS state machines and their interconnections, and its connection to the ECS system.
Label all inputs, outputs, variables, and arcs and draw bounding boxes around state machines."

Nothing in the picture is a hand-kept list:

* each machine's states, variables, inputs, outputs and parameters are read from its pure
  module (the ``Mode``/``SsMode``/``Phase`` enums, the fields of the state, input, output and
  parameter dataclasses) -- ``composition.machines()``;
* every arc and every topic in a box comes from the graph captured from the running system
  (``apds_ros2.report.graph``, graph.json): one arrow per topic between two boxes, labelled
  with the topic and its message type.

The content is gathered in ``report.composition``; ``report.layout`` turns it into a list of
shapes (``report.shapes``: boxes, text, arrows) on a pixel grid; ``svg`` and ``write_png``
here draw the same shapes, so the two files show the same picture.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any
from xml.sax.saxutils import escape

from apds_ros2.report.layout import layout
from apds_ros2.report.shapes import MONO, SANS, Arrow, Drawing, Rect, Text, arrow_head, shaft

# --- renderers ----------------------------------------------------------------------------------


def _family(mono: bool) -> str:
    return (f"'{MONO}', Menlo, Consolas, monospace" if mono
            else f"'{SANS}', Helvetica, Arial, sans-serif")


def _points(pts: Iterable[tuple[float, float]]) -> str:
    return ' '.join(f'{x:.1f},{y:.1f}' for x, y in pts)


def svg(drawing: Drawing) -> str:
    """The drawing as a standalone SVG document."""
    out = [f'<svg xmlns="http://www.w3.org/2000/svg" width="{drawing.width}" '
           f'height="{drawing.height}" viewBox="0 0 {drawing.width} {drawing.height}">',
           '<title>APDS composition machine</title>',
           f'<rect x="0" y="0" width="{drawing.width}" height="{drawing.height}" '
           'fill="#ffffff"/>']
    for s in drawing.shapes:
        if isinstance(s, Rect):
            dash = ' stroke-dasharray="7 4"' if s.dash else ''
            out.append(f'<rect x="{s.x:.1f}" y="{s.y:.1f}" width="{s.w:.1f}" height="{s.h:.1f}" '
                       f'rx="{s.radius:.1f}" fill="{s.fill}" stroke="{s.stroke}" '
                       f'stroke-width="{s.width}"{dash}/>')
        elif isinstance(s, Text):
            rotate = (f' transform="rotate({s.rotate:g} {s.x:.1f} {s.y:.1f})"'
                      if s.rotate else '')
            out.append(f'<text x="{s.x:.1f}" y="{s.y:.1f}" font-family="{_family(s.mono)}" '
                       f'font-size="{s.size:g}" font-weight="{s.weight}" fill="{s.color}" '
                       f'text-anchor="{s.anchor}" xml:space="preserve"{rotate}>'
                       f'{escape(s.text)}</text>')
        elif isinstance(s, Arrow):
            dash = ' stroke-dasharray="6 4"' if s.dash else ''
            out.append(f'<polyline points="{_points(shaft(s.points))}" fill="none" '
                       f'stroke="{s.color}" stroke-width="{s.width}"{dash}/>')
            out.append(f'<polygon points="{_points(arrow_head(*s.points[-2:]))}" '
                       f'fill="{s.color}"/>')
    out.append('</svg>')
    return '\n'.join(out) + '\n'


def write_png(drawing: Drawing, path: Path, dpi: int = 130) -> Path:
    """The same drawing through matplotlib (one drawing unit = 1/100 inch)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from matplotlib.patches import FancyBboxPatch, Polygon

    fig = Figure(figsize=(drawing.width / 100, drawing.height / 100))
    FigureCanvasAgg(fig)
    ax = fig.add_axes((0, 0, 1, 1))
    ax.set_xlim(0, drawing.width)
    ax.set_ylim(drawing.height, 0)
    ax.axis('off')
    pt = 0.72      # points per drawing unit
    for z, s in enumerate(drawing.shapes):
        if isinstance(s, Rect):
            ax.add_patch(FancyBboxPatch(
                (s.x, s.y), s.w, s.h, boxstyle=f'round,pad=0,rounding_size={s.radius}',
                facecolor='none' if s.fill == 'none' else s.fill, edgecolor=s.stroke,
                linewidth=s.width * pt, linestyle=(0, (5, 3)) if s.dash else '-', zorder=z))
        elif isinstance(s, Text):
            ax.text(s.x, s.y, s.text, fontsize=s.size * pt, fontweight=s.weight, color=s.color,
                    family=MONO if s.mono else SANS, va='baseline',
                    ha={'start': 'left', 'middle': 'center', 'end': 'right'}[s.anchor],
                    rotation=-s.rotate, rotation_mode='anchor', zorder=z)
        elif isinstance(s, Arrow):
            xs, ys = zip(*shaft(s.points), strict=True)
            ax.plot(xs, ys, color=s.color, linewidth=s.width * pt,
                    linestyle=(0, (5, 3)) if s.dash else '-', zorder=z,
                    solid_capstyle='butt')
            ax.add_patch(Polygon(arrow_head(*s.points[-2:]), closed=True, facecolor=s.color,
                                 edgecolor='none', zorder=z))
    fig.savefig(path, dpi=dpi, facecolor='white', metadata={'Software': None})
    return path


def write(graph: Mapping[str, Any], out: Path, stem: str = 'diagram') -> list[Path]:
    """diagram.svg and diagram.png for ``graph`` in ``out``."""
    drawing = layout(graph)
    svg_path = out / f'{stem}.svg'
    svg_path.write_text(svg(drawing))
    return [svg_path, write_png(drawing, out / f'{stem}.png')]
