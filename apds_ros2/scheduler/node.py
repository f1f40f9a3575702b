"""The scheduling-service lifecycle node, shared by the FCFS and EDF nodes.

Each SS node is one policy (the design card: swap SS nodes to swap FCFS/EDF). Both stay
configured; the lifecycle manager keeps the one /algorithm names active and, on a switch,
moves the outgoing node's state into the incoming one through the snapshot services while
both are inactive, so no package is lost or selected twice.

Recovery (docs/reliability.md): the active SS checkpoints its state on ``~/checkpoint``
(latched) whenever it changes; the lifecycle manager keeps the latest and loads it into a
restarted SS before activating it. A selection the DS never received (it was down) is sent
again: while the DS reports itself idle at the station, a package this SS dispatched that is
still in the ECS queue was lost on the way, and is selected again (the DS ignores a repeat).
"""

from __future__ import annotations

from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn
from std_msgs.msg import String

from apds_interfaces.msg import (
    Availability,
    DeliveryStatus,
    LockstepAck,
    PackageQueue,
    PackageRequest,
    SchedulerState,
    Selection,
)
from apds_interfaces.srv import GetSchedulerState, SetSchedulerState
from apds_ros2 import constants as c
from apds_ros2.lockstep.join import JOIN_SETTLE_PARAMETER, join_when_settled
from apds_ros2.lockstep.participant import LockstepParticipant
from apds_ros2.messages import (
    message_problem,
    package_from_msg,
    package_to_msg,
    snapshot_from_msg,
    snapshot_to_msg,
)
from apds_ros2.node_support import declare, guarded
from apds_ros2.package import Package, package_problem
from apds_ros2.qos import STATE, qos_for
from apds_ros2.scheduler.machine import SchedulerMachine, SsInputs

CHECKPOINT = c.SS_CHECKPOINT    # SchedulerState, latched: the active SS's state, for recovery


