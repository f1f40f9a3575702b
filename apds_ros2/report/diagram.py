"""The APDS composition machine as a picture: SVG (written as text) and PNG (matplotlib).

Report question 2: "a diagram illustrating the APDS composition machine, containing the AGV,
SS, and DS state machines and their interconnections, and its connection to the ECS system.
Label all inputs, outputs, variables, and arcs and draw bounding boxes around state machines."

Nothing in the picture is a hand-kept list:

* each machine's states, variables, inputs, outputs and parameters are read from its pure
  module (the ``Mode``/``SsMode``/``Phase`` enums, the fields of the state, input, output and
  parameter dataclasses) -- ``machines()``;
* every arc and every topic in a box comes from the graph captured from the running system
  (``apds_ros2.report.graph``, graph.json): one arrow per topic between two boxes, labelled
  with the topic and its message type.

``layout`` turns both into a list of shapes (boxes, text, arrows) on a pixel grid; ``svg`` and
``write_png`` draw the same shapes, so the two files show the same picture.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any
from xml.sax.saxutils import escape

from apds_ros2 import constants as c
from apds_ros2.agv import machine as agv
from apds_ros2.delivery import machine as ds
from apds_ros2.report.graph import MACHINE_OF
from apds_ros2.scheduler import machine as ss
from apds_ros2.scheduler.policies import KEYS

# --- the machines, from their modules -----------------------------------------------------------


@dataclass(frozen=True)
class MachineInfo:
    """What a box says about one state machine."""

    key: str                    # 'AGV', 'SS', 'DS' (graph.MACHINE_OF values)
    title: str
    module: str
    states: tuple[str, ...]
    initial: str
    variables: tuple[str, ...]  # 'name: type'
    inputs: tuple[str, ...]
    outputs: tuple[str, ...]
    parameters: tuple[str, ...]  # 'name = default'
    nodes: tuple[tuple[str, str], ...] = ()   # (node, what it adds), for the SS's two nodes


def _fields(cls: type, skip: Iterable[str] = ()) -> tuple[str, ...]:
    skip = set(skip)
    return tuple(f'{f.name}: {f.type}' for f in dataclasses.fields(cls) if f.name not in skip)


def _value(v: Any) -> str:
    if isinstance(v, float):
        return f'{v:.6g}'
    return repr(v) if isinstance(v, str) else str(v)


def _defaults(instance: Any) -> tuple[str, ...]:
    return tuple(f'{f.name} = {_value(getattr(instance, f.name))}'
                 for f in dataclasses.fields(instance))


def _properties(cls: type, skip: Iterable[str] = ()) -> tuple[str, ...]:
    """Read-only derived variables (``@property``) with their return annotation."""
    out = []
    for name, value in vars(cls).items():
        if isinstance(value, property) and name not in set(skip):
            ret = value.fget.__annotations__.get('return', '')
            out.append(f'{name}: {ret}' if ret else name)
    return tuple(out)


def _module_path(module: Any) -> str:
    return module.__name__.replace('.', '/') + '.py'


def machines() -> list[MachineInfo]:
    """The AGV, SS and DS machines as their modules define them."""
    fcfs = ss.SchedulerMachine(c.FCFS)
    return [
        MachineInfo(
            key='SS', title='SS: scheduling service state machine',
            module=_module_path(ss),
            states=tuple(m.value for m in ss.SsMode), initial=fcfs.mode.value,
            variables=(_fields(ss.SchedulerMachine, skip=('algorithm',))
                       + _properties(ss.SchedulerMachine, skip=('mode',))),
            inputs=_fields(ss.SsInputs), outputs=_fields(ss.SsOutputs),
            parameters=(f'algorithm in {{{", ".join(KEYS)}}}',),
            nodes=tuple((c.SS_NODE_FOR[alg], f'{alg}: {(KEYS[alg].__doc__ or "").strip()}')
                        for alg in KEYS)),
        MachineInfo(
            key='DS', title='DS: delivery service state machine',
            module=_module_path(ds),
            states=tuple(p.value for p in ds.Phase), initial=ds.DsState().phase.value,
            variables=_fields(ds.DsState, skip=('phase',)),
            inputs=_fields(ds.DsInputs), outputs=_fields(ds.DsOutputs),
            parameters=_defaults(ds.DsParams())),
        MachineInfo(
            key='AGV', title='AGV: automated guided vehicle state machine',
            module=_module_path(agv),
            states=tuple(m.value for m in agv.Mode), initial=agv.initial_state().mode.value,
            variables=_fields(agv.AgvState, skip=('mode',)),
            inputs=_fields(agv.AgvInputs), outputs=_fields(agv.AgvOutputs),
            parameters=_defaults(agv.AgvParams())),
    ]


# --- the arcs, from the graph -------------------------------------------------------------------

CLOCK_TOPICS = frozenset({c.TICK, c.TIME, c.CLOCK})
BARRIER_TOPICS = frozenset({c.ACK})


@dataclass(frozen=True)
class Arc:
    """One topic from one box to another (possibly several nodes at either end)."""

    topic: str
    type: str
    src: str                    # machine key: 'ECS', 'AGV', 'SS', 'DS', 'MANAGER'
    dst: str
    src_nodes: tuple[str, ...]
    dst_nodes: tuple[str, ...]

    @property
    def kind(self) -> str:
        if self.topic in CLOCK_TOPICS:
            return 'clock'
        if self.topic in BARRIER_TOPICS:
            return 'barrier'
        return 'data'

    @property
    def label(self) -> str:
        return f'{self.topic}  [{self.type}]'


def _machine(node: Mapping[str, Any]) -> str:
    return node.get('machine') or MACHINE_OF.get(node['name'], '')


def arcs(graph: Mapping[str, Any]) -> list[Arc]:
    """The graph's edges grouped by (topic, source box, destination box)."""
    box = {n['name']: _machine(n) for n in graph['nodes']}
    groups: dict[tuple[str, str, str], dict[str, Any]] = {}
    for e in graph['edges']:
        src, dst = box.get(e['from'], ''), box.get(e['to'], '')
        if not src or not dst or src == dst:
            continue
        g = groups.setdefault((e['topic'], src, dst), {'types': set(), 'from': set(), 'to': set()})
        g['types'].update(e['types'])
        g['from'].add(e['from'])
        g['to'].add(e['to'])
    return [Arc(topic, ' | '.join(sorted(g['types'])), src, dst, tuple(sorted(g['from'])),
                tuple(sorted(g['to'])))
            for (topic, src, dst), g in sorted(groups.items())]


