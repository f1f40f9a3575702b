"""The scheduling-service lifecycle node, shared by the FCFS and EDF nodes.

Each SS node is one policy (the design card: swap SS nodes to swap FCFS/EDF). Both stay
configured; the lifecycle manager keeps the one /algorithm names active and, on a switch,
moves the outgoing node's state into the incoming one through the snapshot services while
both are inactive, so no package is lost or selected twice.

Recovery (docs/reliability.md): the active SS checkpoints its state on ``~/checkpoint``
(latched) whenever it changes; the lifecycle manager keeps the latest and loads it into a
restarted SS before activating it. Whether a selection the DS never received is sent again,
and whether the AGV is taken as available from the DS's status, the machine decides
(scheduler/machine.py) from the DS's status and the latest queue, which this node feeds it.
"""

from __future__ import annotations

from rclpy.lifecycle import LifecycleState, TransitionCallbackReturn
from std_msgs.msg import String

from apds_interfaces.msg import (
    Availability,
    DeliveryStatus,
    LockstepAck,
    PackageQueue,
    SchedulerState,
    Selection,
)
from apds_interfaces.srv import GetSchedulerState, SetSchedulerState
from apds_ros2 import constants as c
from apds_ros2.lifecycle_node import ApdsLifecycleNode
from apds_ros2.messages import (
    ds_view_from_msg,
    package_from_msg,
    package_to_msg,
    snapshot_from_msg,
    snapshot_to_msg,
    vehicle_of,
)
from apds_ros2.node_support import declare, guarded
from apds_ros2.package import Package, package_problem
from apds_ros2.qos import STATE, fleet_reader
from apds_ros2.scheduler.fleet import FleetSchedulerMachine
from apds_ros2.scheduler.machine import DsView, SchedulerMachine, SsInputs

CHECKPOINT = c.SS_CHECKPOINT    # SchedulerState, latched: the active SS's state, for recovery


