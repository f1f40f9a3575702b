"""node_support.destroy_node: a destroyed lifecycle node leaves no lifecycle services behind
(rclpy 7.1's destroy_node alone does), so a respawned node has no ghost beside it."""

from __future__ import annotations

import time

import pytest
from rclpy.lifecycle import LifecycleNode
from rclpy.node import Node

from apds_ros2.node_support import destroy_node

pytestmark = pytest.mark.graph

LIFECYCLE_SERVICES = ('get_state', 'change_state', 'get_available_states',
                      'get_available_transitions', 'get_transition_graph')


def _services(observer: Node, name: str) -> set[str]:
    return {s.rsplit('/', 1)[1] for s, _ in observer.get_service_names_and_types()
            if s.startswith(f'/{name}/')}


def _settle(observer: Node, name: str, want_present: bool, timeout: float = 10.0) -> set[str]:
    give_up = time.monotonic() + timeout
    while True:
        found = _services(observer, name) & set(LIFECYCLE_SERVICES)
        if bool(found) == want_present or time.monotonic() > give_up:
            return found
        time.sleep(0.05)


def test_destroy_node_takes_the_lifecycle_services_along(context):
    observer = Node('ghost_observer', context=context)
    node = LifecycleNode('ghost_candidate', context=context)
    try:
        assert _settle(observer, 'ghost_candidate', True) == set(LIFECYCLE_SERVICES)
        destroy_node(node)
        assert _settle(observer, 'ghost_candidate', False) == set()
    finally:
        observer.destroy_node()
