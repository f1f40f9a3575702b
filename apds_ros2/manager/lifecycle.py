"""A generic lifecycle manager, in the spirit of nav2's: ordered bring-up, checked transitions,
reverse teardown, pause/resume, ``manage_nodes``/``is_active`` services, a heartbeat and
respawn. It knows nothing of what the nodes do: what bring-up leaves inactive, what a fresh
node needs after its configure, and what to do around a recovery come from ``ManagerHooks``
(the APDS's are in coordinator.py).

Everything it calls is asynchronous (coroutines awaiting ``call_async``), so nothing blocks the
executor that also spins the nodes it manages. An invalid transition id kills a node on this
rclpy, so the manager reads each node's state before it asks for a transition, and again after.

Recovery (docs/reliability.md): the heartbeat marks a node that no longer answers as lost.
Given a ``respawn`` hook (``ApdsSystem.respawn`` in one process), the manager has a fresh node
of that kind made, configures it, lets the hooks restore it, and activates it as at bring-up.
With ``respawn: external`` (one process per node) whoever started the node restarts its
process, as launch's ``respawn`` does, and the manager only waits for the fresh node to answer.
A node that answers *unconfigured* while the system is up was restarted behind the manager's
back: it is lost at once and brought back the same way. Every change in a node's health is
published as a ManagedNodeEvent on /apds/lifecycle/events, and logged.
"""

from __future__ import annotations

import time
from collections.abc import Awaitable, Callable

from lifecycle_msgs.msg import State
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup
from rclpy.node import Node
from std_srvs.srv import Trigger

from apds_interfaces.msg import ManagedNodeEvent
from apds_interfaces.srv import ManageNodes
from apds_ros2 import constants as c
from apds_ros2.manager.transitions import LABEL, TransitionCaller
from apds_ros2.node_support import declare
from apds_ros2.qos import qos_for

Respawn = Callable[[str], bool]  # make a fresh node of that name and spin it; False: cannot
RESPAWN_NONE = 'none'           # nothing restarts a lost node (unless a hook is given in code)
RESPAWN_EXTERNAL = 'external'   # its process is restarted from outside: wait for it
RESPAWN_MODES = (RESPAWN_NONE, RESPAWN_EXTERNAL)


class ManagerHooks:
    """What a lifecycle manager asks of the system it manages; these defaults bring every
    node to active and restore nothing. Coroutines run on the manager's executor."""

    async def before_activate(self, name: str) -> bool:
        """Called before bring-up activates ``name``: may wait; False gives the bring-up up."""
        return True

    def stays_inactive(self, name: str) -> bool:
        """Whether bring-up and resume leave ``name`` configured but inactive."""
        return False

    async def after_configure(self, name: str) -> str:
        """A respawned ``name`` is configured: load what it needs; what was done, in words."""
        return 'nothing to restore'

    def on_up(self) -> None:
        """Bring-up has finished: every node is where it should be."""

    def recovery(self, started: bool) -> None:
        """A recovery starts (True) or ends (False): e.g. hold the world meanwhile."""

    def summary(self) -> str:
        """A few words on the system's state, for the log and ``is_active``."""
        return ''


