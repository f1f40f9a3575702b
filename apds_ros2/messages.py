"""Conversions between the pure machines' values and apds_interfaces messages, in one place:
every node converts through these, and none imports another node's module."""

from __future__ import annotations

import math

from apds_interfaces.msg import AgvCommand, DeliveryStatus, PackageRequest, SchedulerState
from apds_ros2.agv import commands
from apds_ros2.delivery import machine as dm
from apds_ros2.package import NO_PACKAGE, Package, package_problem
from apds_ros2.scheduler.machine import DsView, SsSnapshot
from apds_ros2.track.geometry import CCW, CW

_ACTION = {dm.Action.STOP: AgvCommand.ACTION_STOP, dm.Action.START: AgvCommand.ACTION_START,
           dm.Action.TURN_AROUND: AgvCommand.ACTION_TURN_AROUND}
_DIRECTION = {CCW: AgvCommand.DIRECTION_CCW, CW: AgvCommand.DIRECTION_CW, 0: 0}


def package_from_msg(msg: PackageRequest) -> Package:
    return Package(id=int(msg.id), house_number=int(msg.house_number),
                   location_x=float(msg.location_x), location_y=float(msg.location_y),
                   delivery_time=float(msg.delivery_time), deadline=float(msg.deadline),
                   arrival_time=float(msg.arrival_time))


def package_to_msg(p: Package) -> PackageRequest:
    return PackageRequest(id=p.id, house_number=p.house_number, location_x=p.location_x,
                          location_y=p.location_y, delivery_time=p.delivery_time,
                          deadline=p.deadline, arrival_time=p.arrival_time)


def message_problem(msg: PackageRequest) -> str | None:
    """``package.package_problem`` of a received message."""
    return package_problem(package_from_msg(msg))


def snapshot_to_msg(s: SsSnapshot) -> SchedulerState:
    return SchedulerState(pending=[package_to_msg(p) for p in s.pending],
                          dispatched_ids=list(s.dispatched_ids), agv_available=s.agv_available,
                          free_vehicles=list(s.free),
                          dispatched_vehicles=list(s.dispatched_vehicles))


def snapshot_from_msg(msg: SchedulerState) -> SsSnapshot:
    return SsSnapshot(pending=tuple(package_from_msg(p) for p in msg.pending),
                      dispatched_ids=tuple(int(i) for i in msg.dispatched_ids),
                      agv_available=bool(msg.agv_available),
                      free=tuple(int(v) for v in msg.free_vehicles),
                      dispatched_vehicles=tuple(int(v) for v in msg.dispatched_vehicles))


def vehicle_of(msg_vehicle: int) -> int:
    """The vehicle a message names: 0 (a course program's, which does not say) is vehicle 1."""
    return int(msg_vehicle) or 1


def command_from_msg(msg: AgvCommand) -> commands.Command:
    """What the AGV's command rule reads of an AgvCommand."""
    return commands.Command(seq=int(msg.seq), action=int(msg.action), time=float(msg.time))


def command_to_msg(k: dm.Command, t: float) -> AgvCommand:
    """A DS command as sent on /apds/cmd at sim time ``t``."""
    return AgvCommand(action=_ACTION[k.action], direction=_DIRECTION[k.direction],
                      target_x=k.target_x, target_y=k.target_y, package_id=k.package_id,
                      seq=k.seq, time=t)


def ds_view_from_msg(msg: DeliveryStatus) -> DsView:
    """What the SS reads of the DS's status."""
    return DsView(phase=str(msg.phase), package_id=int(msg.package_id),
                  waiting_id=int(msg.waiting.id), announced=bool(msg.announced))


def status_msg(s: dm.DsState, t: float) -> DeliveryStatus:
    """The DS's phase and checkpoint, as published on /apds/ds/state."""
    none = PackageRequest()
    return DeliveryStatus(
        phase=s.phase.value, package_id=s.package.id if s.package else NO_PACKAGE,
        delivered_count=s.delivered_count, time=t,
        package=package_to_msg(s.package) if s.package else none,
        waiting=package_to_msg(s.waiting) if s.waiting else none,
        announced=s.announced, seq=s.seq, last_delivered_id=s.last_delivered_id,
        reports=s.reports, reported_at=math.nan if s.reported_at is None else s.reported_at)


def state_from_status(msg: DeliveryStatus) -> dm.DsState:
    """The machine state a checkpoint describes (ValueError if it describes none)."""
    try:
        phase = dm.Phase(msg.phase)
    except ValueError:
        raise ValueError(f'unknown phase {msg.phase!r}') from None

    def package(p: PackageRequest, what: str) -> Package | None:
        if p.id == NO_PACKAGE:
            return None
        reason = message_problem(p)
        if reason is not None:
            raise ValueError(f'{what} package {p.id}: {reason}')
        return package_from_msg(p)
    on_board = package(msg.package, 'on-board')
    if (on_board is None) != (phase in (dm.Phase.AT_STATION, dm.Phase.RETURNING)):
        raise ValueError(f'phase {phase.value} with {"no" if on_board is None else "a"} '
                         'package on board')
    reported_at = float(msg.reported_at)
    return dm.DsState(
        phase=phase, package=on_board, announced=bool(msg.announced),
        waiting=package(msg.waiting, 'kept'),
        reported_at=reported_at if math.isfinite(reported_at) else None,
        reports=int(msg.reports), delivered_count=int(msg.delivered_count),
        last_delivered_id=int(msg.last_delivered_id), seq=int(msg.seq))
