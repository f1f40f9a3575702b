"""The recorder node ``apds_recorder``: every topic of the graph into a rosbag2 (MCAP) bag, as
``ros2 bag record -a -s mcap --use-sim-time`` would (docs/recording.md; the bag's layout is
the bag contract of issue 15).

A plain rclpy node, not lifecycle-managed and not a lockstep member: it must never hold a
step back. It finds the topics with a publisher every ``discovery_period`` wall s, subscribes
to each with raw=True (the CDR bytes as published) and the topic's QoS (apds_ros2/qos.py:
transient_local where latched, so /request and /ecs/results arrive however late), and hands
each message to the bag writer's queue stamped with the simulation time of the latest /clock
(0 before the first). The writer (writer.py) hands them in batches to a process of its own
(child.py), which owns the disk; the timer flushes what waits.

Once the lifecycle manager says the APDS is active (its ~/is_active), the graph is captured
(apds_ros2.report.graph) into the bag's custom_data, as the demo captures graph.json.
"""

from __future__ import annotations

import importlib
import json
import struct
import sys
from typing import Any

import rclpy
from rcl_interfaces.msg import ParameterDescriptor, ParameterType
from rclpy.node import Node
from rclpy.parameter import Parameter
from std_srvs.srv import Trigger

from apds_ros2 import constants as c
from apds_ros2.node_support import declare, run_node
from apds_ros2.qos import qos_for
from apds_ros2.record.definitions import DefinitionError, Definitions
from apds_ros2.record.writer import BagWriter

GRAPH_ATTEMPTS = 20        # captures tried until every expected node is in the graph


def _clock_ns(data: bytes) -> int | None:
    """rosgraph_msgs/Clock's time in ns from its CDR bytes (4-byte encapsulation header, then
    int32 sec and uint32 nanosec in the header's byte order)."""
    if len(data) < 12:
        return None
    sec, nanosec = struct.unpack('<iI' if data[1] & 1 else '>iI', data[4:12])
    return sec * 1_000_000_000 + nanosec


def message_class(msgtype: str) -> type:
    """The generated class of 'pkg/msg/Type'."""
    package, folder, name = msgtype.split('/')
    return getattr(importlib.import_module(f'{package}.{folder}'), name)


