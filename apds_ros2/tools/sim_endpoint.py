"""The ECS simulator and its ros_shim endpoint running in this process, in a ROS context (and DDS
domain) of their own, spun on a background thread: what ``./apds flood`` starts, and what the
tests and benches that talk to the endpoint start.

Runs that need a second isolated DDS domain (the bridge's tests: APDS + bridge in one domain,
the simulator + endpoint in another, so topics cannot loop; ``./apds run --compare``) use
ROS_DOMAIN_ID + 100 (``constants.SECOND_DOMAIN_OFFSET``): ``./apds test`` claims domains 1..100
only, so d + 100 (101..200) is as private as d is.
"""

from __future__ import annotations

import os
import threading
from collections.abc import Iterable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import rclpy
import yaml
from rclpy.context import Context
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.task import Future

from apds_ros2 import constants as c
from apds_ros2.node_support import destroy_node, make_executor


def second_domain() -> int:
    """The second DDS domain of this run: ROS_DOMAIN_ID + 100."""
    return int(os.environ.get('ROS_DOMAIN_ID', '0')) + c.SECOND_DOMAIN_OFFSET


class Spinner:
    """An executor (``make_executor``'s kind) spinning nodes on a background thread the way
    production spins them (``spin_until_future_complete``: rclpy 7.1's EventsExecutor
    ``spin()`` fires no timers), until ``stop()``, which joins the thread and destroys every
    node added, lifecycle services too. The simulator endpoint of ``./apds flood`` and the
    tests (test/kit) spin with it."""

    def __init__(self, context: Context, nodes: Iterable[Node] = (),
                 kind: str | None = None) -> None:
        self.executor = make_executor(kind, context)
        self.nodes: list[Node] = []
        self._stop = Future()
        self._thread = threading.Thread(target=self._run, name='spinner', daemon=True)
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
            if self._thread.is_alive():
                raise RuntimeError('the spinner thread did not stop')
        self.executor.shutdown(timeout_sec=1.0)
        while self.nodes:
            destroy_node(self.nodes.pop())

    def __enter__(self) -> Spinner:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()


def scenario_file(path: Path, requests: list[dict[str, Any]], *, algorithm: str = c.FCFS,
                  max_time: float = 1500.0, all_delivered: bool = True) -> str:
    """Write a scenario YAML (format: docs/simulator.md) and return its path."""
    path.write_text(yaml.safe_dump({
        'name': path.stem, 'algorithm': algorithm,
        'end': {'all_delivered': all_delivered, 'max_time': max_time},
        'requests': requests}))
    return str(path)


class SimEndpoint:
    """The ECS simulator and its ros_shim endpoint, running."""

    def __init__(self, context: Context, spinner: Spinner, sim: Any, shim: Any) -> None:
        self.context, self.spinner, self.sim, self.shim = context, spinner, sim, shim

    @property
    def url(self) -> str:
        return self.shim.url.rstrip('/')


def simulator_args(prog: str) -> list[str]:
    """rclpy.init's args for a process holding the simulator: its parameter file, if any."""
    from apds_ros2.system.bringup import config_dir
    params = config_dir() / 'ecs_sim.yaml'
    return [prog, '--ros-args', '--params-file', str(params)] if params.is_file() else [prog]


def endpoint_nodes(ctx: Context, sim_params: dict[str, Any], *, port: int = 0,
                   shim_params: dict[str, Any] | None = None,
                   **shim_kwargs: Any) -> tuple[Any, Any]:
    """The simulator and its endpoint, made in ``ctx`` (not spun): the one place both are
    built for ``./apds sim``, ``sim_endpoint`` and the grader's cases. ``shim_kwargs``:
    ShimServerNode's (``host``, ``listen_socket``). The endpoint serves as many vehicles as
    the simulator has (its ``vehicles`` parameter, or the scenario's), unless ``shim_params``
    says."""
    from apds_ros2.ecs.node import EcsSimNode
    from apds_ros2.shim.server import ShimServerNode
    sim = EcsSimNode(context=ctx, parameter_overrides=[
        Parameter(k, value=v) for k, v in sim_params.items()])
    try:
        params = {'vehicles': int(sim.world.count), **(shim_params or {})}
        shim = ShimServerNode(context=ctx, port=port, parameter_overrides=[
            Parameter(k, value=v) for k, v in params.items()], **shim_kwargs)
    except BaseException:
        destroy_node(sim)
        raise
    return sim, shim


@contextmanager
def sim_endpoint(*, scenario: str = '', domain_id: int | None = None,
                 context: Context | None = None, rtf: float = 10.0, port: int = 0,
                 sim_params: dict[str, Any] | None = None,
                 shim_params: dict[str, Any] | None = None,
                 executor: str = 'events') -> Iterator[SimEndpoint]:
    """Simulator (realtime) + endpoint on a free port (default) in their own context.

    With ``context`` given it is used as is; otherwise a fresh one is made in ``domain_id``
    (default: this process's ROS_DOMAIN_ID) and shut down at the end.
    """
    own = context is None
    ctx = Context() if own else context
    if own:
        if domain_id is None:
            rclpy.init(context=ctx)
        else:
            rclpy.init(context=ctx, domain_id=domain_id)
    spinner = None
    try:
        params = {'mode': 'realtime', 'real_time_factor': float(rtf),
                  'scenario_file': scenario, **(sim_params or {})}
        sim, shim = endpoint_nodes(ctx, params, port=port, shim_params=shim_params)
        spinner = Spinner(ctx, [sim, shim], executor)
        spinner.start()
        yield SimEndpoint(ctx, spinner, sim, shim)
    finally:
        if spinner is not None:
            spinner.stop()
        if own and ctx.ok():
            rclpy.shutdown(context=ctx)
