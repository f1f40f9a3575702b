"""The delivery service (DS) machine: links the SS and the AGV, reports to the ECS.

Phases: at_station -> (selection: /pickup, depart the shorter way round) -> to_house ->
(within 45 ft: stop) -> delivering -> (stood still for delivery_time: /delivered; the id
leaves the ECS queue) -> returning (the shorter way) -> (within 45 ft of the station: stop,
/apds/available) -> at_station. A change of travel direction is a turn_around command.

Stillness is judged from the pose the ECS reports (unchanged between two ticks), not from
when the stop was commanded, because the ECS counts delivery_time from when the AGV really
stood still. A /delivered the ECS did not act on (the id still queued) is sent again.

Pure: state + inputs -> next state + outputs; the track is read-only data.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from enum import StrEnum

from apds_ros2 import constants as c
from apds_ros2.package import NO_PACKAGE, Package
from apds_ros2.track.geometry import Track


class Phase(StrEnum):
    """The values are DeliveryStatus.PHASE_* of apds_interfaces."""

    AT_STATION = 'at_station'
    TO_HOUSE = 'to_house'
    DELIVERING = 'delivering'
    RETURNING = 'returning'


class Action(StrEnum):
    STOP = 'stop'
    START = 'start'
    TURN_AROUND = 'turn_around'




@dataclass(frozen=True)
class DsParams:
    arrival_radius: float = c.ARRIVAL_RADIUS_FT   # ft: "at" a house or the station
    still_tolerance: float = 1e-6                 # ft and rad: pose unchanged = standing still
    resend_after: float = 1.0                     # s: re-send /delivered if still queued
    max_reports: int = 5                          # /delivered sends before giving up


@dataclass(frozen=True)
class Command:
    """An AGV command (apds_interfaces/AgvCommand)."""

    action: Action
    direction: int          # geometry.CCW / geometry.CW, 0 for none
    target_x: float
    target_y: float
    package_id: int
    seq: int


@dataclass(frozen=True)
class DsInputs:
    t: float                                   # s
    x: float                                   # ft
    y: float                                   # ft
    theta: float                               # rad
    selection: Package | None = None           # from the SS, when one arrived
    queue_ids: frozenset[int] | None = None    # ids in the ECS queue, when /request arrived


@dataclass(frozen=True)
class DsOutputs:
    cmd: Command | None = None
    pickup: int | None = None                  # id to ask the ECS to load
    delivered: tuple[int, float] | None = None  # (id, time) to report
    available: bool | None = None              # to tell the SS
    problem: str | None = None                 # something the node should log as an error


@dataclass(frozen=True)
class DsState:
    phase: Phase = Phase.AT_STATION
    package: Package | None = None
    announced: bool = False          # availability told since arriving at the station
    waiting: Package | None = None   # a selection that came while away (kept, not lost)
    last_pose: tuple[float, float, float] | None = None
    last_t: float | None = None
    still_since: float | None = None
    reported_at: float | None = None
    reports: int = 0
    delivered_count: int = 0
    last_delivered_id: int = NO_PACKAGE
    seq: int = 0


def plan(track: Track, x: float, y: float, theta: float,
         target_x: float, target_y: float) -> tuple[Action, int]:
    """Start (or turn around first) to go the shorter way round to the target."""
    here = track.project(x, y)
    there = track.project(target_x, target_y)
    direction, _ = track.shorter_direction(here.s, there.s)
    going = track.travel_direction(here.s, theta)
    return (Action.START if going == direction else Action.TURN_AROUND), direction


def react(state: DsState, inp: DsInputs, track: Track,
          params: DsParams) -> tuple[DsState, DsOutputs]:
    """One reaction of the DS."""
    pose = (inp.x, inp.y, inp.theta)
    still_since = state.still_since
    if state.last_pose is not None and _same(state.last_pose, pose, params.still_tolerance):
        if still_since is None:
            still_since = state.last_t
    else:
        still_since = None
    s = replace(state, last_pose=pose, last_t=inp.t, still_since=still_since)
    problem = None
    if inp.selection is not None:
        if s.phase is Phase.AT_STATION and s.package is None and s.waiting is None:
            s = replace(s, waiting=inp.selection)
        elif s.waiting is None:
            s = replace(s, waiting=inp.selection)
            problem = (f'selection {inp.selection.id} arrived during a delivery; '
                       'kept for after it')
        else:
            problem = (f'selection {inp.selection.id} dropped: selection '
                       f'{s.waiting.id} is already waiting')
    s, out = _PHASES[s.phase](s, inp, track, params)
    if problem is not None:
        out = replace(out, problem=f'{out.problem}; {problem}' if out.problem else problem)
    return s, out


def _same(a: tuple[float, float, float], b: tuple[float, float, float], tol: float) -> bool:
    return all(abs(p - q) <= tol for p, q in zip(a, b, strict=True))


def _near(inp: DsInputs, x: float, y: float, params: DsParams) -> bool:
    return math.hypot(inp.x - x, inp.y - y) <= params.arrival_radius


def _command(s: DsState, action: Action, direction: int, x: float, y: float,
             package_id: int) -> tuple[DsState, Command]:
    seq = s.seq + 1
    return replace(s, seq=seq), Command(action, direction, x, y, package_id, seq)


def _at_station(s: DsState, inp: DsInputs, track: Track,
                params: DsParams) -> tuple[DsState, DsOutputs]:
    if s.waiting is not None:
        p = s.waiting
        action, direction = plan(track, inp.x, inp.y, inp.theta, p.location_x, p.location_y)
        s, cmd = _command(s, action, direction, p.location_x, p.location_y, p.id)
        s = replace(s, phase=Phase.TO_HOUSE, package=p, waiting=None, announced=False,
                    reported_at=None, reports=0)
        return s, DsOutputs(cmd=cmd, pickup=p.id, available=False)
    if not s.announced:
        return replace(s, announced=True), DsOutputs(available=True)
    return s, DsOutputs()


def _to_house(s: DsState, inp: DsInputs, track: Track,
              params: DsParams) -> tuple[DsState, DsOutputs]:
    p = s.package
    if not _near(inp, p.location_x, p.location_y, params):
        return s, DsOutputs()
    s, cmd = _command(s, Action.STOP, 0, p.location_x, p.location_y, p.id)
    return replace(s, phase=Phase.DELIVERING, still_since=None), DsOutputs(cmd=cmd)


def _delivering(s: DsState, inp: DsInputs, track: Track,
                params: DsParams) -> tuple[DsState, DsOutputs]:
    p = s.package
    if s.reported_at is not None:
        confirmed = (inp.queue_ids is not None and inp.t > s.reported_at
                     and p.id not in inp.queue_ids)
        if confirmed:
            return _leave_house(s, inp, track, problem=None)
        if inp.t - s.reported_at >= params.resend_after - 1e-9:
            if s.reports >= params.max_reports:
                return _leave_house(s, inp, track, problem=(
                    f'package {p.id}: the ECS did not take {s.reports} delivery reports; '
                    'returning to the station without confirmation'))
            s = replace(s, reported_at=inp.t, reports=s.reports + 1)
            return s, DsOutputs(delivered=(p.id, inp.t))
        return s, DsOutputs()
    if s.still_since is not None and inp.t - s.still_since >= p.delivery_time - 1e-9:
        s = replace(s, reported_at=inp.t, reports=1)
        return s, DsOutputs(delivered=(p.id, inp.t))
    return s, DsOutputs()


def _leave_house(s: DsState, inp: DsInputs, track: Track,
                 problem: str | None) -> tuple[DsState, DsOutputs]:
    station = track.pickup
    action, direction = plan(track, inp.x, inp.y, inp.theta, station.x, station.y)
    s, cmd = _command(s, action, direction, station.x, station.y, NO_PACKAGE)
    s = replace(s, phase=Phase.RETURNING, last_delivered_id=s.package.id, package=None,
                delivered_count=s.delivered_count + (problem is None), reported_at=None)
    return s, DsOutputs(cmd=cmd, problem=problem)


def _returning(s: DsState, inp: DsInputs, track: Track,
               params: DsParams) -> tuple[DsState, DsOutputs]:
    station = track.pickup
    if not _near(inp, station.x, station.y, params):
        return s, DsOutputs()
    s, cmd = _command(s, Action.STOP, 0, station.x, station.y, NO_PACKAGE)
    s = replace(s, phase=Phase.AT_STATION, announced=True)
    # A selection kept from while away goes out next tick; announcing would invite another.
    return s, DsOutputs(cmd=cmd, available=True if s.waiting is None else None)


_PHASES = {
    Phase.AT_STATION: _at_station,
    Phase.TO_HOUSE: _to_house,
    Phase.DELIVERING: _delivering,
    Phase.RETURNING: _returning,
}
