"""The scheduling-service lifecycle node, shared by the FCFS and EDF nodes.

Each SS node is one policy (the design card: swap SS nodes to swap FCFS/EDF). Both stay
configured; the lifecycle manager keeps the one /algorithm names active and, on a switch,
moves the outgoing node's state into the incoming one through the snapshot services while
both are inactive, so no package is lost or selected twice.
"""

from __future__ import annotations

import math

from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn
from std_msgs.msg import String

from apds_interfaces.msg import (
    Availability,
    LockstepAck,
    PackageQueue,
    PackageRequest,
    SchedulerState,
    Selection,
)
from apds_interfaces.srv import GetSchedulerState, SetSchedulerState
from apds_ros2 import constants as c
from apds_ros2.lockstep.participant import LockstepParticipant
from apds_ros2.node_support import declare, guarded
from apds_ros2.qos import qos_for
from apds_ros2.scheduler.machine import SchedulerMachine, SsInputs, SsSnapshot
from apds_ros2.scheduler.policies import Package


def package_from_msg(msg: PackageRequest) -> Package:
    return Package(id=int(msg.id), house_number=int(msg.house_number),
                   location_x=float(msg.location_x), location_y=float(msg.location_y),
                   delivery_time=float(msg.delivery_time), deadline=float(msg.deadline),
                   arrival_time=float(msg.arrival_time))


def package_to_msg(p: Package) -> PackageRequest:
    return PackageRequest(id=p.id, house_number=p.house_number, location_x=p.location_x,
                          location_y=p.location_y, delivery_time=p.delivery_time,
                          deadline=p.deadline, arrival_time=p.arrival_time)


def snapshot_to_msg(s: SsSnapshot) -> SchedulerState:
    return SchedulerState(pending=[package_to_msg(p) for p in s.pending],
                          dispatched_ids=list(s.dispatched_ids), agv_available=s.agv_available)


def snapshot_from_msg(msg: SchedulerState) -> SsSnapshot:
    return SsSnapshot(pending=tuple(package_from_msg(p) for p in msg.pending),
                      dispatched_ids=tuple(int(i) for i in msg.dispatched_ids),
                      agv_available=bool(msg.agv_available))


def valid_package(msg: PackageRequest) -> str | None:
    """Why a queued package cannot be scheduled, or None."""
    values = (msg.location_x, msg.location_y, msg.delivery_time, msg.deadline)
    if msg.id == PackageRequest.ID_UNASSIGNED:
        return 'id is unassigned'
    if not all(math.isfinite(v) for v in values):
        return 'non-finite location, delivery_time or deadline'
    if msg.delivery_time < 0:
        return 'negative delivery_time'
    return None


class SchedulerNode(LifecycleNode):
    """An SS node under ``ALGORITHM``; subclasses name the policy and the node."""

    ALGORITHM = ''
    NODE_NAME = ''

    def __init__(self, **kwargs) -> None:
        super().__init__(self.NODE_NAME, **kwargs)
        self._lockstep = declare(self, 'lockstep', False,
                                 'React to the simulator\'s lockstep ticks instead of /time.')
        self._machine = SchedulerMachine(self.ALGORITHM)
        self._queue: list[Package] | None = None
        self._available: bool | None = None
        self._gate: LockstepParticipant | None = None
        self._pub = None
        self._ready_pub = None
        self._algorithm_seen = False
        self._snapshot_srvs = []
        self._bad_ids: set[int] = set()

    # --- lifecycle ------------------------------------------------------------------------
    @guarded
    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._machine = SchedulerMachine(self.ALGORITHM)
        self._pub = self.create_lifecycle_publisher(Selection, c.SELECTED, qos_for(c.SELECTED))
        self._ready_pub = self.create_publisher(LockstepAck, c.SS_READY, qos_for(c.SS_READY))
        self._snapshot_srvs = [
            self.create_service(GetSchedulerState, c.SS_GET_STATE, self._get_state),
            self.create_service(SetSchedulerState, c.SS_SET_STATE, self._set_state),
        ]
        gate = LockstepParticipant(self, lockstep=self._lockstep, on_step=self._on_step)
        gate.subscribe(PackageQueue, c.REQUEST, self._on_queue)
        gate.subscribe(Availability, c.AVAILABLE, self._on_available)
        if self._lockstep:
            # The manager switches SS nodes between steps: it waits for our word that we are
            # done with the step in which /algorithm changed.
            gate.subscribe(String, c.ALGORITHM, self._on_algorithm)
        gate.join()
        self._gate = gate
        self.get_logger().info(f'configured: {self.ALGORITHM} scheduling service')
        return TransitionCallbackReturn.SUCCESS

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._queue, self._available = None, None
        self.get_logger().info(
            f'active: {self.ALGORITHM} with {self._machine.pending} waiting, '
            f'AGV {"available" if self._machine.agv_available else "busy"}')
        return super().on_activate(state)

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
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
        for pub in (self._pub, self._ready_pub):
            if pub is not None:
                self.destroy_publisher(pub)
        self._pub = self._ready_pub = None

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
            self._machine.load(snapshot_from_msg(request.state))
        except ValueError as exc:
            response.success, response.message = False, f'refused: {exc}'
            return response
        response.success = True
        response.message = (f'loaded {self._machine.pending} waiting, '
                            f'{len(self._machine.dispatched)} dispatched')
        return response

    # --- inputs and reaction ----------------------------------------------------------------
    def _on_queue(self, msg: PackageQueue) -> None:
        if not self.active:
            return
        queue = []
        for p in msg.packages:
            reason = valid_package(p)
            if reason is None:
                queue.append(package_from_msg(p))
            elif p.id not in self._bad_ids:
                self._bad_ids.add(p.id)
                self.get_logger().error(f'package {p.id} cannot be scheduled: {reason}')
        self._queue = queue

    def _on_available(self, msg: Availability) -> None:
        if self.active:
            self._available = bool(msg.available)

    def _on_algorithm(self, msg: String) -> None:
        self._algorithm_seen = True

    def _on_step(self, step: int, t: float) -> None:
        if self._algorithm_seen:
            self._algorithm_seen = False
            self._react(t)
            self._ready_pub.publish(LockstepAck(
                kind=LockstepAck.KIND_DONE, node=self.get_fully_qualified_name(), step=step))
            return
        self._react(t)

    def _react(self, t: float) -> None:
        if not self.active:
            return
        if self._queue is None and self._available is None and not (
                self._machine.agv_available and self._machine.pending):
            return
        inp = SsInputs(t=t, queue=self._queue, available=self._available)
        self._queue, self._available = None, None
        out = self._machine.react(inp)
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
            self.get_logger().info(f'selected package {p.id} for house {p.house_number} '
                                   f'at t={t:.1f} s ({out.pending} waiting)')