class SchedulerNode(LifecycleNode):
    """An SS node under ``ALGORITHM``; subclasses name the policy and the node."""

    ALGORITHM = ''
    NODE_NAME = ''

    def __init__(self, **kwargs) -> None:
        super().__init__(self.NODE_NAME, **kwargs)
        self._lockstep = declare(self, 'lockstep', False,
                                 'React to the simulator\'s lockstep ticks instead of /time.')
        self._join_settle = declare(self, *JOIN_SETTLE_PARAMETER, low=0.0)
        self._resend_after = declare(
            self, 'resend_after', 1.0, 's: select again a package dispatched this long ago '
            'that the DS, idle at the station, never took', low=0.0)
        self._machine = SchedulerMachine(self.ALGORITHM)
        self._queue: list[Package] | None = None
        self._available: bool | None = None
        self._gate: LockstepParticipant | None = None
        self._pub = None
        self._ready_pub = None
        self._checkpoint_pub = None
        self._algorithm_seen = False
        self._switch_step = False                     # the last step brought /algorithm
        self._snapshot_srvs = []
        self._bad_ids: set[int] = set()
        self._last_queue: list[PackageRequest] = []   # the latest ECS queue, raw
        self._ds: DeliveryStatus | None = None        # the DS's latest status
        self._sent_at: dict[int, float] = {}          # id -> sim time this node (re)sent it
        self._active_since: float | None = None       # sim time of the first step active
        self._checkpoint_key: tuple | None = None
        self._last_t = 0.0                            # sim time of the last reaction
        self.resent = 0                               # selections sent again (recovery)

    # --- lifecycle ------------------------------------------------------------------------
    @guarded
    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._machine = SchedulerMachine(self.ALGORITHM)
        self._pub = self.create_lifecycle_publisher(Selection, c.SELECTED, qos_for(c.SELECTED))
        self._ready_pub = self.create_publisher(LockstepAck, c.SS_READY, qos_for(c.SS_READY))
        self._checkpoint_pub = self.create_publisher(SchedulerState, CHECKPOINT, STATE)
        self._snapshot_srvs = [
            self.create_service(GetSchedulerState, c.SS_GET_STATE, self._get_state),
            self.create_service(SetSchedulerState, c.SS_SET_STATE, self._set_state),
        ]
        gate = LockstepParticipant(self, lockstep=self._lockstep, on_step=self._on_step,
                                   idle=self._idle)
        inputs = [gate.subscribe(PackageQueue, c.REQUEST, self._on_queue),
                  gate.subscribe(Availability, c.AVAILABLE, self._on_available),
                  gate.subscribe(DeliveryStatus, c.DS_STATE, self._on_ds_status)]
        if self._lockstep:
            # The manager switches SS nodes between steps: it waits for our word that we are
            # done with the step in which /algorithm changed.
            inputs.append(gate.subscribe(String, c.ALGORITHM, self._on_algorithm))
        self._gate = gate
        join_when_settled(self, gate, inputs, self._join_settle)
        self.get_logger().info(f'configured: {self.ALGORITHM} scheduling service')
        return TransitionCallbackReturn.SUCCESS

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._queue, self._available = None, None
        self._sent_at, self._active_since = {}, None
        self.get_logger().info(
            f'active: {self.ALGORITHM} with {self._machine.pending} waiting, '
            f'AGV {"available" if self._machine.agv_available else "busy"}')
        result = super().on_activate(state)
        self._checkpoint(force=True)     # what the manager would restore from now on
        return result

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        # Inputs received since the last reaction (real time: no tick came before the switch)
        # go into the machine unreacted to, so the snapshot handed over carries them.
        if self._queue is not None or self._available is not None:
            self._machine.observe(SsInputs(t=self._last_t, queue=self._queue,
                                           available=self._available))
            self._queue, self._available = None, None
        self.get_logger().info(f'inactive: {self._machine.pending} waiting handed over')
        return super().on_deactivate(state)

    @guarded
    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._teardown()
        return TransitionCallbackReturn.SUCCESS

    @guarded
    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._teardown()
        return TransitionCallbackReturn.SUCCESS

    def _teardown(self) -> None:
        if self._gate is not None:
            self._gate.close()
            self._gate = None
        for srv in self._snapshot_srvs:
            self.destroy_service(srv)
        self._snapshot_srvs = []
        for pub in (self._pub, self._ready_pub, self._checkpoint_pub):
            if pub is not None:
                self.destroy_publisher(pub)
        self._pub = self._ready_pub = self._checkpoint_pub = None

    @property
    def active(self) -> bool:
        return self._pub is not None and self._pub.is_activated

    # --- hand-over services -----------------------------------------------------------------
    def _get_state(self, request: GetSchedulerState.Request,
                   response: GetSchedulerState.Response) -> GetSchedulerState.Response:
        response.state = snapshot_to_msg(self._machine.snapshot())
        return response

    def _set_state(self, request: SetSchedulerState.Request,
                   response: SetSchedulerState.Response) -> SetSchedulerState.Response:
        if self.active:
            response.success, response.message = False, 'refused: node is active'
            return response
        try:
            snap = snapshot_from_msg(request.state)
            bad = [p.id for p in snap.pending if package_problem(p) is not None]
            if bad:
                raise ValueError(f'waiting package(s) {bad[:5]} cannot be scheduled')
            both = {p.id for p in snap.pending} & set(snap.dispatched_ids)
            if both:   # selected again, they could be delivered twice
                raise ValueError(f'package(s) {sorted(both)[:5]} both waiting and dispatched')
            self._machine.load(snap)
        except ValueError as exc:
            response.success, response.message = False, f'refused: {exc}'
            return response
        response.success = True
        response.message = (f'loaded {self._machine.pending} waiting, '
                            f'{len(self._machine.dispatched)} dispatched')
        return response

    # --- inputs and reaction ----------------------------------------------------------------
    def _on_queue(self, msg: PackageQueue) -> None:
        self._last_queue = list(msg.packages)
        if not self.active:
            return
        queue = []
        for p in msg.packages:
            reason = message_problem(p)
            if reason is None:
                queue.append(package_from_msg(p))
            elif p.id not in self._bad_ids:
                self._bad_ids.add(p.id)
                self.get_logger().error(f'package {p.id} cannot be scheduled: {reason}')
        self._queue = queue

    def _on_available(self, msg: Availability) -> None:
        if self.active:
            self._available = bool(msg.available)

    def _on_ds_status(self, msg: DeliveryStatus) -> None:
        self._ds = msg

    def _on_algorithm(self, msg: String) -> None:
        self._algorithm_seen = True

    def _idle(self) -> bool:
        """Lockstep: inactive, this node publishes nothing without input; but in the step that
        brought /algorithm the manager may activate it before the next (docs/lockstep.md)."""
        return not self.active and not self._switch_step

    def _on_step(self, step: int, t: float) -> None:
        self._switch_step = self._algorithm_seen
        if self._algorithm_seen:
            self._algorithm_seen = False
            self._react(t)
            self._ready_pub.publish(LockstepAck(
                kind=LockstepAck.KIND_DONE, node=self.get_fully_qualified_name(), step=step))
            return
        self._react(t)

    def _react(self, t: float) -> None:
        self._last_t = t
        if not self.active:
            return
        if self._active_since is None:
            self._active_since = t
        lost = self._lost_selection(t)
        if lost is None and self._availability_lost(t):
            self._available = True
        if lost is None and self._queue is None and self._available is None and not (
                self._machine.agv_available and self._machine.pending):
            return
        # Sending a lost selection again is this step's selection: the machine makes none.
        available = False if lost is not None else self._available
        inp = SsInputs(t=t, queue=self._queue, available=available)
        self._queue, self._available = None, None
        out = self._machine.react(inp)
        if lost is not None:
            self._send_again(lost, t, out.pending)
        for p in out.arrived:
            self.get_logger().info(f'package {p.id} arrived at t={t:.1f} s '
                                   f'(house {p.house_number}, deadline {p.deadline:g} s)')
        for pid in out.withdrawn:
            self.get_logger().warning(f'package {pid} left the ECS queue before selection')
        if out.selected is not None:
            p = out.selected
            self._gate.publish(self._pub, Selection(
                package=package_to_msg(p), algorithm=self.ALGORITHM, pending=out.pending,
                time=t))
            self._sent_at[p.id] = t
            self.get_logger().info(f'selected package {p.id} for house {p.house_number} '
                                   f'at t={t:.1f} s ({out.pending} waiting)')
        self._checkpoint(force=bool(out.arrived or out.withdrawn))

    # --- recovery -------------------------------------------------------------------------
    def _lost_selection(self, t: float) -> PackageRequest | None:
        """A package this SS dispatched that the DS never took, or None.

        Only while the DS says it is idle at the station (nothing on board, nothing kept):
        then a dispatched package still in the ECS queue cannot be on its way, unless it was
        sent less than ``resend_after`` ago (the DS's word about it may still be coming; a
        package dispatched before this node was active counts as sent when it became active).
        """
        ds = self._ds
        if (ds is None or ds.phase != DeliveryStatus.PHASE_AT_STATION or ds.package_id
                or ds.waiting.id):
            return None
        dispatched = self._machine.dispatched
        for p in sorted(self._last_queue, key=lambda p: p.id):
            if p.id in dispatched and message_problem(p) is None:
                sent = self._sent_at.get(p.id, self._active_since)
                if t - sent >= self._resend_after - 1e-9:
                    return p
        return None

    def _availability_lost(self, t: float) -> bool:
        """The DS waits at the station, has said so, and nothing this SS dispatched is still
        queued, yet this SS thinks the AGV busy: the DS's word came while this node was down
        (a restarted SS loads a checkpoint taken before it)."""
        ds = self._ds
        if (self._machine.agv_available or self._available is not None or ds is None
                or not ds.announced
                or ds.phase != DeliveryStatus.PHASE_AT_STATION or ds.package_id or ds.waiting.id
                or t - self._active_since < self._resend_after - 1e-9):
            return False
        dispatched = self._machine.dispatched
        if any(p.id in dispatched for p in self._last_queue):
            return False
        self.get_logger().warning(f'the DS waits at the station but its word never came: the '
                                  f'AGV is taken as available at t={t:.1f} s')
        self.resent += 1
        return True

    def _send_again(self, p: PackageRequest, t: float, pending: int) -> None:
        self._sent_at[p.id] = t
        self.resent += 1
        self._gate.publish(self._pub, Selection(
            package=p, algorithm=self.ALGORITHM, pending=pending, time=t))
        self.get_logger().warning(
            f'package {p.id} was selected but the DS, idle at the station, never took it: '
            f'selected again at t={t:.1f} s')

    def _checkpoint(self, force: bool = False) -> None:
        """Publish the state on ~/checkpoint if it changed (active node only)."""
        m = self._machine
        key = (m.pending, len(m.dispatched), m.agv_available)
        if self._checkpoint_pub is None or not self.active or (
                not force and key == self._checkpoint_key):
            return
        self._checkpoint_key = key
        self._checkpoint_pub.publish(snapshot_to_msg(m.snapshot()))
