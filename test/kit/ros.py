"""ROS for tests: a fresh rclpy context, and nodes spun the way production spins them.

Production (``node_support.run_node``) spins the executor ``make_executor`` picks (the
EventsExecutor unless APDS_EXECUTOR says 'single') with ``spin_until_future_complete``:
rclpy 7.1's EventsExecutor ``spin()`` fires no timers. Tests spin the same kind the same way,
on a thread, so a test exercises the callbacks' scheduling the product has.
"""

from __future__ import annotations

import contextlib
import os
import threading
from collections.abc import Iterable, Iterator
from typing import Any

import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.task import Future

from apds_ros2.node_support import EXECUTOR_ENV, destroy_node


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


def executor_for(context: Context, kind: str | None = None) -> Any:
    """An executor of ``make_executor``'s kind, bound to ``context`` (make_executor binds the
    default one)."""
    kind = kind or os.environ.get(EXECUTOR_ENV, 'events')
    if kind == 'single':
        return SingleThreadedExecutor(context=context)
    if kind != 'events':
        raise ValueError(f"{EXECUTOR_ENV} must be 'events' or 'single', not {kind!r}")
    from rclpy.experimental import EventsExecutor
    return EventsExecutor(context=context)


class Spinner:
    """An executor spinning nodes on a background thread until ``stop()``, which joins the
    thread and destroys every node added (lifecycle services too)."""

    def __init__(self, context: Context, nodes: Iterable[Node] = (),
                 kind: str | None = None) -> None:
        self.executor = executor_for(context, kind)
        self.nodes: list[Node] = []
        self._stop = Future()
        self._thread = threading.Thread(target=self._run, name='kit_spinner', daemon=True)
        self.add(*nodes)

    def add(self, *nodes: Node) -> Node | None:
        """Spin ``nodes`` too (before or after ``start()``); the last one, so that
        ``node = spinner.add(SomeNode(...))`` reads."""
        for node in nodes:
            self.nodes.append(node)
            self.executor.add_node(node)
        return nodes[-1] if nodes else None

    def _run(self) -> None:
        while not self._stop.done() and self.executor.context.ok():
            self.executor.spin_until_future_complete(self._stop, timeout_sec=0.2)

    def start(self) -> Spinner:
        self._thread.start()
        return self

    def stop(self) -> None:
        """Stop spinning and join the thread, then destroy the nodes (last added first)."""
        if not self._stop.done():
            self._stop.set_result(True)
        if self._thread.is_alive():
            self._thread.join(timeout=10)
            assert not self._thread.is_alive(), 'the spinner thread did not stop'
        self.executor.shutdown(timeout_sec=1.0)
        while self.nodes:
            destroy_node(self.nodes.pop())

    def __enter__(self) -> Spinner:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()
