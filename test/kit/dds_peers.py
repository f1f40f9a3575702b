"""A DDS peer for the host-network tests, run as a process in a host's namespace:
``pub TOPIC`` publishes ``"<seq> <wall time>"`` at 20 Hz, ``sub TOPIC`` prints each message it
receives as one line on stdout (the test reads them). Best effort: a message sent while a link
is cut is lost, never delivered late."""

from __future__ import annotations

import contextlib
import sys
import time

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from std_msgs.msg import String

QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.BEST_EFFORT)
PERIOD_S = 0.05


def main(argv: list[str]) -> None:
    role, topic = argv[1], argv[2]
    rclpy.init()
    node = Node(f'dds_peer_{role}')
    if role == 'pub':
        pub = node.create_publisher(String, topic, QOS)
        seq = 0

        def tick() -> None:
            nonlocal seq
            seq += 1
            pub.publish(String(data=f'{seq} {time.time():.6f}'))
        node.create_timer(PERIOD_S, tick)
    else:
        def heard(msg: String) -> None:
            sys.stdout.write(msg.data + '\n')
            sys.stdout.flush()
        node.create_subscription(String, topic, heard, QOS)
    sys.stdout.write('ready\n')
    sys.stdout.flush()
    with contextlib.suppress(KeyboardInterrupt, ExternalShutdownException):
        rclpy.spin(node)


if __name__ == '__main__':
    main(sys.argv)
