"""The APDS lifecycle manager, in the spirit of nav2's: ordered bring-up, checked transitions,
reverse teardown, a heartbeat, and the FCFS/EDF switch with the queue handed over.

Everything it calls is asynchronous (coroutines awaiting ``call_async``), so nothing blocks the
executor that also spins the nodes it manages. An invalid transition id kills a node on this
rclpy, so the manager reads each node's state before it asks for a transition.

In lockstep mode the manager is a participant: it joins only once the system is up (so the
simulator's step 0 finds everything active), and on an /algorithm change it withholds its ack
until both SS nodes have finished the step and the switch is complete, so the switch happens
between two steps in every run.
"""

from __future__ import annotations

from collections.abc import Awaitable
from typing import Any

from lifecycle_msgs.msg import State, Transition
from lifecycle_msgs.srv import ChangeState, GetState
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup
from rclpy.client import Client
from rclpy.node import Node
from rclpy.task import Future
from std_msgs.msg import String
from std_srvs.srv import Trigger

from apds_interfaces.msg import LockstepAck
from apds_interfaces.srv import GetSchedulerState, ManageNodes, SetSchedulerState
from apds_ros2 import constants as c
from apds_ros2.lockstep.participant import LockstepParticipant
from apds_ros2.node_support import declare, run_node
from apds_ros2.qos import qos_for

_LABEL = {State.PRIMARY_STATE_UNCONFIGURED: 'unconfigured', State.PRIMARY_STATE_INACTIVE:
          'inactive', State.PRIMARY_STATE_ACTIVE: 'active', State.PRIMARY_STATE_FINALIZED:
          'finalized'}
# (transition, the state it starts from, the state it ends in)
_STEPS = {
    'configure': (Transition.TRANSITION_CONFIGURE, State.PRIMARY_STATE_UNCONFIGURED,
                  State.PRIMARY_STATE_INACTIVE),
    'activate': (Transition.TRANSITION_ACTIVATE, State.PRIMARY_STATE_INACTIVE,
                 State.PRIMARY_STATE_ACTIVE),
    'deactivate': (Transition.TRANSITION_DEACTIVATE, State.PRIMARY_STATE_ACTIVE,
                   State.PRIMARY_STATE_INACTIVE),
    'cleanup': (Transition.TRANSITION_CLEANUP, State.PRIMARY_STATE_INACTIVE,
                State.PRIMARY_STATE_UNCONFIGURED),
}
_SHUTDOWN_FROM = {
    State.PRIMARY_STATE_UNCONFIGURED: Transition.TRANSITION_UNCONFIGURED_SHUTDOWN,
    State.PRIMARY_STATE_INACTIVE: Transition.TRANSITION_INACTIVE_SHUTDOWN,
    State.PRIMARY_STATE_ACTIVE: Transition.TRANSITION_ACTIVE_SHUTDOWN,
}


class ManagedNode:
    """The manager's handles on one lifecycle node."""

    def __init__(self, manager: Node, name: str, group: Any) -> None:
        self.name = name
        self.change: Client = manager.create_client(
            ChangeState, f'/{name}/change_state', callback_group=group)
        self.get: Client = manager.create_client(
            GetState, f'/{name}/get_state', callback_group=group)
        self.alive = True