class RecorderNode(Node):
    """Records the graph's topics into a bag; see the module docstring."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(c.RECORDER_NODE, **kwargs)
        bag = declare(self, 'bag', '', 'the bag folder to write (must not exist yet)')
        # Declared by type: an empty list has none (it reads as None, from a file too).
        self._only = set(self.declare_parameter('topics', Parameter.Type.STRING_ARRAY, (
            ParameterDescriptor(name='topics', type=ParameterType.PARAMETER_STRING_ARRAY,
                                description='topics to record; empty: every topic with a '
                                            'publisher'))).value or ())
        period = declare(self, 'discovery_period', 0.1,
                         'wall s between looks for new topics', low=0.01)
        limit = declare(self, 'queue_limit', 50_000,
                        'messages waiting for the disk at most before the recording stops')
        self._run = declare(self, 'run', '{}', "the run's options (JSON), for the bag's "
                            'apds.run: what a report needs to compute the optimum beside it')
        self.stamp_ns = 0
        self.results_heard = False
        self._graph_attempts = GRAPH_ATTEMPTS
        self._graph_pending = False
        self._graph_done = False
        self._definitions = Definitions()
        self._skipped: set[str] = set()
        self._subs: dict[str, Any] = {}
        self.writer = BagWriter(bag, queue_limit=int(limit), log=self._say)
        self.writer.custom_data['apds.run'] = self._run
        self._active = self.create_client(Trigger, c.under(c.MANAGER_NODE, c.IS_ACTIVE))
        self._discover()
        self._timer = self.create_timer(float(period), self._tick)
        self.get_logger().info(f'recording into {bag}')

    def _say(self, level: str, text: str) -> None:
        getattr(self.get_logger(), level)(text)

    # --- topics ----------------------------------------------------------------------------
    def _tick(self) -> None:
        if self.writer.closed:
            return
        self.writer.flush()
        self._discover()
        self._look_at_graph()

    def _discover(self) -> None:
        for topic, types in self.get_topic_names_and_types():
            if topic in self._subs or topic in self._skipped:
                continue
            if self._only and topic not in self._only and topic != c.CLOCK:
                continue
            if not self.count_publishers(topic):
                continue
            self._subscribe(topic, types)

    def _subscribe(self, topic: str, types: list[str]) -> None:
        msgtype = types[0]
        if len(types) > 1:
            self.get_logger().warning(f'{topic} has types {types}: recording {msgtype}')
        try:
            definition = self._definitions.get(msgtype)
            cls = message_class(msgtype)
        except (DefinitionError, ImportError, AttributeError, ValueError) as exc:
            self._skipped.add(topic)
            self.get_logger().warning(f'not recording {topic} ({msgtype}): {exc}')
            return
        qos = qos_for(topic)
        record = not self._only or topic in self._only
        if record:
            self.writer.add_topic(topic, definition, qos)
        put = self.writer.put
        if topic == c.CLOCK:
            def on_clock(data: bytes) -> None:
                ns = _clock_ns(data)
                if ns is not None:
                    self.stamp_ns = ns
                if record:
                    put(topic, self.stamp_ns, data)
            callback = on_clock
        elif topic == c.RESULTS:
            def on_results(data: bytes) -> None:
                self.results_heard = True
                put(topic, self.stamp_ns, data)
            callback = on_results
        else:
            def callback(data: bytes) -> None:
                put(topic, self.stamp_ns, data)
        self._subs[topic] = self.create_subscription(cls, topic, callback, qos, raw=True)

    @property
    def topics(self) -> list[str]:
        """The topics subscribed to so far."""
        return sorted(self._subs)

    # --- the graph ---------------------------------------------------------------------------
    def _look_at_graph(self) -> None:
        if self._graph_done or self._graph_pending or not self._active.service_is_ready():
            return
        self._graph_pending = True
        self._active.call_async(Trigger.Request()).add_done_callback(self._on_active)

    def _on_active(self, future: Any) -> None:
        self._graph_pending = False
        answer = future.result() if not future.cancelled() else None
        if answer is None or not answer.success or self.writer.closed:
            return
        from apds_ros2.report.graph import capture, missing
        graph = capture(self)
        graph['sim_time'] = round(self.stamp_ns / 1e9, 3)
        try:
            graph['mode'] = json.loads(self._run).get('mode', '')
        except (ValueError, AttributeError):
            graph['mode'] = ''
        self.writer.custom_data['apds.graph'] = json.dumps(graph, indent=1,
                                                           sort_keys=True) + '\n'
        self._graph_attempts -= 1
        self._graph_done = not missing(graph) or self._graph_attempts <= 0

    # --- the end ---------------------------------------------------------------------------
    def close(self) -> bool:
        """Stop recording and close the bag: True when it is whole (writer.close)."""
        if self.writer.closed:
            return self.writer.path.is_dir()
        for sub in self._subs.values():
            self.destroy_subscription(sub)
        self._subs.clear()
        whole = self.writer.close()
        w = self.writer
        self.get_logger().info(
            f'bag {w.path}: {w.written} messages' + (
                f', {w.dropped} dropped ({w.stopped})' if w.stopped else '')
            if whole else f'bag {w.path}: removed')
        return whole

    def destroy_node(self) -> None:
        self.close()
        super().destroy_node()


def _make_node() -> RecorderNode:
    try:
        return RecorderNode()
    except ValueError as exc:              # the bag folder exists, or cannot be made
        rclpy.logging.get_logger(c.RECORDER_NODE).fatal(str(exc))
        raise SystemExit(2) from exc


def main(args: list[str] | None = None) -> None:
    """Record until Ctrl-C, then close the bag (parameters: config/apds_recorder.yaml)."""
    run_node(_make_node, args)


if __name__ == '__main__':
    main(sys.argv)
