"""Test nodes: a listener that records what it hears, a driver that publishes what it is
given. QoS per topic from apds_ros2.qos, as the nodes under test use."""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Mapping
from typing import Any

from rclpy.context import Context
from rclpy.node import Node
from rclpy.publisher import Publisher

from apds_ros2.qos import qos_for


class Listener(Node):
    """Records every message on ``topics`` (topic -> message type), in arrival order."""

    def __init__(self, context: Context, topics: Mapping[str, Any],
                 name: str = 'kit_listener') -> None:
        super().__init__(name, context=context)
        self.lock = threading.RLock()
        self.got: dict[str, list[Any]] = {}
        for topic, msg_type in topics.items():
            self.got[topic] = []
            self.create_subscription(msg_type, topic, lambda m, t=topic: self._got(t, m),
                                     qos_for(topic))

    def _got(self, topic: str, msg: Any) -> None:
        with self.lock:
            self.got[topic].append(msg)

    def messages(self, topic: str) -> list[Any]:
        """What came on ``topic`` so far (a copy)."""
        with self.lock:
            return list(self.got[topic])

    def values(self, topic: str) -> list[Any]:
        """The ``data`` of each message on ``topic`` (std_msgs)."""
        return [m.data for m in self.messages(topic)]

    def wait_for(self, predicate: Callable[[dict[str, list[Any]]], Any],
                 timeout: float = 10.0) -> Any:
        """The first truthy ``predicate(got)`` (evaluated under the lock) within ``timeout``."""
        end = time.monotonic() + timeout
        while True:
            with self.lock:
                value = predicate(self.got)
                counts = {t: len(v) for t, v in self.got.items()}
            if value:
                return value
            if time.monotonic() >= end:
                raise AssertionError(f'timed out ({timeout:g} s); got counts {counts}')
            time.sleep(0.01)


class Driver(Node):
    """Publishes on ``topics`` (topic -> message type) what the test gives it."""

    def __init__(self, context: Context, topics: Mapping[str, Any],
                 name: str = 'kit_driver') -> None:
        super().__init__(name, context=context)
        self.pubs: dict[str, Publisher] = {
            topic: self.create_publisher(msg_type, topic, qos_for(topic))
            for topic, msg_type in topics.items()}

    def publish(self, topic: str, msg: Any) -> None:
        self.pubs[topic].publish(msg)

    def matched(self, topic: str) -> bool:
        """Whether some subscriber of ``topic`` is matched (so a message is not lost)."""
        return self.pubs[topic].get_subscription_count() > 0
