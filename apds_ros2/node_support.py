"""What every node of the project shares: typed parameter declaration, guarded transitions,
and the standard ``main()``.

Lifecycle transition callbacks that raise are swallowed by rclpy into ERROR with no word of
why; ``guarded`` logs the exception and returns FAILURE instead, so the manager sees a failed
transition and the log says what went wrong.
"""

from __future__ import annotations

import functools
import os
from collections.abc import Callable, Sequence
from typing import Any

import rclpy
from rcl_interfaces.msg import FloatingPointRange, ParameterDescriptor, ParameterType
from rclpy.context import Context
from rclpy.executors import Executor, ExternalShutdownException, SingleThreadedExecutor
from rclpy.lifecycle import LifecycleState, TransitionCallbackReturn
from rclpy.node import Node
from rclpy.task import Future

from apds_ros2 import constants as c

_TYPES = {
    bool: ParameterType.PARAMETER_BOOL,
    int: ParameterType.PARAMETER_INTEGER,
    float: ParameterType.PARAMETER_DOUBLE,
    str: ParameterType.PARAMETER_STRING,
}


def declare(node: Node, name: str, default: Any, description: str, *,
            low: float | None = None, high: float | None = None,
            read_only: bool = False) -> Any:
    """Declare a typed parameter with a descriptor and return its value."""
    if isinstance(default, (list, tuple)):
        ptype = ParameterType.PARAMETER_STRING_ARRAY
        default = list(default)
    else:
        ptype = _TYPES[type(default)]
    desc = ParameterDescriptor(name=name, type=ptype, description=description,
                               read_only=read_only)
    if low is not None or high is not None:
        desc.floating_point_range = [FloatingPointRange(
            from_value=float(low if low is not None else -1e308),
            to_value=float(high if high is not None else 1e308))]
    return node.declare_parameter(name, default, desc).value


Transition = Callable[[Any, LifecycleState], TransitionCallbackReturn]


def guarded(method: Transition) -> Transition:
    """Turn an exception in a transition callback into a logged FAILURE."""
    @functools.wraps(method)
    def wrapper(self: Any, state: LifecycleState) -> TransitionCallbackReturn:
        try:
            return method(self, state)
        except Exception as exc:
            self.get_logger().error(f'{method.__name__} failed: {type(exc).__name__}: {exc}')
            return TransitionCallbackReturn.FAILURE
    return wrapper


EXECUTOR_ENV = 'APDS_EXECUTOR'   # one of constants.EXECUTORS; 'events' by default


def destroy_node(node: Node) -> None:
    """Destroy ``node``, its lifecycle services too: on rclpy 7.1 ``destroy_node`` leaves a
    LifecycleNode's state machine (get_state, change_state, ...) in the graph, where the ghost
    of a crashed node would sit beside the one respawned in its place."""
    machine = getattr(node, '_state_machine', None)
    node.destroy_node()
    if machine is not None:
        machine.destroy_when_not_in_use()


def make_executor(kind: str | None = None, context: Context | None = None) -> Executor:
    """The one place an executor is made: rclpy.experimental.EventsExecutor, ~4x faster than
    SingleThreadedExecutor here (bench/), or the latter with kind 'single'; ``kind`` None
    takes $APDS_EXECUTOR (how a supervisor chooses for the processes it starts)."""
    kind = kind or os.environ.get(EXECUTOR_ENV, c.EVENTS_EXECUTOR)
    if kind == c.SINGLE_EXECUTOR:
        return SingleThreadedExecutor(context=context)
    if kind != c.EVENTS_EXECUTOR:
        raise ValueError(f'executor must be one of {c.EXECUTORS}, not {kind!r}')
    from rclpy.experimental import EventsExecutor
    return EventsExecutor(context=context)


def run_node(factory: Callable[[], Node], args: Sequence[str] | None = None,
             spin_period: float = 1.0) -> None:
    """The standard main(): init, spin one node, always destroy it, quiet on Ctrl-C.

    Not executor.spin(): rclpy 7.1's EventsExecutor.spin() fires no timer. Spinning until a
    future that never completes, ``spin_period`` wall s at a time, does, and ends on Ctrl-C
    (the context shuts down)."""
    rclpy.init(args=args)
    node = None
    try:
        node = factory()
        executor = make_executor()
        executor.add_node(node)
        never = Future()
        while rclpy.ok():
            executor.spin_until_future_complete(never, timeout_sec=spin_period)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            destroy_node(node)
        rclpy.try_shutdown()
