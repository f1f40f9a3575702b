"""The APDS lifecycle manager, in the spirit of nav2's: ordered bring-up, checked transitions,
reverse teardown, a heartbeat, and the FCFS/EDF switch with the queue handed over.

Everything it calls is asynchronous (coroutines awaiting ``call_async``), so nothing blocks the
executor that also spins the nodes it manages. An invalid transition id kills a node on this
rclpy, so the manager reads each node's state before it asks for a transition.

In lockstep mode the manager is a participant: it joins only once the system is up (so the
simulator's step 0 finds everything active), and on an /algorithm change it withholds its ack
until both SS nodes have finished the step and the switch is complete, so the switch happens
between two steps in every run.

Recovery (docs/reliability.md): the heartbeat marks a node that no longer answers as lost.
Given a ``respawn`` hook (``ApdsSystem.respawn`` in one process), the manager has a fresh node
of that kind made, configures it, loads the last checkpoint the old one published (the DS's
/apds/ds/state, the active SS's ~/checkpoint, both kept here because a latched sample dies
with its writer), and activates it as at bring-up; in lockstep it holds the step meanwhile.
With ``respawn: external`` (one process per node, apds_ros2/system/multiproc.py) whoever started the
node restarts its process, as launch's ``respawn`` does, and the manager only waits for the
fresh node to answer before doing the same. A node that answers *unconfigured* while the APDS
is up was restarted behind the manager's back (it may be back before the heartbeat misses it):
it is lost at once and brought back the same way.
An /algorithm value that is not FCFS or EDF is refused with its reason on /apds/events.
"""

from __future__ import annotations

import time
from collections.abc import Awaitable, Callable
from typing import Any

from lifecycle_msgs.msg import State, Transition
from lifecycle_msgs.srv import ChangeState, GetState
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup
from rclpy.client import Client
from rclpy.node import Node
from rclpy.task import Future
from std_msgs.msg import String
from std_srvs.srv import Trigger

from apds_interfaces.msg import DeliveryStatus, LockstepAck, SchedulerState, SimEvent
from apds_interfaces.srv import (
    GetSchedulerState,
    ManageNodes,
    SetDeliveryStatus,
    SetSchedulerState,
)
from apds_ros2 import constants as c
from apds_ros2.lockstep.participant import LockstepParticipant
from apds_ros2.node_support import declare, run_node
from apds_ros2.qos import EVENT, STATE, qos_for

MAX_ALGORITHM_CHARS = 16        # an /algorithm value longer than this is refused unread
Respawn = Callable[[str], bool]  # make a fresh node of that name and spin it; False: cannot
RESPAWN_NONE = 'none'           # nothing restarts a lost node (unless a hook is given in code)
RESPAWN_EXTERNAL = 'external'   # its process is restarted from outside: wait for it
RESPAWN_MODES = (RESPAWN_NONE, RESPAWN_EXTERNAL)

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
        self.misses = 0          # health checks missed in a row