class LifecycleManager(TransitionCaller, Node):
    """Brings an ordered list of lifecycle nodes up and down and watches their health."""

    def __init__(self, node_name: str, default_nodes: list[str], *,
                 respawn: Respawn | None = None, **kwargs) -> None:
        Node.__init__(self, node_name, **kwargs)
        self.hooks = ManagerHooks()
        self.names: list[str] = declare(
            self, 'node_names', default_nodes,
            'Managed nodes in bring-up order (teardown is the reverse).')
        autostart = declare(self, 'autostart', True, 'Bring the nodes up at start.')
        timeout = declare(self, 'transition_timeout', 10.0,
                          'wall s a service call may take before it counts as failed', low=0.0)
        heartbeat = declare(self, 'heartbeat_period', 1.0,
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
        if respawn_mode not in RESPAWN_MODES:
            raise ValueError(f'respawn must be one of {RESPAWN_MODES}, not {respawn_mode!r}')
        external = respawn is None and respawn_mode == RESPAWN_EXTERNAL
        self._respawn = self._await_restart if external else respawn
        # wall s a respawned node may take to answer: a process restart takes seconds more
        self._respawn_wait = self._respawn_timeout if external else timeout
        TransitionCaller.__init__(self, self.names, MutuallyExclusiveCallbackGroup(), timeout)
        self.active = False
        self.busy = False
        self.recoveries: list[dict] = []              # one per node brought back
        self._alive = dict.fromkeys(self.names, True)
        self._misses = dict.fromkeys(self.names, 0)   # health checks missed in a row
        self._lost_at: dict[str, float] = {}          # name -> wall time it was found lost
        self._checking = False
        self._health = self.create_publisher(ManagedNodeEvent, c.LIFECYCLE_EVENTS,
                                             qos_for(c.LIFECYCLE_EVENTS))
        self.create_service(ManageNodes, c.MANAGE_NODES, self._manage)
        self.create_service(Trigger, c.IS_ACTIVE, self._is_active)
        if heartbeat > 0:
            self.create_timer(heartbeat, self._check_health, callback_group=self.group)
        self._start_timer = self.create_timer(0.0, self._autostart_once) if autostart else None

    # --- bring-up and teardown --------------------------------------------------------------
    def _autostart_once(self) -> None:
        # An executor may have queued several expiries of the timer before it is destroyed.
        if self._start_timer is None:
            return
        self.destroy_timer(self._start_timer)
        self._start_timer = None
        self.executor.create_task(self.startup())

    async def startup(self) -> bool:
        """Configure every node in order, then activate them in order (as the hooks say)."""
        log = self.get_logger()
        if self.busy:
            log.error('startup refused: another bring-up or switch is under way')
            return False
        self.busy = True
        try:
            for name in self.names:
                if not await self.wait_for(name):
                    return False
            for name in self.names:
                if not await self.bring(name, 'configure'):
                    return False
            for name in self.names:
                if not await self.hooks.before_activate(name):
                    return False
                if not self.hooks.stays_inactive(name) and not await self.bring(name, 'activate'):
                    return False
            self.active = True
            summary = self.hooks.summary()
            log.info(f'all up: {", ".join(self.names)}' + (f'; {summary}' if summary else ''))
        finally:
            self.busy = False
        self.hooks.on_up()
        return True

    async def teardown(self, shutdown: bool) -> bool:
        """Deactivate and clean up in reverse order (and shut down if asked)."""
        ok = True
        self.active = False
        for name in reversed(self.names):
            state = await self.state(name)
            if state == State.PRIMARY_STATE_ACTIVE:
                ok &= await self.bring(name, 'deactivate')
                state = State.PRIMARY_STATE_INACTIVE
            if state == State.PRIMARY_STATE_INACTIVE:
                ok &= await self.bring(name, 'cleanup')
                state = State.PRIMARY_STATE_UNCONFIGURED
            if shutdown:
                ok &= await self.bring(name, 'shutdown')
        return ok

    async def pause(self) -> bool:
        """Deactivate the active nodes in reverse order; they keep their configuration."""
        ok = True
        for name in reversed(self.names):
            if await self.state(name) == State.PRIMARY_STATE_ACTIVE:
                ok &= await self.bring(name, 'deactivate')
        self.active = False
        return ok

    async def resume(self) -> bool:
        """Activate again, in order, what bring-up activates."""
        ok = True
        for name in self.names:
            if self.hooks.stays_inactive(name):
                continue
            if await self.state(name) == State.PRIMARY_STATE_INACTIVE:
                ok &= await self.bring(name, 'activate')
        self.active = ok
        return ok

    # --- health -----------------------------------------------------------------------------
    def lost_nodes(self) -> list[str]:
        return [n for n in self.names if not self._alive[n]]

    def is_lost(self, name: str) -> bool:
        return not self._alive[name]

    @property
    def lost_after(self) -> float:
        """Wall s of silence after which a node counts as lost, whatever asked."""
        return max(0.1, self._heartbeat_timeout) * max(1, self._heartbeat_misses)

    def found_lost(self, name: str, why: str) -> None:
        """``name`` does not do its part: lost (the next health check brings it back)."""
        if self._alive[name]:
            self._alive[name], self._misses[name] = False, max(1, self._heartbeat_misses)
            self._lost_at[name] = time.monotonic()
            self.get_logger().error(f'{name} {why}: lost')
            self._tell(ManagedNodeEvent.KIND_LOST, name, reason=why)

    def _back(self, name: str) -> float:
        """``name`` is where it should be again; wall s since it was found lost."""
        self._alive[name], self._misses[name] = True, 0
        return time.monotonic() - self._lost_at.get(name, time.monotonic())

    def _tell(self, kind: int, name: str, reason: str = '', detail: str = '',
              since_lost: float = 0.0) -> None:
        sec, nanosec = divmod(time.time_ns(), 1_000_000_000)
        event = ManagedNodeEvent(kind=kind, node=name, reason=reason, detail=detail,
                                 since_lost=float(since_lost))
        event.stamp.sec, event.stamp.nanosec = sec, nanosec
        self._health.publish(event)

    def _check_health(self) -> None:
        if not self._checking:      # checks run during a switch too; recovery waits for it
            self._checking = True
            self.executor.create_task(self._check_health_async())

    async def _check_health_async(self) -> None:
        try:
            await self._check_nodes()
        finally:
            self._checking = False

    async def _check_nodes(self) -> None:
        misses = max(1, self._heartbeat_misses)
        for name in self.names:
            state = await self.state(name, quiet=True, timeout=self._heartbeat_timeout)
            if state is None:
                self._misses[name] += 1
                if self._misses[name] >= misses:
                    self.found_lost(name, 'does not answer')
            elif self.active and state == State.PRIMARY_STATE_UNCONFIGURED:
                # Restarted since bring-up, with none of its predecessor's state: lost now.
                self.found_lost(name, 'answers unconfigured (restarted)')
            elif not self._alive[name]:
                since = self._back(name)
                self.get_logger().info(f'{name} answers again')
                self._tell(ManagedNodeEvent.KIND_ANSWERS_AGAIN, name, since_lost=since)
            else:
                self._misses[name] = 0
        lost = self.lost_nodes()
        if lost and self._respawn is not None and self.active and not self.busy:
            await self._recover(lost)

    # --- recovery ---------------------------------------------------------------------------
    async def _recover(self, names: list[str]) -> None:
        """Bring lost nodes back, in bring-up order, each as at bring-up plus its restore."""
        self.busy = True
        self.hooks.recovery(True)
        try:
            for name in self.names:
                if name in names and not await self._recover_one(name):
                    break
        finally:
            self.busy = False
            self.hooks.recovery(False)

    def _cannot(self, name: str, reason: str) -> bool:
        self.get_logger().error(f'{name}: {reason}')
        self._tell(ManagedNodeEvent.KIND_RESPAWN_FAILED, name, reason=reason)
        return False

    async def _recover_one(self, name: str) -> bool:
        log = self.get_logger()
        lost_at = self._lost_at.get(name, time.monotonic())
        try:
            made = self._respawn(name)
        except Exception as exc:   # the hook is someone else's code: report, do not die
            return self._cannot(name, f'respawn failed: {type(exc).__name__}: {exc}')
        if not made:
            return self._cannot(name, 'cannot be respawned')
        if not await self.wait_for(name, self._respawn_wait):
            return self._cannot(name, 'respawned but its lifecycle services are not found')
        state = await self._answering(name, self._respawn_wait)
        if state is None:
            return self._cannot(name, 'respawned but does not answer')
        answered = time.monotonic() - lost_at
        idle = self.hooks.stays_inactive(name)
        brought_up = State.PRIMARY_STATE_INACTIVE if idle else State.PRIMARY_STATE_ACTIVE
        if state == brought_up:
            # Not restarted after all: it was only slow to answer, and is as it should be.
            since = self._back(name)
            log.info(f'{name} answers again, {LABEL.get(state, state)}')
            self._tell(ManagedNodeEvent.KIND_ANSWERS_AGAIN, name, since_lost=since)
            return True
        if not await self.bring(name, 'configure'):
            return self._cannot(name, 'respawned but not configured')
        restored = await self.hooks.after_configure(name)
        if not idle and not await self.bring(name, 'activate'):
            return self._cannot(name, 'respawned but not activated')
        took = self._back(name)
        self.recoveries.append({'node': name, 'restored': restored, 'seconds': took,
                                'answered_s': answered})
        where = 'configured' if idle else 'active'
        log.warning(f'{name} respawned and {where} again {took:.2f} s after it was found lost '
                    f'(answered after {answered:.2f} s; {restored})')
        self._tell(ManagedNodeEvent.KIND_RESPAWNED, name, detail=f'{where}; {restored}',
                   since_lost=took)
        return True

    def _await_restart(self, name: str) -> bool:
        """The respawn hook of ``respawn: external``: the node's process is restarted by
        whoever started it; ``_recover_one`` waits for the fresh node to answer."""
        self.get_logger().info(f'{name}: waiting up to {self._respawn_timeout:.0f} s for it '
                               'to be restarted')
        return True

    async def _answering(self, name: str, timeout: float) -> int | None:
        """Wait until a fresh node answers get_state; its state. Its services are visible
        before the other way round is (a new DDS participant), and a request sent too early
        is lost; and a dead process's services stay visible until its DDS lease runs out."""
        give_up = time.monotonic() + timeout
        while time.monotonic() < give_up:
            state = await self.state(name, quiet=True, timeout=0.5)
            if state is not None:
                return state
            await self.sleep(0.05)
        return None

    # --- services ---------------------------------------------------------------------------
    def _manage(self, request: ManageNodes.Request,
                response: ManageNodes.Response) -> ManageNodes.Response:
        """Start the command and answer at once: rclpy 7.1's EventsExecutor (the one the nodes
        spin on) cannot answer a service from a coroutine, and a command awaits transitions.
        The answer says whether the command was accepted; its end shows in ``~/is_active``,
        the managed nodes' transition events and the log."""
        actions = {
            ManageNodes.Request.STARTUP: ('STARTUP', self.startup),
            ManageNodes.Request.PAUSE: ('PAUSE', self.pause),
            ManageNodes.Request.RESUME: ('RESUME', self.resume),
            ManageNodes.Request.RESET: ('RESET', lambda: self.teardown(shutdown=False)),
            ManageNodes.Request.SHUTDOWN: ('SHUTDOWN', lambda: self.teardown(shutdown=True)),
        }
        named = actions.get(request.command)
        if named is None:
            response.success, response.message = False, f'unknown command {request.command}'
            return response
        if self.busy:
            response.success, response.message = False, 'refused: a command is under way'
            return response
        name, action = named
        self.executor.create_task(self._command(name, action))
        response.success, response.message = True, f'{name} started'
        return response

    async def _command(self, name: str, action: Callable[[], Awaitable[bool]]) -> None:
        # STARTUP holds ``busy`` itself (it refuses to run beside a switch or another start).
        hold = name != 'STARTUP'
        if hold:
            self.busy = True
        try:
            ok = bool(await action())
        finally:
            if hold:
                self.busy = False
        log = self.get_logger()
        (log.info if ok else log.error)(f'manage_nodes {name}: '
                                        + ('done' if ok else 'failed (see above)'))

    def _is_active(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        lost = self.lost_nodes()
        response.success = self.active and not lost
        summary = self.hooks.summary()
        response.message = (f'active{", " + summary if summary else ""}' if response.success
                            else f'not active (lost: {", ".join(lost) or "none"})')
        return response
