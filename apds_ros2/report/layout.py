"""The composition diagram's geometry: the machines (``report.composition``) and the graph's
arcs placed as shapes on a pixel grid -- the ECS box on the left, the APDS box on the right
with the SS, DS, AGV and lifecycle manager stacked inside it, one arrow per topic.

Only positions are decided here; ``report.diagram`` draws the result as SVG and PNG.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

from apds_ros2 import constants as c
from apds_ros2.report.composition import (
    BARRIER_TOPICS,
    CLOCK_TOPICS,
    Arc,
    MachineInfo,
    arcs,
    box_of,
    machines,
    topics_of,
    unconnected,
)
from apds_ros2.report.shapes import (
    ARROW_SPACING,
    BODY,
    BOX,
    CHAR,
    COLOURS,
    LINE,
    PAD,
    SMALL,
    SMALL_LINE,
    TITLE,
    Arrow,
    Box,
    Drawing,
    Rect,
    Text,
    text_width,
    wrap,
)

ORDER = ('SS', 'DS', 'AGV', 'MANAGER')    # top to bottom inside the APDS box
MARGIN = 20.0
ECS_X, ECS_W = MARGIN, 430.0
APDS_X = ECS_X + ECS_W + 470.0
COL_X, COL_W = APDS_X + 24, 1000.0     # the column of machine boxes inside the APDS box
TOP = 74.0
LANE = 26.0                            # between the lanes of arcs round the right-hand side

Pairs = dict[tuple[str, str], list[Arc]]
ClockRow = tuple[float, str, str, str, list[str]]


def _topic_list(topics: Mapping[str, str], lonely: Iterable[str] = ()) -> list[str]:
    lonely = set(lonely)
    return [t + (' (no subscriber)' if t in lonely else '') for t in sorted(topics)]


def _box_nodes(graph: Mapping[str, Any], machine: str) -> list[str]:
    return sorted({n['name'] for n in graph['nodes'] if box_of(n) == machine})


def _manager_rows(b: Box) -> None:
    b.title('lifecycle manager (not a state machine)',
            f'node /{c.MANAGER_NODE} · apds_ros2/manager/node.py')
    b.rows('role', ['configures and activates agv, ss_fcfs, ss_edf and ds in order;',
                    'keeps the SS that /algorithm names active and the other inactive,',
                    'handing the waiting packages over on a switch'], sep=' ')


def _node_boxes(b: Box, nodes: Sequence[tuple[str, str]]) -> None:
    """One dashed box per node of a machine with several (the SS's FCFS and EDF nodes)."""
    b.gap(6)
    w = (b.w - 2 * PAD - 16) / len(nodes)
    chars = int((w - 20) / (CHAR * SMALL))
    described = [(node, wrap(what.split(' '), chars, sep=' ')) for node, what in nodes]
    h = 26 + SMALL_LINE * max(len(lines) for _, lines in described)
    for i, (node, lines) in enumerate(described):
        x = b.x + PAD + i * (w + 16)
        b.shapes.append(Rect(x, b.cursor, w, h, stroke='#2b4c6f', dash=True, width=1.2,
                             radius=4))
        b.shapes.append(Text(x + 10, b.cursor + 18, f'node /{node}', BODY, 'bold'))
        for j, line in enumerate(lines):
            b.shapes.append(Text(x + 10, b.cursor + 36 + j * SMALL_LINE, line, SMALL,
                                 color='#333333'))
    b.gap(h + 6)


def _machine_rows(b: Box, m: MachineInfo, nodes: Sequence[str]) -> None:
    b.title(m.title, f'node{"s" if len(nodes) != 1 else ""} '
                     f'{", ".join("/" + n for n in nodes) or "(not running)"} · {m.module}')
    b.states(m.states, m.initial)
    if m.nodes:
        _node_boxes(b, m.nodes)
    b.rows('variables', m.variables)
    b.rows('inputs', m.inputs)
    b.rows('outputs', m.outputs)
    b.rows('parameters', m.parameters, color='#555555')


def _topic_rows(b: Box, graph: Mapping[str, Any], k: str) -> None:
    """A box's topics in and out (clock and barrier topics apart), and its services."""
    sub = topics_of(graph, k)
    lonely = unconnected(graph, k)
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


def _apds_boxes(graph: Mapping[str, Any], infos: Mapping[str, MachineInfo],
                ecs_arcs: Mapping[str, list[Arc]],
                between: Pairs) -> tuple[list[Any], dict[str, Rect]]:
    """The APDS's boxes, top to bottom; their shapes and their rectangles by machine."""
    shapes: list[Any] = []
    rects: dict[str, Rect] = {}
    y = TOP + 40
    for k in ORDER:
        if k != 'MANAGER' and k not in infos:
            continue
        b = Box(COL_X, y, COL_W)
        if k == 'MANAGER':
            _manager_rows(b)
        else:
            _machine_rows(b, infos[k], _box_nodes(graph, k))
        _topic_rows(b, graph, k)
        n_arrows = len(ecs_arcs.get(k, []))
        style = BOX['MANAGER'] if k == 'MANAGER' else BOX['machine']
        rect = b.close(n_arrows * ARROW_SPACING + 2 * PAD, stroke=style[1], fill=style[0],
                       dash=k == 'MANAGER', width=1.5 if k == 'MANAGER' else 2.2)
        rects[k] = rect
        shapes += b.shapes
        following = ORDER[ORDER.index(k) + 1] if k != ORDER[-1] else None
        y = rect.y + rect.h + (66 if between.get((k, following)) else 40)
    return shapes, rects


def _clock_rows(all_arcs: Sequence[Arc], below: float) -> tuple[list[ClockRow], float]:
    """The clock and the barrier, ECS <-> the APDS box as a whole, one row each from
    ``below`` down: (y, topic, type, 'in'/'out', nodes); and the y under the last."""
    clock: dict[tuple[str, str], dict[str, Any]] = {}
    for a in all_arcs:
        if a.kind == 'data':
            continue
        way = 'in' if a.src == 'ECS' else 'out'
        entry = clock.setdefault((way, a.topic), {'type': a.type, 'nodes': set()})
        entry['nodes'].update(a.dst_nodes if way == 'in' else a.src_nodes)
    y = below
    rows = []
    for (way, topic), entry in sorted(clock.items()):
        rows.append((y, topic, entry['type'], way, sorted(entry['nodes'])))
        y += ARROW_SPACING + 8
    return rows, y


def _ecs_box(graph: Mapping[str, Any], all_arcs: Sequence[Arc],
             min_height: float) -> tuple[list[Any], Rect]:
    """The ECS box: what the simulator publishes, subscribes to and serves."""
    ecs = Box(ECS_X, TOP, ECS_W)
    ecs_nodes = sorted(n['name'] for n in graph['nodes'] if box_of(n) == 'ECS')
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
    rect = ecs.close(min_height, stroke=BOX['ECS'][1], fill=BOX['ECS'][0], width=2.8)
    return ecs.shapes, rect


def _ecs_arrows(graph: Mapping[str, Any], ecs_arcs: dict[str, list[Arc]],
                rects: Mapping[str, Rect]) -> list[Any]:
    """Arcs between the ECS and each box: horizontal, one per topic."""
    shapes: list[Any] = []
    x0, x1 = ECS_X + ECS_W, COL_X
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
            box_nodes = {n['name'] for n in graph['nodes'] if box_of(n) == k}
            label = a.label + (f'  ({", ".join(nodes)} only)' if set(nodes) < box_nodes else '')
            shapes.append(Text(x0 + 12, ay - 5, label, SMALL, color=colour))
    return shapes


def _neighbour_arrows(between: Pairs, rects: Mapping[str, Rect]) -> list[Any]:
    """Arcs between neighbouring boxes: vertical, labelled beside the arrow."""
    shapes: list[Any] = []
    for (u, v), arc_list in between.items():
        if u not in rects or v not in rects or not arc_list:
            continue
        upper, lower = rects[u], rects[v]
        step = COL_W * 0.55 / max(len(arc_list), 1)
        for i, a in enumerate(sorted(arc_list, key=lambda a: (a.src != u, a.topic))):
            ax = COL_X + COL_W * 0.38 + i * step
            y_top, y_bottom = upper.y + upper.h, lower.y
            down = a.src == u
            pts = ((ax, y_top), (ax, y_bottom)) if down else ((ax, y_bottom), (ax, y_top))
            shapes.append(Arrow(pts, COLOURS['internal'], width=2.0))
            mid = (y_top + y_bottom) / 2
            shapes.append(Text(ax + 9, mid - 3, a.topic, BODY, 'bold', color=COLOURS['internal']))
            shapes.append(Text(ax + 9, mid + 13, a.type, SMALL, color=COLOURS['internal']))
    return shapes


def _far_arrows(far: Sequence[Arc], lane_x: Mapping[tuple[str, str], float],
                rects: Mapping[str, Rect]) -> list[Any]:
    """Arcs between boxes further apart: round the right-hand side, one lane per pair."""
    shapes: list[Any] = []
    for i, a in enumerate(far):
        src, dst = rects[a.src], rects[a.dst]
        lx = lane_x[(a.src, a.dst)]
        ys = src.y + src.h - 24 - 10 * i
        yd = dst.y + dst.h / 2
        shapes.append(Arrow(((src.x + src.w, ys), (lx, ys), (lx, yd), (dst.x + dst.w, yd)),
                            COLOURS['internal'], width=1.6))
        shapes.append(Text(lx + 5, (ys + yd) / 2, a.label, SMALL, color=COLOURS['internal'],
                           anchor='middle', rotate=90))
    return shapes


def _clock_arrows(rows: Sequence[ClockRow]) -> list[Any]:
    """The clock and barrier arcs, dashed, between the ECS and the APDS box's edge."""
    shapes: list[Any] = []
    x0 = ECS_X + ECS_W
    for ay, topic, msg_type, way, nodes in rows:
        pts = ((x0, ay), (APDS_X, ay)) if way == 'in' else ((APDS_X, ay), (x0, ay))
        shapes.append(Arrow(pts, COLOURS['clock'], width=1.6, dash=True))
        shapes.append(Text(x0 + 12, ay - 5, f'{topic}  [{msg_type}]', SMALL,
                           color=COLOURS['clock']))
        what = ('the clock: one reaction of every machine per 0.1 s step'
                if topic == c.TICK else
                'lockstep barrier: each node acks the step it reacted to'
                if topic == c.ACK else 'the clock')
        shapes.append(Text(APDS_X + 14, ay - 5, f'{"to" if way == "in" else "from"} '
                           f'{", ".join(nodes)}', SMALL, color='#555555'))
        shapes.append(Text(APDS_X + 14, ay + 11, what, SMALL, color='#555555'))
    return shapes


def _legend(ly: float) -> list[Any]:
    shapes: list[Any] = []
    lx = MARGIN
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
    return shapes


def _provenance(graph: Mapping[str, Any]) -> str:
    when = graph.get('sim_time')
    return (f'arcs and topics captured from the running ROS graph by '
            f'/{graph.get("captured_by", "?")}'
            + (f' at t = {when:.1f} s' if isinstance(when, (int, float)) else '')
            + (f' ({graph["mode"]} mode)' if graph.get('mode') else '')
            + '; states, variables, inputs, outputs and parameters read from the '
              'machine modules (apds_ros2/report/diagram.py)')


def layout(graph: Mapping[str, Any], infos: Sequence[MachineInfo] | None = None) -> Drawing:
    """The whole picture for ``graph`` (graph.json's content)."""
    by_key = {m.key: m for m in (infos or machines())}
    all_arcs = arcs(graph)
    far = [a for a in all_arcs if a.kind == 'data' and 'ECS' not in (a.src, a.dst)
           and abs(ORDER.index(a.src) - ORDER.index(a.dst)) > 1]
    lanes = sorted({(a.src, a.dst) for a in far})
    lane_x = {pair: COL_X + COL_W + 24 + LANE * i for i, pair in enumerate(lanes)}
    apds_w = COL_W + 48 + LANE * len(lanes)
    ecs_arcs = {k: [a for a in all_arcs if a.kind == 'data' and 'ECS' in (a.src, a.dst)
                    and k in (a.src, a.dst)] for k in ORDER}
    for k in ecs_arcs:      # ECS -> box first, then box -> ECS
        ecs_arcs[k].sort(key=lambda a: (a.src != 'ECS', a.topic))
    between = {(u, v): [a for a in all_arcs if a.kind == 'data' and {a.src, a.dst} == {u, v}]
               for u, v in itertools.pairwise(ORDER)}

    boxes, rects = _apds_boxes(graph, by_key, ecs_arcs, between)
    last = rects[ORDER[-1]]
    clock_rows, bottom = _clock_rows(all_arcs, last.y + last.h + 40)
    apds_h = bottom - TOP + 10
    ecs_shapes, ecs_rect = _ecs_box(graph, all_arcs, apds_h)
    shapes: list[Any] = [
        Rect(APDS_X, TOP, apds_w, max(apds_h, ecs_rect.h), stroke=BOX['APDS'][1],
             fill=BOX['APDS'][0], width=2.8, radius=12),
        Text(APDS_X + 16, TOP + 27, 'APDS: automated package delivery service (composition '
             'of the AGV, SS and DS machines)', TITLE, 'bold', color=BOX['APDS'][1],
             mono=False),
        Text(MARGIN, 34, 'APDS composition machine: the AGV, SS and DS state machines, their '
             'interconnections, and the ECS', 22, 'bold', mono=False),
        *boxes, *ecs_shapes]
    shapes += _ecs_arrows(graph, ecs_arcs, rects)
    shapes += _neighbour_arrows(between, rects)
    shapes += _far_arrows(far, lane_x, rects)
    shapes += _clock_arrows(clock_rows)
    height = max(ecs_rect.y + ecs_rect.h, TOP + apds_h)
    ly = height + 34
    shapes += _legend(ly)
    provenance = _provenance(graph)
    shapes.append(Text(MARGIN, ly + 26, provenance, SMALL, color='#666666'))
    width = max(APDS_X + apds_w, MARGIN + text_width(provenance, SMALL)) + MARGIN
    return Drawing(width=math.ceil(width), height=math.ceil(ly + 44), shapes=shapes)
