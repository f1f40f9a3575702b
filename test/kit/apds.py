"""The APDS in a test's process: every APDS node of the system description in one executor,
with a ros_shim bridge (and any helper nodes) beside it, spun on a thread the way production
spins, and torn down in order whatever the test did."""

from __future__ import annotations

import threading
from collections.abc import Iterable, Iterator
from contextlib import contextmanager

from rclpy.context import Context
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.task import Future

from apds_ros2.bridge.node import RosShimBridgeNode
from apds_ros2.system.bringup import ApdsSystem, RunOptions


@contextmanager
def apds_with_bridge(context: Context, url: str, params: Iterable[Parameter], *,
                     algorithm: str = '', extra: Iterable[Node] = ()
                     ) -> Iterator[tuple[ApdsSystem, RosShimBridgeNode]]:
    """The APDS (real time, no simulator of its own) and a bridge to the ros_shim simulator
    at ``url`` with parameters ``params``; ``extra`` nodes are spun with them."""
    system = ApdsSystem(RunOptions(mode='realtime', with_sim=False, timeout=600.0,
                                   algorithm=algorithm), context)
    bridge = RosShimBridgeNode(context=context, url=url, parameter_overrides=list(params))
    added = [bridge, *extra]
    for node in added:
        system.executor.add_node(node)
    stop = Future()

    def spin() -> None:
        while not stop.done() and context.ok():
            system.executor.spin_until_future_complete(stop, timeout_sec=0.2)
    thread = threading.Thread(target=spin, name='apds_with_bridge', daemon=True)
    thread.start()
    try:
        yield system, bridge
    finally:
        stop.set_result(True)
        thread.join(timeout=10)
        for node in added:
            system.executor.remove_node(node)
            node.destroy_node()
        system.close()
