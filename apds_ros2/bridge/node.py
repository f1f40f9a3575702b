"""``RosShimBridgeNode``: the project's APDS drives a ros_shim (HTTP) simulator, unchanged.

Simulator -> APDS: the worker (``apds_ros2.bridge.link.ShimLink``) polls the simulator's
topics; this node re-publishes each new step as the project's ROS 2 topics: /AGVxPosition,
/AGVyPosition, /AGVanglePosition and /AVGanglePosition (from whichever spelling the simulator
serves), /displacement, /request (List of Dictionary -> PackageQueue, on change and every
``request_period``), /algorithm (on change), then /time, last, as the project's simulator
orders a step.

Refusals (a value the bridge would not hand over, a post it would not make) are logged and
published on /apds/events (SimEvent KIND_REFUSED, as the lifecycle manager's refusals), so
whoever watches the APDS sees why a value did not arrive.

APDS -> simulator: /AGVxVelocity, /AGVyVelocity, /AGVangularVelocity (Float64), /pickup
(PickupRequest -> {"id": ...}) and /delivered (DeliveryReport -> {"id": ..., "time": ...}) are
queued for the worker, which posts them.

Threads: HTTP I/O happens only on the worker thread (blocking calls with short timeouts); this
node's callbacks and its drain timer (``drain_period``) run on the executor and never wait
for the network. A timer rather than a guard condition because rclpy's EventsExecutor has no
guard conditions.

Run the bridge and the APDS in a ROS domain of their own: the simulator's side of the bridge
is HTTP, and a project simulator in the same domain would see its topics twice.
"""

from __future__ import annotations

import math
import sys
import time
from typing import Any

from rclpy.node import Node
from std_msgs.msg import Float64, String

from apds_interfaces.msg import (
    DeliveryReport,
    PackageQueue,
    PackageRequest,
    PickupRequest,
    SimEvent,
)
from apds_ros2 import constants as c
from apds_ros2.bridge.link import Frame, ShimLink
from apds_ros2.node_support import declare, run_node
from apds_ros2.qos import EVENT, qos_for
from apds_ros2.track.geometry import default_track


