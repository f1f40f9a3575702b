"""Checked lifecycle transitions of other nodes, asynchronously: the plumbing a lifecycle
manager stands on. Every call is a coroutine awaiting ``call_async`` with a timeout (a
``Client.call`` inside a callback can deadlock the executor), and a transition is asked only
from the state it starts in, then checked with get_state (an invalid transition id kills a node
on this rclpy).
"""

from __future__ import annotations

from collections.abc import Awaitable
from typing import Any

from lifecycle_msgs.msg import State, Transition
from lifecycle_msgs.srv import ChangeState, GetState
from rclpy.client import Client
from rclpy.task import Future

from apds_ros2 import constants as c

LABEL = {State.PRIMARY_STATE_UNCONFIGURED: 'unconfigured', State.PRIMARY_STATE_INACTIVE:
         'inactive', State.PRIMARY_STATE_ACTIVE: 'active', State.PRIMARY_STATE_FINALIZED:
         'finalized'}
# step -> (transition, the state it starts from, the state it ends in)
STEPS = {
    'configure': (Transition.TRANSITION_CONFIGURE, State.PRIMARY_STATE_UNCONFIGURED,
                  State.PRIMARY_STATE_INACTIVE),
    'activate': (Transition.TRANSITION_ACTIVATE, State.PRIMARY_STATE_INACTIVE,
                 State.PRIMARY_STATE_ACTIVE),
    'deactivate': (Transition.TRANSITION_DEACTIVATE, State.PRIMARY_STATE_ACTIVE,
                   State.PRIMARY_STATE_INACTIVE),
    'cleanup': (Transition.TRANSITION_CLEANUP, State.PRIMARY_STATE_INACTIVE,
                State.PRIMARY_STATE_UNCONFIGURED),
}
SHUTDOWN_FROM = {   # 'shutdown' starts from any primary state but finalized
    State.PRIMARY_STATE_UNCONFIGURED: Transition.TRANSITION_UNCONFIGURED_SHUTDOWN,
    State.PRIMARY_STATE_INACTIVE: Transition.TRANSITION_INACTIVE_SHUTDOWN,
    State.PRIMARY_STATE_ACTIVE: Transition.TRANSITION_ACTIVE_SHUTDOWN,
}


class TransitionCaller:
    """Mixed into a Node: lifecycle clients for ``names``, all in callback group ``group``."""

    def __init__(self, names: list[str], group: Any, timeout: float) -> None:
        self.group = group
        self._timeout = timeout
        self._lifecycle: dict[str, tuple[Client, Client]] = {
            name: (self.create_client(ChangeState, c.under(name, c.LIFECYCLE_CHANGE_STATE),
                                      callback_group=group),
                   self.create_client(GetState, c.under(name, c.LIFECYCLE_GET_STATE),
                                      callback_group=group))
            for name in names}

    async def wait_for(self, name: str, timeout: float | None = None) -> bool:
        """Wait until ``name``'s lifecycle services are visible."""
        change, get = self._lifecycle[name]
        waited = 0.0
        while not (change.service_is_ready() and get.service_is_ready()):
            if waited >= (self._timeout if timeout is None else timeout):
                self.get_logger().error(f'{name}: lifecycle services not found')
                return False
            await self.sleep(0.05)
            waited += 0.05
        return True

    async def bring(self, name: str, step: str) -> bool:
        """Take ``name`` through ``step`` (a key of STEPS, or 'shutdown'); True if it ends
        where the step ends, already there included."""
        state = await self.state(name)
        if step == 'shutdown':
            if state == State.PRIMARY_STATE_FINALIZED:
                return True
            transition, start, goal = (SHUTDOWN_FROM.get(state), state,
                                       State.PRIMARY_STATE_FINALIZED)
        else:
            transition, start, goal = STEPS[step]
            if state == goal:
                return True
        if state != start or transition is None:
            self.get_logger().error(f'{name}: cannot {step} from {LABEL.get(state, state)}')
            return False
        req = ChangeState.Request()
        req.transition.id = transition
        res = await self.call(self._lifecycle[name][0], req)
        state = await self.state(name)
        if res is None or not res.success or state != goal:
            self.get_logger().error(
                f'{name}: transition {transition} failed (now {LABEL.get(state, state)})')
            return False
        return True

    async def state(self, name: str, quiet: bool = False,
                    timeout: float | None = None) -> int | None:
        """``name``'s primary state id, or None if it does not answer."""
        res = await self.call(self._lifecycle[name][1], GetState.Request(), quiet=quiet,
                              timeout=timeout)
        return None if res is None else res.current_state.id

    async def call(self, client: Client, request: Any, quiet: bool = False,
                   timeout: float | None = None) -> Any:
        """The response, or None (not available, or no answer within the timeout)."""
        waited = 0.0
        while not client.service_is_ready():
            if quiet or waited >= self._timeout:
                if not quiet:
                    self.get_logger().error(f'{client.srv_name}: service not available')
                return None
            await self.sleep(0.02)
            waited += 0.02
        future = client.call_async(request)
        timer = self.create_timer(self._timeout if timeout is None else timeout, future.cancel,
                                  callback_group=self.group)
        try:
            result = await future
        finally:
            self.destroy_timer(timer)
        if result is None and not quiet:
            self.get_logger().error(f'{client.srv_name}: no answer in {self._timeout:.1f} s')
        return result

    def sleep(self, seconds: float) -> Awaitable[None]:
        """A future done after ``seconds`` wall s (a one-off timer: no thread blocks)."""
        future = Future()

        def done() -> None:
            self.destroy_timer(timer)
            if not future.done():
                future.set_result(None)
        timer = self.create_timer(seconds, done, callback_group=self.group)
        return future
