"""Shared fixtures: a fresh rclpy context per test, an executor spun on a thread."""

from __future__ import annotations

import os
import threading
from collections.abc import Iterator

import pytest
import rclpy
from rclpy._rclpy_pybind11 import InvalidHandle
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor


@pytest.fixture(scope='session', autouse=True)
def _isolated_dds() -> None:
    """Refuse to run on the default domain: ./apds test claims one per run."""
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    if 'ROS_DOMAIN_ID' not in os.environ:
        pytest.exit('run the tests through ./apds test (it claims an isolated ROS_DOMAIN_ID)', 2)


@pytest.fixture
def context() -> Iterator[Context]:
    """A fresh rclpy context, shut down after the test."""
    ctx = Context()
    rclpy.init(context=ctx)
    try:
        yield ctx
    finally:
        if ctx.ok():
            rclpy.shutdown(context=ctx)


class SpinningExecutor:
    """A SingleThreadedExecutor spun on its own thread; joined on teardown."""

    def __init__(self, ctx: Context) -> None:
        self.executor = SingleThreadedExecutor(context=ctx)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._nodes: list = []

    def _run(self) -> None:
        while not self._stop.is_set() and self.executor.context.ok():
            try:
                self.executor.spin_once(timeout_sec=0.05)
            except InvalidHandle:
                # A test destroyed a node (removed from the executor on its own thread) while
                # this spin held its entities in the wait set: the next spin no longer has it.
                continue

    def add(self, *nodes) -> None:
        for node in nodes:
            self._nodes.append(node)
            self.executor.add_node(node)

    def start(self) -> SpinningExecutor:
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=10)
        self.executor.shutdown(timeout_sec=1)
        for node in self._nodes:
            node.destroy_node()


@pytest.fixture
def spinning(context: Context) -> Iterator[SpinningExecutor]:
    """An executor spinning on a thread in the test's context."""
    ex = SpinningExecutor(context)
    ex.start()
    try:
        yield ex
    finally:
        ex.stop()