class SchedulerNode(ApdsLifecycleNode):
    """An SS node under ``ALGORITHM``; subclasses name the policy and the node."""

    ALGORITHM = ''
    NODE_NAME = ''

    def __init__(self, **kwargs) -> None:
        super().__init__(self.NODE_NAME, **kwargs)
        self._resend_after = declare(
            self, 'resend_after', 1.0, 's: select again a package dispatched this long ago '
            'that the DS, idle at the station, never took', low=0.0)
        self._vehicles = declare(self, 'vehicles', 1, "a fleet's vehicles this SS dispatches "
                                 'to (docs/fleet.md); 1: the course\'s one AGV', low=1)
        self._machine = self._new_machine()
        self._fleet_available: dict[int, bool] = {}    # a fleet's, heard since the reaction
        self._fleet_ds: dict[int, DsView] = {}
        # Inputs heard since the last reaction (None: none came).
        self._queue: list[Package] | None = None
        self._available: bool | None = None
        self._seen: list[Package] | None = None       # the latest ECS queue, unchecked
        self._ds: DsView | None = None                # the DS's latest status
        self._ready_pub = None
        self._checkpoint_pub = None
        self._algorithm_seen = False
        self._switch_step = False                     # the last step brought /algorithm
        self._bad_ids: set[int] = set()
        self._checkpoint_key: tuple | None = None
        self._last_t = 0.0                            # sim time of the last reaction
        self.resent = 0                               # selections sent again (recovery)

    def _new_machine(self) -> SchedulerMachine:
        if self._vehicles > 1:
            return FleetSchedulerMachine(self.ALGORITHM, resend_after=self._resend_after,
                                         vehicles=self._vehicles)
        return SchedulerMachine(self.ALGORITHM, resend_after=self._resend_after)

    @property
    def buffered(self) -> bool:
        """A queue and an availability heard and not yet reacted to (read by tests)."""
        return self._queue is not None and self._available is not None

    # --- lifecycle ------------------------------------------------------------------------
    @guarded
    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._machine = self._new_machine()
        self.lifecycle_publishers([(c.SELECTED, Selection)])
        self._ready_pub = self.plain_publisher(LockstepAck, c.SS_READY)
        self._checkpoint_pub = self.plain_publisher(SchedulerState, CHECKPOINT, STATE)
        self.service(GetSchedulerState, c.SS_GET_STATE, self._get_state)
        self.service(SetSchedulerState, c.SS_SET_STATE, self._set_state)
        gate = self.make_gate(self._on_step, idle=self._idle)
        if self._vehicles > 1:     # a fleet: N DSs on /apds/available, each its own status
            inputs = [gate.subscribe(PackageQueue, c.REQUEST, self._on_queue),
                      gate.subscribe(Availability, c.AVAILABLE, self._on_available,
                                     fleet_reader(c.AVAILABLE, self._vehicles))]
            inputs += [gate.subscribe(DeliveryStatus, c.for_vehicle(c.DS_STATE, k),
                                      lambda msg, k=k: self._on_fleet_ds(k, msg))
                       for k in range(1, self._vehicles + 1)]
        else:
            inputs = [gate.subscribe(PackageQueue, c.REQUEST, self._on_queue),
                      gate.subscribe(Availability, c.AVAILABLE, self._on_available),
                      gate.subscribe(DeliveryStatus, c.DS_STATE, self._on_ds_status)]
        if self._lockstep:
            # The manager switches SS nodes between steps: it waits for our word that we are
            # done with the step in which /algorithm changed.
            inputs.append(gate.subscribe(String, c.ALGORITHM, self._on_algorithm))
        self.join_when_settled(inputs)
        self.get_logger().info(f'configured: {self.ALGORITHM} scheduling service')
        return TransitionCallbackReturn.SUCCESS

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._queue, self._available = None, None
        self._fleet_available = {}
        self._machine.activated()
        self.get_logger().info(
            f'active: {self.ALGORITHM} with {self._machine.pending} waiting, '
            f'AGV {"available" if self._machine.agv_available else "busy"}')
        result = super().on_activate(state)
        self._checkpoint(force=True)     # what the manager would restore from now on
        return result

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        # Inputs received since the last reaction (real time: no tick came before the switch)
        # go into the machine unreacted to, so the snapshot handed over carries them.
        if self._queue is not None or self._available is not None or self._fleet_available:
            self._machine.observe(SsInputs(t=self._last_t, queue=self._queue,
                                           available=self._available,
                                           fleet_available=tuple(
                                               sorted(self._fleet_available.items()))))
            self._queue, self._available, self._fleet_available = None, None, {}
        self.get_logger().info(f'inactive: {self._machine.pending} waiting handed over')
        return super().on_deactivate(state)

    def _teardown(self) -> None:
        super()._teardown()
        self._ready_pub = self._checkpoint_pub = None

    # --- hand-over services -----------------------------------------------------------------
    def _get_state(self, request: GetSchedulerState.Request,
                   response: GetSchedulerState.Response) -> GetSchedulerState.Response:
        response.state = snapshot_to_msg(self._machine.snapshot())
        return response

    def _set_state(self, request: SetSchedulerState.Request,
                   response: SetSchedulerState.Response) -> SetSchedulerState.Response:
        def load() -> str:
            self._machine.load(snapshot_from_msg(request.state))
            return (f'loaded {self._machine.pending} waiting, '
                    f'{len(self._machine.dispatched)} dispatched')
        return self.answer_load(response, load)

    # --- inputs and reaction ----------------------------------------------------------------
    def _on_queue(self, msg: PackageQueue) -> None:
        # Converted once; when every package can be scheduled, queue and seen are one list,
        # which the machine reads once (docs/scheduling.md, "cost of a reaction").
        packages = [package_from_msg(p) for p in msg.packages]
        self._seen = packages
        if not self.active:
            return
        bad = [(p, reason) for p in packages if (reason := package_problem(p)) is not None]
        for p, reason in bad:
            if p.id not in self._bad_ids:
                self._bad_ids.add(p.id)
                self.get_logger().error(f'package {p.id} cannot be scheduled: {reason}')
        self._queue = [p for p in packages if package_problem(p) is None] if bad else packages

    def _on_available(self, msg: Availability) -> None:
        if not self.active:
            return
        if self._vehicles > 1:
            vehicle = vehicle_of(msg.vehicle)
            if vehicle > self._vehicles:
                self.get_logger().error(f'ignored availability of unknown vehicle {vehicle} '
                                        f'(vehicles: 1..{self._vehicles})')
                return
            self._fleet_available[vehicle] = bool(msg.available)
        else:
            self._available = bool(msg.available)

    def _on_fleet_ds(self, vehicle: int, msg: DeliveryStatus) -> None:
        self._fleet_ds[vehicle] = ds_view_from_msg(msg)

    def _on_ds_status(self, msg: DeliveryStatus) -> None:
        self._ds = ds_view_from_msg(msg)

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
        inp = SsInputs(t=t, queue=self._queue, available=self._available, ds=self._ds,
                       seen=self._seen,
                       fleet_available=tuple(sorted(self._fleet_available.items())),
                       fleet_ds=tuple(sorted(self._fleet_ds.items())))
        self._queue, self._available, self._ds, self._seen = None, None, None, None
        self._fleet_available, self._fleet_ds = {}, {}
        out = self._machine.react(inp)
        log = self.get_logger()
        if out.assumed_available:
            self.resent += 1
            log.warning(f'the DS waits at the station but its word never came: the '
                        f'AGV is taken as available at t={t:.1f} s')
        if not out.reacted:
            return
        if out.resent is not None:
            self.resent += 1
            self._select(out.resent, t, out.pending, out.resent_to)
            log.warning(f'package {out.resent.id} was selected but the DS, idle at the '
                        f'station, never took it: selected again at t={t:.1f} s')
        for p in out.arrived:
            log.info(f'package {p.id} arrived at t={t:.1f} s '
                     f'(house {p.house_number}, deadline {p.deadline:g} s)')
        for pid in out.withdrawn:
            log.warning(f'package {pid} left the ECS queue before selection')
        for vehicle, p in out.selections or ((0, out.selected),) if out.selected else ():
            self._select(p, t, out.pending, vehicle)
            log.info(f'selected package {p.id} for house {p.house_number} '
                     + (f'on vehicle {vehicle} ' if vehicle else '')
                     + f'at t={t:.1f} s ({out.pending} waiting)')
        self._checkpoint(force=bool(out.arrived or out.withdrawn))

    def _select(self, p: Package, t: float, pending: int, vehicle: int = 0) -> None:
        self._gate.publish(self._pubs[c.SELECTED], Selection(
            package=package_to_msg(p), algorithm=self.ALGORITHM, pending=pending, time=t,
            vehicle=vehicle))

    def _checkpoint(self, force: bool = False) -> None:
        """Publish the state on ~/checkpoint if it changed (active node only)."""
        m = self._machine
        key = (m.pending, len(m.dispatched), m.agv_available)
        if self._checkpoint_pub is None or not self.active or (
                not force and key == self._checkpoint_key):
            return
        self._checkpoint_key = key
        self._checkpoint_pub.publish(snapshot_to_msg(m.snapshot()))
