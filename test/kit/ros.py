"""ROS for tests: a fresh rclpy context, and nodes spun the way production spins them (the
package's own ``Spinner``, apds_ros2/tools/sim_endpoint.py).

Production (``node_support.run_node``) spins the executor ``make_executor`` picks (the
EventsExecutor unless APDS_EXECUTOR says 'single') with ``spin_until_future_complete``:
rclpy 7.1's EventsExecutor ``spin()`` fires no timers. Tests spin the same kind the same way,
on a thread, so a test exercises the callbacks' scheduling the product has.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator

import rclpy
from rclpy.context import Context

from apds_ros2.tools.sim_endpoint import Spinner

__all__ = ['Spinner', 'ros_context']


@contextlib.contextmanager
def ros_context(domain_id: int | None = None) -> Iterator[Context]:
    """A fresh rclpy context (in ``domain_id``, default this run's), shut down at the end."""
    ctx = Context()
    if domain_id is None:
        rclpy.init(context=ctx)
    else:
        rclpy.init(context=ctx, domain_id=domain_id)
    try:
        yield ctx
    finally:
        if ctx.ok():
            rclpy.shutdown(context=ctx)
