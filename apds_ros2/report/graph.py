"""The running system's ROS graph, as the rclpy graph API reports it (saved as graph.json).

``capture(node)`` asks one node of the system for every node it can see and, per node, the
topics it publishes and subscribes to and the services it offers, leaving out what every ROS
node has (/rosout, /parameter_events, lifecycle and parameter services). The edges are derived
from that: one per (topic, publisher node, subscriber node). ``GraphCapture`` does it once
during a run, from the demo's progress callback, as soon as the lifecycle manager reports the
APDS active and every expected node is visible.

The diagram (``apds_ros2.report.diagram``) draws its arcs from this file, so the picture shows
the wiring the nodes really had, not a list somebody wrote down.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from typing import TYPE_CHECKING, Any

from rclpy.node import Node

from apds_ros2 import constants as c

if TYPE_CHECKING:
    from apds_ros2.system.bringup import ApdsSystem

FORMAT = 'apds-graph/1'

# The nodes of the composition and the machine (diagram box) each belongs to.
MACHINE_OF: dict[str, str] = {
    c.AGV_NODE: 'AGV',
    c.SS_FCFS_NODE: 'SS',
    c.SS_EDF_NODE: 'SS',
    c.DS_NODE: 'DS',
    c.MANAGER_NODE: 'MANAGER',
    c.SIM_NODE: 'ECS',
    c.BRIDGE_NODE: 'ECS',
}
EXPECTED_NODES = (c.AGV_NODE, c.SS_FCFS_NODE, c.SS_EDF_NODE, c.DS_NODE, c.MANAGER_NODE,
                  c.SIM_NODE)

# What every node has, whatever it does: not part of the composition.
INFRASTRUCTURE_TOPICS = frozenset({'/rosout', '/parameter_events'})
INFRASTRUCTURE_TOPIC_SUFFIXES = ('/transition_event',)
INFRASTRUCTURE_SERVICE_SUFFIXES = (
    # rclpy parameter services
    '/describe_parameters', '/get_parameter_types', '/get_parameters', '/list_parameters',
    '/set_parameters', '/set_parameters_atomically', '/get_type_description',
    # lifecycle services
    '/change_state', '/get_state', '/get_available_states', '/get_available_transitions',
    '/get_transition_graph',
)

# Topics of the lockstep barrier (docs/lockstep.md): the composition's clock, not its data.
LOCKSTEP_TOPICS = frozenset({c.TICK, c.ACK, c.SS_READY})


def is_infrastructure_topic(name: str) -> bool:
    return name in INFRASTRUCTURE_TOPICS or name.endswith(INFRASTRUCTURE_TOPIC_SUFFIXES)


def is_infrastructure_service(name: str) -> bool:
    return name.endswith(INFRASTRUCTURE_SERVICE_SUFFIXES)


def _entries(pairs: Iterable[tuple[str, list[str]]], keep: Any) -> list[dict[str, Any]]:
    return sorted(({'name': name, 'types': sorted(types)} for name, types in pairs if keep(name)),
                  key=lambda e: e['name'])


def _full_name(name: str, namespace: str) -> str:
    return (namespace.rstrip('/') + '/' + name) if namespace not in ('', '/') else '/' + name


def capture(node: Node, names: Iterable[str] | None = None) -> dict[str, Any]:
    """The graph as ``node`` sees it now; only the nodes named in ``names`` (default: the
    APDS and ECS nodes of ``MACHINE_OF``) are described, the others only listed."""
    wanted = set(MACHINE_OF if names is None else names)
    nodes: list[dict[str, Any]] = []
    others: list[str] = []
    seen: set[tuple[str, str]] = set()
    for name, namespace in sorted(node.get_node_names_and_namespaces()):
        if (name, namespace) in seen:
            continue
        seen.add((name, namespace))
        if name not in wanted:
            others.append(_full_name(name, namespace))
            continue
        pubs = node.get_publisher_names_and_types_by_node(name, namespace)
        subs = node.get_subscriber_names_and_types_by_node(name, namespace)
        srvs = node.get_service_names_and_types_by_node(name, namespace)
        nodes.append({
            'name': name,
            'namespace': namespace,
            'machine': MACHINE_OF.get(name, ''),
            'publishes': _entries(pubs, lambda t: not is_infrastructure_topic(t)),
            'subscribes': _entries(subs, lambda t: not is_infrastructure_topic(t)),
            'services': _entries(srvs, lambda s: not is_infrastructure_service(s)),
        })
    return {'format': FORMAT, 'captured_by': node.get_name(), 'nodes': nodes,
            'other_nodes': others, 'edges': edges(nodes)}


def edges(nodes: Iterable[Mapping[str, Any]]) -> list[dict[str, Any]]:
    """One edge per topic and (publisher, subscriber) pair of distinct nodes."""
    nodes = list(nodes)
    out = []
    for pub in nodes:
        for topic in pub['publishes']:
            for sub in nodes:
                if sub['name'] == pub['name'] and sub['namespace'] == pub['namespace']:
                    continue
                for entry in sub['subscribes']:
                    if entry['name'] == topic['name']:
                        types = sorted(set(topic['types']) | set(entry['types']))
                        out.append({'topic': topic['name'], 'types': types,
                                    'from': pub['name'], 'to': sub['name'],
                                    'lockstep': topic['name'] in LOCKSTEP_TOPICS})
    return sorted(out, key=lambda e: (e['topic'], e['from'], e['to']))


def missing(graph: Mapping[str, Any], expected: Iterable[str] = EXPECTED_NODES) -> list[str]:
    """Expected nodes the graph does not describe."""
    have = {n['name'] for n in graph['nodes']}
    return [n for n in expected if n not in have]


class GraphCapture:
    """Captures the graph of a running ``ApdsSystem`` once, from a progress callback.

    ``offer(system)`` does nothing until the lifecycle manager is active; then it captures,
    and keeps the capture once every expected node (``EXPECTED_NODES``, without the simulator
    when the system has none) is in it, retrying on later calls otherwise (discovery of nodes
    in other processes takes a moment). ``graph`` is the last capture, complete or not.
    """

    def __init__(self, attempts: int = 20) -> None:
        self.graph: dict[str, Any] | None = None
        self.complete = False
        self._attempts = attempts

    def offer(self, system: ApdsSystem) -> None:
        if self.complete or self._attempts <= 0 or not system.manager.active:
            return
        self._attempts -= 1
        graph = capture(system.manager)
        world = system.sim.world if system.sim is not None else None
        if world is not None:
            graph['sim_time'] = world.time
        graph['mode'] = system.options.mode
        self.graph = graph
        expected = [n for n in EXPECTED_NODES if system.sim is not None or n != c.SIM_NODE]
        self.complete = not missing(graph, expected)