def topics_of(graph: Mapping[str, Any], machine: str) -> dict[str, dict[str, str]]:
    """'in'/'out'/'services' of a box: topic -> type, over the box's nodes."""
    out: dict[str, dict[str, str]] = {'in': {}, 'out': {}, 'services': {}}
    for n in graph['nodes']:
        if _machine(n) != machine:
            continue
        for key, entries in (('in', n['subscribes']), ('out', n['publishes']),
                             ('services', n['services'])):
            for e in entries:
                out[key][e['name']] = ' | '.join(e['types'])
    return out


def unconnected(graph: Mapping[str, Any], machine: str) -> list[str]:
    """Topics a box publishes that no node of another box subscribes to."""
    linked = {a.topic for a in arcs(graph) if a.src == machine}
    return sorted(t for t in topics_of(graph, machine)['out'] if t not in linked)


# --- shapes -------------------------------------------------------------------------------------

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


class _Box:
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


def _topic_list(topics: Mapping[str, str], lonely: Iterable[str] = ()) -> list[str]:
    lonely = set(lonely)
    return [t + (' (no subscriber)' if t in lonely else '') for t in sorted(topics)]


def _arrow_head(p: tuple[float, float], q: tuple[float, float]) -> tuple[tuple[float, float], ...]:
    """Triangle of an arrow head pointing from p to q, tip at q."""
    dx, dy = q[0] - p[0], q[1] - p[1]
    n = math.hypot(dx, dy) or 1.0
    ux, uy = dx / n, dy / n
    bx, by = q[0] - ux * HEAD_LENGTH, q[1] - uy * HEAD_LENGTH
    return ((q[0], q[1]), (bx - uy * HEAD_HALF_WIDTH, by + ux * HEAD_HALF_WIDTH),
            (bx + uy * HEAD_HALF_WIDTH, by - ux * HEAD_HALF_WIDTH))