class RosShimBridgeNode(Node):
    """Bridges a ros_shim-protocol simulator at ``url`` to the project's ROS 2 topics."""

    def __init__(self, *, url: str | None = None, **kwargs: Any) -> None:
        super().__init__(c.BRIDGE_NODE, **kwargs)
        url_param = declare(self, 'url', c.SHIM_URL, 'The ros_shim simulator, http://host:port')
        self.url = url if url is not None else url_param
        poll = declare(self, 'poll_period', 0.005,
                       'Wall seconds between GET /time polls (a new step triggers the rest).',
                       low=0.0)
        timeout = declare(self, 'timeout', 0.5, 'Wall seconds an HTTP request may take.',
                          low=0.01)
        b0 = declare(self, 'backoff_initial', 0.1, 'First reconnect delay, s.', low=0.001)
        b1 = declare(self, 'backoff_max', 5.0, 'Longest reconnect delay, s.', low=0.001)
        settle = declare(self, 'settle_period', 0.5,
                         'Wall seconds between handing over /algorithm and /request on '
                         '(re)connecting and the first /time.', low=0.0)
        drain = declare(self, 'drain_period', 0.002,
                        'Wall seconds between drains of the worker\'s inbox.', low=1e-4)
        self.request_period = declare(self, 'request_period', 1.0,
                                      'Wall seconds between re-publications of an unchanged '
                                      '/request.', low=0.01)
        self.link = ShimLink(self.url, track=default_track(), poll_period=poll, timeout=timeout,
                             backoff_initial=b0, backoff_max=max(b0, b1),
                             settle_period=settle, log=self._log)
        outputs = [(Float64, t) for t in (c.TIME, c.X_POSITION, c.Y_POSITION, c.ANGLE_POSITION,
                                          c.ANGLE_POSITION_SPEC, c.DISPLACEMENT)]
        outputs += [(PackageQueue, c.REQUEST), (String, c.ALGORITHM)]
        self._pubs = {t: self.create_publisher(m, t, qos_for(t)) for m, t in outputs}
        self._events = self.create_publisher(SimEvent, c.APDS_EVENTS, EVENT)
        for topic in (c.X_VELOCITY, c.Y_VELOCITY, c.ANGULAR_VELOCITY):
            self.create_subscription(Float64, topic,
                                     lambda m, t=topic: self._forward(t, float(m.data), True),
                                     qos_for(topic))
        self.create_subscription(PickupRequest, c.PICKUP, lambda m: self._forward(
            c.PICKUP, {'id': int(m.id)}, False), qos_for(c.PICKUP))
        self.create_subscription(DeliveryReport, c.DELIVERED, lambda m: self._forward(
            c.DELIVERED, {'id': int(m.id), 'time': float(m.time)}, False), qos_for(c.DELIVERED))
        self._queue: list[dict[str, Any]] | None = None
        self._queue_wall = 0.0
        self._algorithm: str | None = None
        self._connects = 0
        self._world = 0
        self._time = 0.0
        self.published = {'time': 0, 'request': 0, 'algorithm': 0, 'events': 0,
                          'errors': 0}
        self.create_timer(drain, self._drain)
        self.link.start()
        self.get_logger().info(f'bridging the APDS to the ros_shim simulator at {self.url}')

    def stats(self) -> dict[str, Any]:
        """The worker's counters and what this node published (for tests and the CLI)."""
        return {**self.link.stats(), 'published': dict(self.published)}

    def _log(self, level: str, text: str) -> None:
        # One call site per severity: rclpy refuses a call site whose severity changes.
        log = self.get_logger()
        if level == 'info':
            log.info(text)
        elif level == 'warning':
            log.warning(text)
        else:
            log.error(text)

    def destroy_node(self) -> None:
        self.link.close()
        super().destroy_node()

    # --- APDS -> simulator ------------------------------------------------------------------
    def _forward(self, topic: str, value: Any, stream: bool) -> None:
        self.link.outbox.put(topic, value, stream=stream)
        self.link.wake()

    # --- simulator -> APDS ------------------------------------------------------------------
    def _drain(self) -> None:
        link = self.link
        if link.counts['connects'] != self._connects or link.ids.world != self._world:
            self._connects = link.counts['connects']    # a (re)connection: resend state
            self._world = link.ids.world
            self._queue, self._algorithm = None, None
        while link.notices:
            topic, reason = link.notices.popleft()
            if topic == c.DELIVERED:
                # A report not posted (its world is gone): the DS takes the package's absence
                # from the queue as the confirmation, so let it see the queue now.
                self._queue = None
            self._events.publish(SimEvent(kind=SimEvent.KIND_REFUSED, topic=topic,
                                          reason=reason, detail=self.get_name(),
                                          time=self._time))
            self.published['events'] += 1
        inbox = link.inbox
        while inbox:
            frame = inbox.popleft()
            try:
                self._publish(frame)
            except Exception as exc:   # the executor must outlive a frame it cannot publish
                self.published['errors'] += 1
                self.get_logger().error(f'a frame could not be published: '
                                        f'{type(exc).__name__}: {exc}')

    def _publish(self, f: Frame) -> None:
        pubs = self._pubs
        if f.time is not None:
            self._time = f.time
        for topic, value in f.pose.items():
            pubs[topic].publish(Float64(data=value))
            if topic == c.ANGLE_POSITION:
                pubs[c.ANGLE_POSITION_SPEC].publish(Float64(data=value))
        now = time.monotonic()
        if f.queue is not None and (f.queue != self._queue or
                                    now - self._queue_wall >= self.request_period):
            self._queue, self._queue_wall = f.queue, now
            pubs[c.REQUEST].publish(PackageQueue(time=self._time, packages=[
                PackageRequest(arrival_time=math.nan, **q) for q in f.queue]))
            self.published['request'] += 1
        if f.algorithm is not None and f.algorithm != self._algorithm:
            self._algorithm = f.algorithm
            pubs[c.ALGORITHM].publish(String(data=f.algorithm))
            self.published['algorithm'] += 1
        if f.time is not None:
            pubs[c.TIME].publish(Float64(data=f.time))
            self.published['time'] += 1


def main(args: list[str] | None = None) -> None:
    """The bridge alone (the APDS in other processes): ros_shim_bridge --ros-args -p url:=..."""
    run_node(RosShimBridgeNode, args)


if __name__ == '__main__':
    main(sys.argv)