class LifecycleManagerNode(Node):
    """Brings the APDS up and down, switches the active SS, and watches the nodes' health."""

    def __init__(self, *, respawn: Respawn | None = None, **kwargs) -> None:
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
        self._heartbeat_timeout = declare(
            self, 'heartbeat_timeout', 0.5, 'wall s a node may take to answer a health check',
            low=0.0)
        self._heartbeat_misses = declare(
            self, 'heartbeat_misses', 2, 'health checks in a row a node must miss to be lost')
        respawn_mode = declare(
            self, 'respawn', RESPAWN_NONE,
            "How a lost node comes back: 'none' (it does not, unless the code that made this "
            "manager gave it a respawn hook) or 'external' (its process is restarted from "
            'outside, e.g. by multiproc\'s supervisor: wait for it, then bring it up)',
            read_only=True)
        self._respawn_timeout = declare(
            self, 'respawn_timeout', 30.0,
            "wall s to wait for a node restarted from outside to answer ('external')", low=0.0)
        if self._algorithm not in c.ALGORITHMS:
            raise ValueError(f'algorithm must be one of {c.ALGORITHMS}, not {self._algorithm!r}')
        if respawn_mode not in RESPAWN_MODES:
            raise ValueError(f'respawn must be one of {RESPAWN_MODES}, not {respawn_mode!r}')
        external = respawn is None and respawn_mode == RESPAWN_EXTERNAL
        self._respawn = self._await_restart if external else respawn
        # wall s a respawned node may take to answer: a process restart takes seconds more
        self._respawn_wait = self._respawn_timeout if external else self._timeout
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
        self.recoveries: list[dict[str, Any]] = []   # one per node brought back
        self.refused_algorithms = 0
        self._lost_at: dict[str, float] = {}          # name -> wall time it was found lost
        self._checking = False
        self._wanted: str | None = None
        self._wanted_now = False        # /algorithm came in the step being reacted to
        self._acked: dict[str, int] = {}
        self._events = self.create_publisher(SimEvent, c.APDS_EVENTS, EVENT)
        # The latest checkpoints, kept here for a restarted node (a latched sample lives in its
        # writer, and the writer dies with the node).
        self._ds_checkpoint: DeliveryStatus | None = None
        self._ss_checkpoints: dict[str, SchedulerState] = {}
        self.create_subscription(DeliveryStatus, c.DS_STATE, self._keep_ds_checkpoint, STATE)
        for name in self._ss.values():
            self.create_subscription(
                SchedulerState, f'/{name}/checkpoint',
                lambda msg, name=name: self._ss_checkpoints.__setitem__(name, msg), STATE)
        self._ds_restore = (self.create_client(SetDeliveryStatus, f'/{c.DS_NODE}/load_checkpoint',
                                               callback_group=self._group)
                            if c.DS_NODE in self._nodes else None)
        self._gate = LockstepParticipant(self, lockstep=self._lockstep, on_step=self._on_step,
                                         idle=self._idle)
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
        value, problem = parse_algorithm(msg.data)
        if problem is None and value not in self._ss:
            problem = f'no SS node for {value} here'
        if problem is not None:
            self.refused_algorithms += 1
            shown = msg.data if len(msg.data) <= 40 else msg.data[:37] + '...'
            reason = f'/algorithm {shown!r} refused: {problem}'
            self.get_logger().error(reason)
            self._events.publish(SimEvent(kind=SimEvent.KIND_REFUSED, topic=c.ALGORITHM,
                                          reason=reason, detail=self.get_name()))
            return
        self._wanted = value
        self._wanted_now = True
        if not self._lockstep:
            self._on_step(-1, 0.0)   # in real time there is no step to wait for

    def _idle(self) -> bool:
        """Lockstep: with no switch wanted and none under way a step without /algorithm
        changes nothing here, so the simulator need not wait for this node in it."""
        return not self.busy and self._wanted in (None, self._algorithm)

    def _on_ss_ready(self, ack: LockstepAck) -> None:
        self._acked[ack.node] = max(int(ack.step), self._acked.get(ack.node, -1))

    def _on_step(self, step: int, t: float) -> None:
        wanted, now = self._wanted, self._wanted_now
        self._wanted_now = False
        if wanted is None or wanted == self._algorithm or self.busy or not self.active:
            return
        if any(not self._nodes[n].alive for n in self._ss.values()):
            return      # an SS is lost: switch once it is back (the heartbeat brings it)
        if self._lockstep:
            self._gate.hold()
        self.busy = True
        self.executor.create_task(self._switch(wanted, step, wait_for_ss=now))

    async def _switch(self, wanted: str, step: int, wait_for_ss: bool = True) -> None:
        """Hand the waiting packages over from the active SS to the ``wanted`` one. Normally
        this starts in the step /algorithm changed, and waits for both SS nodes to finish it;
        a switch put off (a node was being brought back) has no such step to wait for."""
        log = self.get_logger()
        old, new = self._ss[self._algorithm], self._ss[wanted]
        try:
            if self._lockstep and wait_for_ss:
                # Let both SS nodes finish this step first, so the switch falls between steps.
                give_up = time.monotonic() + self._lost_after
                for name in (old, new):
                    while self._acked.get(f'/{name}', -1) < step:
                        if time.monotonic() > give_up:
                            self._found_lost(name, f'did not finish step {step}')
                            return
                        await self._sleep(0.001)
            for name in (old, new):   # a node that died since its ack would hang the switch
                if await self._state(name, quiet=True, timeout=self._lost_after) is None:
                    self._found_lost(name, 'does not answer')
                    return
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

    # --- health and recovery ----------------------------------------------------------------
    async def _check_health_async(self) -> None:
        try:
            await self._check_nodes()
        finally:
            self._checking = False

    async def _check_nodes(self) -> None:
        lost = []
        for name, handle in self._nodes.items():
            state = await self._state(name, quiet=True, timeout=self._heartbeat_timeout)
            why = 'does not answer'
            if state is None:
                handle.misses += 1
            elif self.active and state == State.PRIMARY_STATE_UNCONFIGURED:
                # Restarted since bring-up, with none of its predecessor's state: lost now.
                handle.misses = max(1, self._heartbeat_misses)
                why = 'answers unconfigured (restarted)'
            else:
                handle.misses = 0
            alive = handle.misses < max(1, self._heartbeat_misses)
            if alive != handle.alive:
                handle.alive = alive
                if alive:
                    self.get_logger().info(f'{name} answers again')
                else:
                    self._lost_at[name] = time.monotonic()
                    self.get_logger().error(f'{name} {why}: lost')
            if not handle.alive:
                lost.append(name)
        if lost and self._respawn is not None and self.active and not self.busy:
            await self._recover(lost)

    def _check_health(self) -> None:
        if not self._checking:      # checks run during a switch too; recovery waits for it
            self._checking = True
            self.executor.create_task(self._check_health_async())

    @property
    def _lost_after(self) -> float:
        """Wall s of silence after which a node counts as lost, whatever asked."""
        return max(0.1, self._heartbeat_timeout) * max(1, self._heartbeat_misses)

    def _found_lost(self, name: str, why: str) -> None:
        """A node found lost outside the heartbeat: the next health check brings it back."""
        handle = self._nodes[name]
        if handle.alive:
            handle.alive, handle.misses = False, max(1, self._heartbeat_misses)
            self._lost_at[name] = time.monotonic()
            self.get_logger().error(f'{name} {why}: lost')

    def _keep_ds_checkpoint(self, msg: DeliveryStatus) -> None:
        self._ds_checkpoint = msg

    async def _recover(self, names: list[str]) -> None:
        """Bring lost nodes back, in bring-up order, each as at bring-up plus its checkpoint."""
        self.busy = True
        if self._lockstep:
            self._gate.hold()     # the world waits at the next step until the node is back
        try:
            for name in self._names:
                if name in names and not await self._recover_one(name):
                    break
        finally:
            self.busy = False
            if self._lockstep:
                self._gate.release()

    async def _recover_one(self, name: str) -> bool:
        log = self.get_logger()
        lost_at = self._lost_at.get(name, time.monotonic())
        try:
            made = self._respawn(name)
        except Exception as exc:   # the hook is someone else's code: report, do not die
            log.error(f'{name}: respawn failed: {type(exc).__name__}: {exc}')
            return False
        if not made:
            log.error(f'{name}: cannot be respawned')
            return False
        if not await self._wait_for(name, self._respawn_wait):
            return False
        state = await self._answering(name, self._respawn_wait)
        if state is None:
            return False
        answered = time.monotonic() - lost_at
        if state != State.PRIMARY_STATE_UNCONFIGURED and self._as_brought_up(name, state):
            # Not restarted after all: it was only slow to answer, and is as it should be.
            self._nodes[name].alive, self._nodes[name].misses = True, 0
            log.info(f'{name} answers again, {_LABEL.get(state, state)}')
            return True
        if not await self._bring(name, 'configure'):
            return False
        restored = await self._restore(name)
        idle_ss = self._idle_ss(name)
        if not idle_ss and not await self._bring(name, 'activate'):
            return False
        self._nodes[name].alive, self._nodes[name].misses = True, 0
        took = time.monotonic() - lost_at
        self.recoveries.append({'node': name, 'restored': restored, 'seconds': took,
                                'answered_s': answered})
        log.warning(f'{name} respawned and {"configured" if idle_ss else "active"} again '
                    f'{took:.2f} s after it was found lost (answered after {answered:.2f} s; '
                    f'{restored})')
        return True

    def _await_restart(self, name: str) -> bool:
        """The respawn hook of ``respawn: external``: the node's process is restarted by
        whoever started it; ``_recover_one`` waits for the fresh node to answer."""
        self.get_logger().info(f'{name}: waiting up to {self._respawn_timeout:.0f} s for it '
                               'to be restarted')
        return True

    def _idle_ss(self, name: str) -> bool:
        return name in self._ss.values() and name != self._ss.get(self._algorithm)

    def _as_brought_up(self, name: str, state: int) -> bool:
        """Whether ``state`` is the one bring-up leaves ``name`` in (inactive: the idle SS)."""
        idle = self._idle_ss(name)
        return state == (State.PRIMARY_STATE_INACTIVE if idle else State.PRIMARY_STATE_ACTIVE)

    async def _answering(self, name: str, timeout: float) -> int | None:
        """Wait until a fresh node answers get_state; its state. Its services are visible
        before the other way round is (a new DDS participant), and a request sent too early
        is lost; and a dead process's services stay visible until its DDS lease runs out."""
        give_up = time.monotonic() + timeout
        while time.monotonic() < give_up:
            state = await self._state(name, quiet=True, timeout=0.5)
            if state is not None:
                return state
            await self._sleep(0.05)
        self.get_logger().error(f'{name}: respawned but does not answer')
        return None

    async def _restore(self, name: str) -> str:
        """Load the node's last checkpoint into its fresh replacement (inactive)."""
        if (name == c.DS_NODE and self._ds_restore is not None
                and self._ds_checkpoint is not None):
            res = await self._call(self._ds_restore,
                                   SetDeliveryStatus.Request(status=self._ds_checkpoint))
        elif name == self._ss.get(self._algorithm) and name in self._ss_checkpoints:
            _, set_client = self._snapshot_clients[name]
            res = await self._call(set_client, SetSchedulerState.Request(
                state=self._ss_checkpoints[name]))
        else:
            return 'no checkpoint needed'
        if res is None or not res.success:
            self.get_logger().error(f'{name}: checkpoint not loaded '
                                    f'({res.message if res else "no answer"}); starting afresh')
            return 'checkpoint refused'
        return f'checkpoint: {res.message}'

    @property
    def algorithm(self) -> str:
        """The algorithm in force (its SS node is the active one)."""
        return self._algorithm

    @property
    def active_ss(self) -> str | None:
        return self._ss.get(self._algorithm)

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
    async def _wait_for(self, name: str, timeout: float | None = None) -> bool:
        handle = self._nodes[name]
        waited = 0.0
        while not (handle.change.service_is_ready() and handle.get.service_is_ready()):
            if waited >= (self._timeout if timeout is None else timeout):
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

    async def _state(self, name: str, quiet: bool = False,
                     timeout: float | None = None) -> int | None:
        res = await self._call(self._nodes[name].get, GetState.Request(), quiet=quiet,
                               timeout=timeout)
        return None if res is None else res.current_state.id

    async def _call(self, client: Client, request: Any, quiet: bool = False,
                    timeout: float | None = None) -> Any:
        waited = 0.0
        while not client.service_is_ready():
            if quiet or waited >= self._timeout:
                if not quiet:
                    self.get_logger().error(f'{client.srv_name}: service not available')
                return None
            await self._sleep(0.02)
            waited += 0.02
        future = client.call_async(request)
        timer = self.create_timer(self._timeout if timeout is None else timeout, future.cancel,
                                  callback_group=self._group)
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


def parse_algorithm(text: str) -> tuple[str, str | None]:
    """The algorithm an /algorithm value names, or why it names none. Accepted: FCFS, EDF
    and FIFO (the course simulator's button), in any ASCII letter case, blanks around."""
    if len(text) > MAX_ALGORITHM_CHARS:
        return '', f'{len(text)} characters, more than {MAX_ALGORITHM_CHARS}'
    value = text.strip(' \t\r\n')
    if not value.isascii():
        return '', 'not plain ASCII'
    value = value.upper()
    if value == 'FIFO':
        value = c.FCFS
    if value not in c.ALGORITHMS:
        return '', f'not one of {", ".join(c.ALGORITHMS)} (or FIFO)'
    return value, None


def main(args: list[str] | None = None) -> None:
    run_node(LifecycleManagerNode, args)