class LifecycleManagerNode(Node):
    """Brings the APDS up and down, switches the active SS, and watches the nodes' health."""

    def __init__(self, **kwargs) -> None:
        super().__init__(c.MANAGER_NODE, **kwargs)
        self._names: list[str] = declare(
            self, 'node_names', [c.AGV_NODE, c.SS_FCFS_NODE, c.SS_EDF_NODE, c.DS_NODE],
            'Managed nodes in bring-up order (teardown is the reverse).')
        self._algorithm: str = declare(self, 'algorithm', c.FCFS,
                                       'The SS to activate first: FCFS or EDF.')
        self._autostart = declare(self, 'autostart', True, 'Bring the nodes up at start.')
        self._lockstep = declare(self, 'lockstep', False,
                                 'Take part in the simulator\'s lockstep barrier.')
        self._timeout = declare(self, 'transition_timeout', 10.0,
                                'wall s a service call may take before it counts as failed',
                                low=0.0)
        self._heartbeat = declare(self, 'heartbeat_period', 1.0,
                                  'wall s between health checks (0 = none)', low=0.0)
        if self._algorithm not in c.ALGORITHMS:
            raise ValueError(f'algorithm must be one of {c.ALGORITHMS}, not {self._algorithm!r}')
        self._group = MutuallyExclusiveCallbackGroup()
        self._nodes = {n: ManagedNode(self, n, self._group) for n in self._names}
        self._ss = {alg: name for alg, name in c.SS_NODE_FOR.items() if name in self._nodes}
        self._snapshot_clients = {
            name: (self.create_client(GetSchedulerState, f'/{name}/{c.SS_GET_STATE[2:]}',
                                      callback_group=self._group),
                   self.create_client(SetSchedulerState, f'/{name}/{c.SS_SET_STATE[2:]}',
                                      callback_group=self._group))
            for name in self._ss.values()}
        self.active = False
        self.busy = False
        self.switches = 0
        self._wanted: str | None = None
        self._acked: dict[str, int] = {}
        self._gate = LockstepParticipant(self, lockstep=self._lockstep, on_step=self._on_step)
        self._gate.subscribe(String, c.ALGORITHM, self._on_algorithm)
        if self._lockstep:
            self.create_subscription(LockstepAck, c.SS_READY, self._on_ss_ready,
                                     qos_for(c.SS_READY))
        self.create_service(ManageNodes, c.MANAGE_NODES, self._manage)
        self.create_service(Trigger, c.IS_ACTIVE, self._is_active)
        if self._heartbeat > 0:
            self.create_timer(self._heartbeat, self._check_health, callback_group=self._group)
        if self._autostart:
            self._start_timer = self.create_timer(0.0, self._autostart_once)

    # --- bring-up and teardown --------------------------------------------------------------
    def _autostart_once(self) -> None:
        # An executor may have queued several expiries of the timer before it is destroyed.
        if self._start_timer is None:
            return
        self.destroy_timer(self._start_timer)
        self._start_timer = None
        self.executor.create_task(self.startup())

    async def startup(self) -> bool:
        """Configure every node in order, then activate all but the idle SS."""
        log = self.get_logger()
        if self.busy:
            log.error('startup refused: another bring-up or switch is under way')
            return False
        self.busy = True
        try:
            for name in self._names:
                if not await self._wait_for(name):
                    return False
            for name in self._names:
                if not await self._bring(name, 'configure'):
                    return False
            for name in self._names:
                if name in self._ss.values() and name != self._ss.get(self._algorithm):
                    continue
                if not await self._bring(name, 'activate'):
                    return False
            self.active = True
            log.info(f'APDS up: {", ".join(self._names)}; {self._algorithm} scheduling')
            self._gate.join()
            return True
        finally:
            self.busy = False

    async def teardown(self, shutdown: bool) -> bool:
        """Deactivate and clean up in reverse order (and shut down if asked)."""
        ok = True
        self.active = False
        for name in reversed(self._names):
            state = await self._state(name)
            if state == State.PRIMARY_STATE_ACTIVE:
                ok &= await self._bring(name, 'deactivate')
                state = State.PRIMARY_STATE_INACTIVE
            if state == State.PRIMARY_STATE_INACTIVE:
                ok &= await self._bring(name, 'cleanup')
                state = State.PRIMARY_STATE_UNCONFIGURED
            if shutdown and state in _SHUTDOWN_FROM:
                ok &= await self._transition(name, _SHUTDOWN_FROM[state],
                                             State.PRIMARY_STATE_FINALIZED)
        return ok

    async def pause(self) -> bool:
        ok = True
        for name in reversed(self._names):
            if await self._state(name) == State.PRIMARY_STATE_ACTIVE:
                ok &= await self._bring(name, 'deactivate')
        self.active = False
        return ok

    async def resume(self) -> bool:
        ok = True
        for name in self._names:
            if name in self._ss.values() and name != self._ss.get(self._algorithm):
                continue
            if await self._state(name) == State.PRIMARY_STATE_INACTIVE:
                ok &= await self._bring(name, 'activate')
        self.active = ok
        return ok

    # --- the algorithm switch ---------------------------------------------------------------
    def _on_algorithm(self, msg: String) -> None:
        value = msg.data.strip().upper()
        if value == 'FIFO':
            value = c.FCFS
        if value not in self._ss:
            self.get_logger().error(f'ignored /algorithm {msg.data!r}: not one of {c.ALGORITHMS}')
            return
        self._wanted = value
        if not self._lockstep:
            self._on_step(-1, 0.0)   # in real time there is no step to wait for

    def _on_ss_ready(self, ack: LockstepAck) -> None:
        self._acked[ack.node] = max(int(ack.step), self._acked.get(ack.node, -1))

    def _on_step(self, step: int, t: float) -> None:
        wanted = self._wanted
        if wanted is None or wanted == self._algorithm or self.busy or not self.active:
            return
        if self._lockstep:
            self._gate.hold()
        self.busy = True
        self.executor.create_task(self._switch(wanted, step))

    async def _switch(self, wanted: str, step: int) -> None:
        log = self.get_logger()
        old, new = self._ss[self._algorithm], self._ss[wanted]
        try:
            if self._lockstep:
                # Let both SS nodes finish this step first, so the switch falls between steps.
                for name in (old, new):
                    while self._acked.get(f'/{name}', -1) < step:
                        await self._sleep(0.001)
            if not await self._bring(old, 'deactivate'):
                return
            get_client, _ = self._snapshot_clients[old]
            _, set_client = self._snapshot_clients[new]
            got = await self._call(get_client, GetSchedulerState.Request())
            if got is None:
                log.error(f'switch to {wanted}: no state from {old}; re-activating it')
                await self._bring(old, 'activate')
                return
            put = await self._call(set_client, SetSchedulerState.Request(state=got.state))
            if put is None or not put.success:
                log.error(f'switch to {wanted}: {new} refused the state '
                          f'({put.message if put else "no answer"}); re-activating {old}')
                await self._bring(old, 'activate')
                return
            if not await self._bring(new, 'activate'):
                await self._bring(old, 'activate')
                return
            self._algorithm = wanted
            self.switches += 1
            log.info(f'switched to {wanted} at t step {step}: {put.message}')
        finally:
            self.busy = False
            if self._lockstep:
                self._gate.release()

    # --- health -----------------------------------------------------------------------------
    async def _check_health_async(self) -> None:
        for name, handle in self._nodes.items():
            state = await self._state(name, quiet=True)
            alive = state is not None
            if alive != handle.alive:
                handle.alive = alive
                if alive:
                    self.get_logger().info(f'{name} answers again')
                else:
                    self.get_logger().error(f'{name} does not answer: lost')

    def _check_health(self) -> None:
        if not self.busy:
            self.executor.create_task(self._check_health_async())

    def lost_nodes(self) -> list[str]:
        return [n for n, h in self._nodes.items() if not h.alive]

    # --- services ---------------------------------------------------------------------------
    async def _manage(self, request: ManageNodes.Request,
                      response: ManageNodes.Response) -> ManageNodes.Response:
        actions = {
            ManageNodes.Request.STARTUP: self.startup,
            ManageNodes.Request.PAUSE: self.pause,
            ManageNodes.Request.RESUME: self.resume,
            ManageNodes.Request.RESET: lambda: self.teardown(shutdown=False),
            ManageNodes.Request.SHUTDOWN: lambda: self.teardown(shutdown=True),
        }
        action = actions.get(request.command)
        if action is None:
            response.success, response.message = False, f'unknown command {request.command}'
            return response
        response.success = bool(await action())
        response.message = 'done' if response.success else 'failed: see the manager log'
        return response

    def _is_active(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        response.success = self.active and not self.lost_nodes()
        response.message = (f'active, {self._algorithm}' if response.success else
                            f'not active (lost: {", ".join(self.lost_nodes()) or "none"})')
        return response

    # --- transition plumbing -------------------------------------------------------------
    async def _wait_for(self, name: str) -> bool:
        handle = self._nodes[name]
        waited = 0.0
        while not (handle.change.service_is_ready() and handle.get.service_is_ready()):
            if waited >= self._timeout:
                self.get_logger().error(f'{name}: lifecycle services not found')
                return False
            await self._sleep(0.05)
            waited += 0.05
        return True

    async def _bring(self, name: str, step: str) -> bool:
        transition, start, goal = _STEPS[step]
        state = await self._state(name)
        if state == goal:
            return True
        if state != start:
            self.get_logger().error(f'{name}: cannot {step} from {_LABEL.get(state, state)}')
            return False
        return await self._transition(name, transition, goal)

    async def _transition(self, name: str, transition: int, goal: int) -> bool:
        req = ChangeState.Request()
        req.transition.id = transition
        res = await self._call(self._nodes[name].change, req)
        state = await self._state(name)
        if res is None or not res.success or state != goal:
            self.get_logger().error(
                f'{name}: transition {transition} failed (now {_LABEL.get(state, state)})')
            return False
        return True

    async def _state(self, name: str, quiet: bool = False) -> int | None:
        res = await self._call(self._nodes[name].get, GetState.Request(), quiet=quiet)
        return None if res is None else res.current_state.id

    async def _call(self, client: Client, request: Any, quiet: bool = False) -> Any:
        waited = 0.0
        while not client.service_is_ready():
            if quiet or waited >= self._timeout:
                if not quiet:
                    self.get_logger().error(f'{client.srv_name}: service not available')
                return None
            await self._sleep(0.02)
            waited += 0.02
        future = client.call_async(request)
        timer = self.create_timer(self._timeout, future.cancel, callback_group=self._group)
        try:
            result = await future
        finally:
            self.destroy_timer(timer)
        if result is None and not quiet:
            self.get_logger().error(f'{client.srv_name}: no answer in {self._timeout:.1f} s')
        return result

    def _sleep(self, seconds: float) -> Awaitable[None]:
        future = Future()

        def done() -> None:
            self.destroy_timer(timer)
            if not future.done():
                future.set_result(None)
        timer = self.create_timer(seconds, done, callback_group=self._group)
        return future


def main(args: list[str] | None = None) -> None:
    run_node(LifecycleManagerNode, args)