def _shaft(points: Sequence[tuple[float, float]]) -> list[tuple[float, float]]:
    """The polyline of an arrow, stopped at the base of its head."""
    pts = list(points)
    p, q = pts[-2], pts[-1]
    dx, dy = q[0] - p[0], q[1] - p[1]
    n = math.hypot(dx, dy) or 1.0
    pts[-1] = (q[0] - dx / n * HEAD_LENGTH * 0.9, q[1] - dy / n * HEAD_LENGTH * 0.9)
    return pts


ORDER = ('SS', 'DS', 'AGV', 'MANAGER')    # top to bottom inside the APDS box


def layout(graph: Mapping[str, Any], infos: Sequence[MachineInfo] | None = None) -> Drawing:
    """The whole picture for ``graph`` (graph.json's content)."""
    infos = {m.key: m for m in (infos or machines())}
    all_arcs = arcs(graph)
    margin = 20.0
    ecs_x, ecs_w = margin, 430.0
    gap = 470.0
    apds_x = ecs_x + ecs_w + gap
    col_x = apds_x + 24
    col_w = 1000.0
    far = [a for a in all_arcs if a.kind == 'data' and 'ECS' not in (a.src, a.dst)
           and abs(ORDER.index(a.src) - ORDER.index(a.dst)) > 1]
    lanes = sorted({(a.src, a.dst) for a in far})
    lane_x = {pair: col_x + col_w + 24 + 26 * i for i, pair in enumerate(lanes)}
    apds_w = col_w + 48 + 26 * len(lanes)
    top = 74.0
    shapes: list[Any] = [Text(margin, 34, 'APDS composition machine: the AGV, SS and DS state '
                              'machines, their interconnections, and the ECS', 22, 'bold',
                              mono=False)]
    ecs_arcs = {k: [a for a in all_arcs if a.kind == 'data' and 'ECS' in (a.src, a.dst)
                    and k in (a.src, a.dst)] for k in ORDER}
    for k in ecs_arcs:      # ECS -> box first, then box -> ECS
        ecs_arcs[k].sort(key=lambda a: (a.src != 'ECS', a.topic))
    between = {(u, v): [a for a in all_arcs if a.kind == 'data' and {a.src, a.dst} == {u, v}]
               for u, v in itertools.pairwise(ORDER)}

    # The APDS's boxes, top to bottom.
    y = top + 40
    rects: dict[str, Rect] = {}
    for k in ORDER:
        present = k == 'MANAGER' or k in infos
        if not present:
            continue
        b = _Box(col_x, y, col_w)
        sub = topics_of(graph, k)
        lonely = unconnected(graph, k)
        if k == 'MANAGER':
            b.title('lifecycle manager (not a state machine)',
                    f'node /{c.MANAGER_NODE} · apds_ros2/manager/node.py')
            b.rows('role', ['configures and activates agv, ss_fcfs, ss_edf and ds in order;',
                            'keeps the SS that /algorithm names active and the other inactive,',
                            'handing the waiting packages over on a switch'], sep=' ')
        else:
            m = infos[k]
            nodes = sorted({n['name'] for n in graph['nodes'] if _machine(n) == k})
            b.title(m.title, f'node{"s" if len(nodes) != 1 else ""} '
                             f'{", ".join("/" + n for n in nodes) or "(not running)"} · '
                             f'{m.module}')
            b.states(m.states, m.initial)
            if m.nodes:
                b.gap(6)
                w = (b.w - 2 * PAD - 16) / len(m.nodes)
                chars = int((w - 20) / (CHAR * SMALL))
                described = [(node, wrap(what.split(' '), chars, sep=' '))
                             for node, what in m.nodes]
                h = 26 + SMALL_LINE * max(len(lines) for _, lines in described)
                for i, (node, lines) in enumerate(described):
                    x = b.x + PAD + i * (w + 16)
                    b.shapes.append(Rect(x, b.cursor, w, h, stroke='#2b4c6f', dash=True,
                                         width=1.2, radius=4))
                    b.shapes.append(Text(x + 10, b.cursor + 18, f'node /{node}', BODY, 'bold'))
                    for j, line in enumerate(lines):
                        b.shapes.append(Text(x + 10, b.cursor + 36 + j * SMALL_LINE, line, SMALL,
                                             color='#333333'))
                b.gap(h + 6)
            b.rows('variables', m.variables)
            b.rows('inputs', m.inputs)
            b.rows('outputs', m.outputs)
            b.rows('parameters', m.parameters, color='#555555')
        clock_in = sorted(t for t in sub['in'] if t in CLOCK_TOPICS)
        barrier_out = sorted(t for t in sub['out'] if t in BARRIER_TOPICS | CLOCK_TOPICS)
        ins = [t for t in sub['in'] if t not in CLOCK_TOPICS]
        outs = [t for t in sub['out'] if t not in BARRIER_TOPICS | CLOCK_TOPICS]
        b.rows('topics in', _topic_list(dict.fromkeys(ins)) +
               [f'(clock: {", ".join(clock_in)})'] * bool(clock_in), color=COLOURS['in'])
        b.rows('topics out', _topic_list(dict.fromkeys(outs), lonely) +
               [f'(barrier: {", ".join(barrier_out)})'] * bool(barrier_out),
               color=COLOURS['out'])
        if sub['services']:
            b.rows('services', sorted(sub['services']), color='#555555')
        n_arrows = len(ecs_arcs.get(k, []))
        style = BOX['MANAGER'] if k == 'MANAGER' else BOX['machine']
        rect = b.close(n_arrows * ARROW_SPACING + 2 * PAD, stroke=style[1], fill=style[0],
                       dash=k == 'MANAGER', width=1.5 if k == 'MANAGER' else 2.2)
        rects[k] = rect
        shapes += b.shapes
        following = ORDER[ORDER.index(k) + 1] if k != ORDER[-1] else None
        y = rect.y + rect.h + (66 if between.get((k, following)) else 40)

    # The clock and the barrier: ECS <-> the APDS box as a whole.
    clock: dict[tuple[str, str], dict[str, Any]] = {}
    for a in all_arcs:
        if a.kind == 'data':
            continue
        way = 'in' if a.src == 'ECS' else 'out'
        entry = clock.setdefault((way, a.topic), {'type': a.type, 'nodes': set()})
        entry['nodes'].update(a.dst_nodes if way == 'in' else a.src_nodes)
    last = rects[ORDER[-1]]
    y = last.y + last.h + 40
    clock_rows = []
    for (way, topic), entry in sorted(clock.items()):
        clock_rows.append((y, topic, entry['type'], way, sorted(entry['nodes'])))
        y += ARROW_SPACING + 8
    apds_h = y - top + 10
    shapes.insert(0, Rect(apds_x, top, apds_w, apds_h, stroke=BOX['APDS'][1], fill=BOX['APDS'][0],
                          width=2.8, radius=12))
    shapes.insert(1, Text(apds_x + 16, top + 27, 'APDS: automated package delivery service '
                          '(composition of the AGV, SS and DS machines)', TITLE, 'bold',
                          color=BOX['APDS'][1], mono=False))

    # The ECS box.
    ecs = _Box(ecs_x, top, ecs_w)
    ecs_nodes = sorted(n['name'] for n in graph['nodes'] if _machine(n) == 'ECS')
    ecs.title('ECS: e-commerce service')
    ecs.shapes.append(Text(ecs.x + PAD, ecs.cursor + 6, 'the course simulator (simulated): node '
                           + (', '.join('/' + n for n in ecs_nodes) or '(not running)'),
                           SMALL, color='#555555'))
    ecs.gap(14)
    sub = topics_of(graph, 'ECS')
    lonely = set(unconnected(graph, 'ECS'))
    subscribed_by_apds = {a.topic for a in all_arcs if a.dst == 'ECS'}
    for heading, entries, colour, note in (
            ('publishes', sub['out'], COLOURS['in'], lambda t: ' (no subscriber)' * (t in lonely)),
            ('subscribes to', sub['in'], COLOURS['out'],
             lambda t: ' (no APDS publisher)' * (t not in subscribed_by_apds)),
            ('services', sub['services'], '#555555', lambda t: '')):
        if not entries:
            continue
        ecs.gap(10)
        ecs.cursor += LINE
        ecs.shapes.append(Text(ecs.x + PAD, ecs.cursor, heading, BODY, 'bold', color='#444444'))
        for topic in sorted(entries):
            ecs.cursor += SMALL_LINE + 1
            ecs.shapes.append(Text(ecs.x + PAD + 10, ecs.cursor, topic + note(topic), SMALL,
                                   color=colour))
            ecs.cursor += SMALL_LINE
            ecs.shapes.append(Text(ecs.x + PAD + 22, ecs.cursor, entries[topic], SMALL - 1,
                                   color='#666666'))
    ecs.gap(12)
    for line in ('keeps the record the report is built from:',
                 'per package arrival, pick-up, drop-off;',
                 'the pose and e(t) every 0.1 s (apds_ros2/ecs/world.py)'):
        ecs.cursor += SMALL_LINE
        ecs.shapes.append(Text(ecs.x + PAD, ecs.cursor, line, SMALL, color='#555555'))
    ecs_rect = ecs.close(apds_h, stroke=BOX['ECS'][1], fill=BOX['ECS'][0], width=2.8)
    shapes += ecs.shapes
    height = max(ecs_rect.y + ecs_rect.h, top + apds_h)
    if ecs_rect.h > apds_h:
        shapes[0] = dataclasses.replace(shapes[0], h=ecs_rect.h)

    # Arcs between the ECS and each box: horizontal, one per topic.
    x0, x1 = ecs_x + ecs_w, col_x
    for k, arc_list in ecs_arcs.items():
        if k not in rects:
            continue
        r = rects[k]
        for i, a in enumerate(arc_list):
            ay = r.y + PAD + 14 + i * ARROW_SPACING
            inbound = a.src == 'ECS'
            colour = COLOURS['in'] if inbound else COLOURS['out']
            pts = ((x0, ay), (x1, ay)) if inbound else ((x1, ay), (x0, ay))
            shapes.append(Arrow(pts, colour))
            nodes = a.dst_nodes if inbound else a.src_nodes
            box_nodes = {n['name'] for n in graph['nodes'] if _machine(n) == k}
            label = a.label + (f'  ({", ".join(nodes)} only)' if set(nodes) < box_nodes else '')
            shapes.append(Text(x0 + 12, ay - 5, label, SMALL, color=colour))

    # Arcs between neighbouring boxes: vertical, labelled beside the arrow.
    for (u, v), arc_list in between.items():
        if u not in rects or v not in rects or not arc_list:
            continue
        upper, lower = rects[u], rects[v]
        step = col_w * 0.55 / max(len(arc_list), 1)
        for i, a in enumerate(sorted(arc_list, key=lambda a: (a.src != u, a.topic))):
            ax = col_x + col_w * 0.38 + i * step
            y_top, y_bottom = upper.y + upper.h, lower.y
            down = a.src == u
            pts = ((ax, y_top), (ax, y_bottom)) if down else ((ax, y_bottom), (ax, y_top))
            shapes.append(Arrow(pts, COLOURS['internal'], width=2.0))
            mid = (y_top + y_bottom) / 2
            shapes.append(Text(ax + 9, mid - 3, a.topic, BODY, 'bold', color=COLOURS['internal']))
            shapes.append(Text(ax + 9, mid + 13, a.type, SMALL, color=COLOURS['internal']))

    # Arcs between boxes further apart: round the right-hand side.
    for i, a in enumerate(far):
        src, dst = rects[a.src], rects[a.dst]
        lx = lane_x[(a.src, a.dst)]
        ys = src.y + src.h - 24 - 10 * i
        yd = dst.y + dst.h / 2
        shapes.append(Arrow(((src.x + src.w, ys), (lx, ys), (lx, yd), (dst.x + dst.w, yd)),
                            COLOURS['internal'], width=1.6))
        shapes.append(Text(lx + 5, (ys + yd) / 2, a.label, SMALL, color=COLOURS['internal'],
                           anchor='middle', rotate=90))

    # Clock and barrier arcs.
    for ay, topic, msg_type, way, nodes in clock_rows:
        pts = ((x0, ay), (apds_x, ay)) if way == 'in' else ((apds_x, ay), (x0, ay))
        shapes.append(Arrow(pts, COLOURS['clock'], width=1.6, dash=True))
        shapes.append(Text(x0 + 12, ay - 5, f'{topic}  [{msg_type}]', SMALL,
                           color=COLOURS['clock']))
        what = ('the clock: one reaction of every machine per 0.1 s step'
                if topic == c.TICK else
                'lockstep barrier: each node acks the step it reacted to'
                if topic == c.ACK else 'the clock')
        shapes.append(Text(apds_x + 14, ay - 5, f'{"to" if way == "in" else "from"} '
                           f'{", ".join(nodes)}', SMALL, color='#555555'))
        shapes.append(Text(apds_x + 14, ay + 11, what, SMALL, color='#555555'))

    # Legend and provenance.
    ly = height + 34
    lx = margin
    for colour, text, dash in ((COLOURS['in'], 'ECS → APDS', False),
                               (COLOURS['out'], 'APDS → ECS', False),
                               (COLOURS['internal'], 'between APDS machines', False),
                               (COLOURS['clock'], 'lockstep clock and barrier', True)):
        shapes.append(Arrow(((lx, ly - 4), (lx + 44, ly - 4)), colour, dash=dash))
        shapes.append(Text(lx + 52, ly, text, BODY, color=colour))
        lx += 52 + text_width(text, BODY) + 34
    shapes.append(Arrow(((lx, ly - 4), (lx + 22, ly - 4)), '#1a1a1a', width=1.4))
    shapes.append(Rect(lx + 22, ly - 16, 52, 24, stroke='#1a1a1a', fill='#eef3f8', width=2.4,
                       radius=12))
    shapes.append(Text(lx + 82, ly, 'initial state', BODY))
    lx += 82 + text_width('initial state', BODY) + 34
    shapes.append(Text(lx, ly, 'arcs: topic [message type], one arrow per topic',
                       BODY, color='#444444'))
    when = graph.get('sim_time')
    provenance = (f'arcs and topics captured from the running ROS graph by '
                  f'/{graph.get("captured_by", "?")}'
                  + (f' at t = {when:.1f} s' if isinstance(when, (int, float)) else '')
                  + (f' ({graph["mode"]} mode)' if graph.get('mode') else '')
                  + '; states, variables, inputs, outputs and parameters read from the '
                    'machine modules (apds_ros2/report/diagram.py)')
    shapes.append(Text(margin, ly + 26, provenance, SMALL, color='#666666'))
    width = max(apds_x + apds_w, margin + text_width(provenance, SMALL)) + margin
    return Drawing(width=math.ceil(width), height=math.ceil(ly + 44), shapes=shapes)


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
            out.append(f'<polyline points="{_points(_shaft(s.points))}" fill="none" '
                       f'stroke="{s.color}" stroke-width="{s.width}"{dash}/>')
            out.append(f'<polygon points="{_points(_arrow_head(*s.points[-2:]))}" '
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
            xs, ys = zip(*_shaft(s.points), strict=True)
            ax.plot(xs, ys, color=s.color, linewidth=s.width * pt,
                    linestyle=(0, (5, 3)) if s.dash else '-', zorder=z,
                    solid_capstyle='butt')
            ax.add_patch(Polygon(_arrow_head(*s.points[-2:]), closed=True, facecolor=s.color,
                                 edgecolor='none', zorder=z))
    fig.savefig(path, dpi=dpi, facecolor='white', metadata={'Software': None})
    return path


def write(graph: Mapping[str, Any], out: Path, stem: str = 'diagram') -> list[Path]:
    """diagram.svg and diagram.png for ``graph`` in ``out``."""
    drawing = layout(graph)
    svg_path = out / f'{stem}.svg'
    svg_path.write_text(svg(drawing))
    return [svg_path, write_png(drawing, out / f'{stem}.png')]
