"""What the composition diagram shows, before any geometry: each machine as its pure module
defines it, and each arc as the running system's graph (graph.json) wires it.

Nothing here is a hand-kept list: states, variables, inputs, outputs and parameters come
from the ``Mode``/``SsMode``/``Phase`` enums and the state, input, output and parameter
dataclasses; every arc and every topic of a box from the captured graph
(``apds_ros2.report.graph``).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from enum import Enum
from typing import Any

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


def _dataclass_machine(key: str, title: str, module: Any, modes: type[Enum], initial: Enum,
                       state: tuple[type, str], inputs: type, outputs: type,
                       params: Any) -> MachineInfo:
    """A machine whose state is a dataclass (``state``: the class and its mode field, which
    the box shows as states, not as a variable): the DS and the AGV share this shape, the SS
    (an object with properties) does not."""
    state_cls, mode_field = state
    return MachineInfo(key=key, title=title, module=_module_path(module),
                       states=tuple(m.value for m in modes), initial=initial.value,
                       variables=_fields(state_cls, skip=(mode_field,)),
                       inputs=_fields(inputs), outputs=_fields(outputs),
                       parameters=_defaults(params))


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
        _dataclass_machine('DS', 'DS: delivery service state machine', ds, ds.Phase,
                           ds.DsState().phase, (ds.DsState, 'phase'), ds.DsInputs, ds.DsOutputs,
                           ds.DsParams()),
        _dataclass_machine('AGV', 'AGV: automated guided vehicle state machine', agv, agv.Mode,
                           agv.initial_state().mode, (agv.AgvState, 'mode'),
                           agv.AgvInputs, agv.AgvOutputs, agv.AgvParams()),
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


def box_of(node: Mapping[str, Any]) -> str:
    """The box a graph node is drawn in: 'ECS', 'AGV', 'SS', 'DS', 'MANAGER' or ''."""
    return node.get('machine') or MACHINE_OF.get(node['name'], '')


def arcs(graph: Mapping[str, Any]) -> list[Arc]:
    """The graph's edges grouped by (topic, source box, destination box)."""
    box = {n['name']: box_of(n) for n in graph['nodes']}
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
        if box_of(n) != machine:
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
