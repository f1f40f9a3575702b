"""The live view node (``apds_live_view``): the simulator's and the APDS's topics, watched and
served to Foxglove over the Foxglove WebSocket protocol (outlet.py; docs/foxglove.md).

Thin on purpose: it shares the executor with the control loop, so each callback stores a
value or hands one over to the outlet's worker thread, nothing more. The simulator publishes
a step's pose, e(t) and /time in that order, /time last (ecs/node.py), so /time closes a
sample: the pose of that step, with the latest commanded velocities.
"""

from __future__ import annotations

import struct
from typing import Any

import rclpy
from rclpy.node import Node
from std_msgs.msg import Float64, String

from apds_interfaces.msg import AgvState, DeliveryStatus, PackageQueue, SimEvent
from apds_ros2 import constants as c
from apds_ros2.live.outlet import LiveOutlet, LiveViewError
from apds_ros2.node_support import declare, run_node
from apds_ros2.qos import qos_for
from apds_ros2.track.geometry import default_track, load_track

# The values a sample is made of, in this order (LiveOutlet.sample's arguments after t): the
# step's pose and e(t), and the velocities last commanded (sent on change only).
POSE = (c.X_POSITION, c.Y_POSITION, c.ANGLE_POSITION, c.DISPLACEMENT)
VELOCITY = (c.X_VELOCITY, c.Y_VELOCITY, c.ANGULAR_VELOCITY)


def float64_value(data: bytes) -> float:
    """std_msgs/Float64's value from its CDR serialization: a 4-byte encapsulation header
    (its second byte 1: little-endian) and the double."""
    return struct.unpack_from('<d' if data[1] else '>d', data, 4)[0]


class LiveViewNode(Node):
    """The Foxglove live view of a run (realtime), on ``host``:``port``."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(c.LIVE_VIEW_NODE, **kwargs)
        host = declare(self, 'host', c.LIVE_VIEW_HOST,
                       'Address to serve on (127.0.0.1: this machine only; 0.0.0.0: every '
                       'interface, only when asked).')
        port = declare(self, 'port', c.LIVE_VIEW_PORT,
                       "TCP port of the Foxglove WebSocket server (Foxglove's default 8765; "
                       '0 = any free port).')
        track_file = declare(self, 'track_file', '', "Track YAML; '' = the course track.")
        eps1 = declare(self, 'epsilon_1', c.EPSILON_1_FT,
                       "ft, the AGV's epsilon_1, drawn as a band on e(t)", low=0.0)
        eps2 = declare(self, 'epsilon_2', c.EPSILON_2_FT,
                       "ft, the AGV's epsilon_2, drawn as a band on e(t)", low=0.0)
        radius = declare(self, 'arrival_radius', c.ARRIVAL_RADIUS_FT,
                         'ft, the circle around the pickup station where the AGV is at it',
                         low=0.0)
        try:
            if not 0 <= port <= 65535:
                raise LiveViewError(f"parameter 'port': {port} is not a TCP port (0..65535)")
            track = load_track(track_file) if track_file else default_track()
            self.outlet = LiveOutlet(track, host=host, port=port, arrival_radius_ft=radius,
                                     eps1_ft=eps1, eps2_ft=eps2)
        except (OSError, ValueError):
            super().destroy_node()
            raise
        # A step's pose is sent once all four of its values came (a topic whose reader has
        # not matched yet, as a run starts, must not lend the sample an older value).
        pose: list[float | None] = [None] * len(POSE)
        velocity = [0.0] * len(VELOCITY)
        # The samples are taken raw (serialized): their one double read in place costs less
        # than a message made for each (float64_value).
        for values, topics in ((pose, POSE), (velocity, VELOCITY)):
            for i, topic in enumerate(topics):
                self.create_subscription(
                    Float64, topic,
                    lambda b, v=values, i=i: v.__setitem__(i, float64_value(b)),
                    qos_for(topic), raw=True)
        sample, unknown = self.outlet.sample, [None] * len(POSE)

        def on_time(b: bytes) -> None:
            if None not in pose:
                sample(float64_value(b), *pose, *velocity)
            pose[:] = unknown
        self.create_subscription(Float64, c.TIME, on_time, qos_for(c.TIME), raw=True)
        self.create_subscription(PackageQueue, c.REQUEST, self._on_queue, qos_for(c.REQUEST))
        self.create_subscription(String, c.ALGORITHM,
                                 lambda m: self.outlet.algorithm(m.data), qos_for(c.ALGORITHM))
        self.create_subscription(SimEvent, c.EVENTS, lambda m: self.outlet.event(
            m.kind, m.package_id, m.topic, m.reason, m.detail, m.time), qos_for(c.EVENTS))
        self.create_subscription(AgvState, c.AGV_STATE,
                                 lambda m: self.outlet.apds(agv_state=m.state),
                                 qos_for(c.AGV_STATE))
        self.create_subscription(DeliveryStatus, c.DS_STATE, lambda m: self.outlet.apds(
            ds=(m.phase, m.package_id, m.delivered_count)), qos_for(c.DS_STATE))
        self.get_logger().info(f'Foxglove live view on {self.outlet.url} (Foxglove: Open '
                               f'connection -> Foxglove WebSocket; docs/foxglove.md)')

    @property
    def url(self) -> str:
        return self.outlet.url

    def _on_queue(self, m: PackageQueue) -> None:
        # Once a second and on change: copied out here (the message is not the worker's).
        self.outlet.queue(m.time, [(p.id, p.house_number, p.delivery_time, p.deadline,
                                    p.arrival_time) for p in m.packages])

    def destroy_node(self) -> None:
        outlet = getattr(self, 'outlet', None)
        if outlet is not None:
            outlet.close()
            if outlet.errors or outlet.dropped:
                self.get_logger().warning(
                    f'live view: {outlet.errors} messages not sent (last: {outlet.last_error}),'
                    f' {outlet.dropped} samples dropped behind a slow worker')
        super().destroy_node()


def _make_node() -> LiveViewNode:
    try:
        return LiveViewNode()
    except (OSError, ValueError) as exc:      # the port in use, a bad track file: say which
        rclpy.logging.get_logger(c.LIVE_VIEW_NODE).fatal(str(exc))
        raise SystemExit(2) from exc


def main(args: list[str] | None = None) -> None:
    run_node(_make_node, args)


if __name__ == '__main__':
    main()
