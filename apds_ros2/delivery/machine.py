"""The delivery service (DS) machine: links the SS and the AGV, reports to the ECS.

Phases: at_station -> (selection: /pickup, depart the quicker way round) -> to_house ->
(within 45 ft: stop) -> delivering -> (stood still for delivery_time: /delivered; the id
leaves the ECS queue) -> returning (the quicker way) -> (within 45 ft of the station: stop,
/apds/available) -> at_station. A change of travel direction is a turn_around command.

The way round (``way_round``, docs/scheduling.md): by the expected time, the distance at the
AGV's straight speed plus, the other way from the one the AGV faces, the turn-around (half a
turn at ``turn_around_rate``: 8 s at pi/8 rad/s, worth 240 ft at 30 ft/s); ``direction_rule``
``shorter_way`` is the old rule, the shorter distance whatever the turn-around costs.

Stillness is judged from the pose the ECS reports (unchanged between two ticks), not from
when the stop was commanded, because the ECS counts delivery_time from when the AGV really
stood still. A /delivered the ECS did not act on (the id still queued) is sent again.

Recovery (docs/reliability.md) is decided here too. A selection is taken once (``offer``): a
repeat of the package on board, kept or held is ignored, and one that has left the ECS queue
(delivered) or comes when ``max_held`` already wait is refused, and the DS, at the station,
says "available" again so that the SS does not wait for it. The held selections go in one
per reaction, when the machine can keep one. The stall watchdog: when the AGV stands still
for ``stall_after`` s on a leg it should be driving (a restarted AGV waits for a command), the
leg's command is issued again, planned from where the AGV is; when it keeps moving at a
house, the stop is.

Pure: state + inputs -> next state + outputs; the track is read-only data.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from enum import StrEnum

from apds_ros2 import constants as c
from apds_ros2.fleet.traffic import flow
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


class DirectionRule(StrEnum):
    """How the DS chooses its way round (DsParams.direction_rule)."""

    EXPECTED_TIME = 'expected_time'   # distance / speed, plus the turn-around if one is needed
    SHORTER_WAY = 'shorter_way'       # distance only (the rule before issue 13)
    ONE_WAY = 'one_way'               # a fleet's: always the flow's way (fleet/traffic.py)


DIRECTION_RULES = tuple(r.value for r in DirectionRule)


class Verdict(StrEnum):
    """What became of an offered selection."""

    TAKEN = 'taken'
    REPEAT = 'repeat'     # the package on board, kept or held: already taken
    GONE = 'gone'         # it has left the ECS queue (delivered)
    FULL = 'full'         # max_held selections already wait


@dataclass(frozen=True)
class DsParams:
    arrival_radius: float = c.ARRIVAL_RADIUS_FT   # ft: "at" a house or the station
    still_tolerance: float = 1e-6                 # ft and rad: pose unchanged = standing still
    resend_after: float = 1.0                     # s: re-send /delivered if still queued
    max_reports: int = 5                          # /delivered sends before giving up
    stall_after: float = 2.0                      # s: a leg's command again (the watchdog)
    max_held: int = 100                           # selections held for the machine at most
    direction_rule: str = DirectionRule.EXPECTED_TIME   # how the way round is chosen
    speed: float = c.STRAIGHT_SPEED_FTPS          # ft/s: the AGV's, to reckon a way's time
    turn_around_rate: float = math.pi / 8         # rad/s: the AGV's, to reckon a turn-around

    def __post_init__(self) -> None:
        if self.direction_rule not in DIRECTION_RULES:
            raise ValueError(f'direction_rule must be one of {DIRECTION_RULES}, '
                             f'not {self.direction_rule!r}')
        for name in ('speed', 'turn_around_rate'):
            value = getattr(self, name)
            if not (value > 0 and math.isfinite(value)):
                raise ValueError(f'{name} must be a positive number, not {value!r}')

    @property
    def turn_around_s(self) -> float:
        """What a turn-around costs: half a turn at turn_around_rate."""
        return math.pi / self.turn_around_rate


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
    selection: Package | None = None           # from the SS, unguarded (else ``offer`` it)
    queue_ids: frozenset[int] | None = None    # ids in the ECS queue, when /request arrived


@dataclass(frozen=True)
class DsOutputs:
    cmd: Command | None = None
    pickup: int | None = None                  # id to ask the ECS to load
    delivered: tuple[int, float] | None = None  # (id, time) to report
    available: bool | None = None              # to tell the SS
    problem: str | None = None                 # something the node should log as an error
    reissued: str | None = None                # the watchdog issued cmd again: why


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
    # Not in a checkpoint: what the DS heard and the watchdog's clocks.
    held: tuple[Package, ...] = ()       # selections taken, not yet fed to the phases
    known_queue: frozenset[int] = frozenset()   # the latest ECS queue's ids
    gone: frozenset[int] = frozenset()   # ids seen queued, then not
    reannounce: bool = False             # a selection was refused: say "available" again
    unsettled_since: float | None = None   # the AGV has not done what the phase needs since
    reissued_at: float | None = None     # the watchdog's last command
    depart: bool = False                 # starting away from the station: head there first


def start_state(track: Track, x: float, y: float, params: DsParams) -> DsState:
    """A fleet vehicle's first state: at the station if it starts there, else on its way to
    it (it departs on its first reaction). The course's one AGV starts at the station."""
    if math.hypot(x - track.pickup.x, y - track.pickup.y) <= params.arrival_radius:
        return DsState()
    return DsState(phase=Phase.RETURNING, depart=True)


def way_round(track: Track, s_from: float, going: int, s_to: float,
              params: DsParams) -> int:
    """The way round (CCW or CW) from arc length ``s_from``, facing ``going``, to ``s_to``
    under ``params.direction_rule``; on a tie the way the AGV faces. The one rule: the DS
    plans by it and the service model (analysis/service.py) predicts by it."""
    if params.direction_rule == DirectionRule.SHORTER_WAY:
        return track.shorter_direction(s_from, s_to)[0]
    if params.direction_rule == DirectionRule.ONE_WAY:
        return flow(track)
    other = -going
    ahead = track.distance_along(s_from, s_to, going) / params.speed
    behind = track.distance_along(s_from, s_to, other) / params.speed + params.turn_around_s
    return other if behind < ahead else going


def plan(track: Track, x: float, y: float, theta: float,
         target_x: float, target_y: float, params: DsParams) -> tuple[Action, int]:
    """Start (or turn around first) to go the chosen way round to the target."""
    here = track.project(x, y)
    there = track.project(target_x, target_y)
    going = track.travel_direction(here.s, theta)
    direction = way_round(track, here.s, going, there.s, params)
    return (Action.START if going == direction else Action.TURN_AROUND), direction


def offer(state: DsState, selection: Package,
          params: DsParams) -> tuple[DsState, Verdict]:
    """A selection from the SS, as it arrives: held for the phases, or why not."""
    s, pid = state, selection.id
    if ((s.package is not None and pid == s.package.id)
            or (s.waiting is not None and pid == s.waiting.id)
            or any(q.id == pid for q in s.held)):
        return s, Verdict.REPEAT
    if pid == s.last_delivered_id or pid in s.gone:
        return replace(s, reannounce=True), Verdict.GONE
    if len(s.held) >= params.max_held:
        return replace(s, reannounce=True), Verdict.FULL
    return replace(s, held=(*s.held, selection)), Verdict.TAKEN


def refusal(verdict: Verdict, package_id: int, params: DsParams) -> str:
    """What to say of a selection ``offer`` did not take."""
    if verdict is Verdict.REPEAT:
        return f'selection of package {package_id} repeated: already taken'
    return f'ignored selection of package {package_id}: ' + (
        'it has left the ECS queue (delivered)' if verdict is Verdict.GONE else
        f'{params.max_held} selections already wait')


def see_queue(state: DsState, ids: frozenset[int]) -> DsState:
    """An ECS queue, as it arrives: the ids that left it are gone (until queued again, as a
    bridge's course simulator may do). Idempotent."""
    gone = (state.gone | (state.known_queue - ids)) - ids
    return replace(state, gone=gone, known_queue=ids)


def activated(state: DsState) -> DsState:
    """On activation the watchdog starts afresh."""
    return replace(state, unsettled_since=None, reissued_at=None)


def resumed(old: DsState, new: DsState) -> DsState:
    """``new`` (fresh, or a loaded checkpoint) with what ``old`` heard of the queue and owes
    the SS; the selections held are dropped (the SS sends a lost one again)."""
    return replace(new, known_queue=old.known_queue, gone=old.gone, reannounce=old.reannounce,
                   unsettled_since=old.unsettled_since, reissued_at=old.reissued_at)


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
    selection = inp.selection
    if selection is None and s.held and s.waiting is None:   # one per reaction, if kept
        selection, s = s.held[0], replace(s, held=s.held[1:])
    if selection is not None:
        if s.phase is Phase.AT_STATION and s.package is None and s.waiting is None:
            s = replace(s, waiting=selection)
        elif s.waiting is None:
            s = replace(s, waiting=selection)
            problem = f'selection {selection.id} arrived during a delivery; kept for after it'
        else:   # only a selection given to react itself, not offered
            problem = (f'selection {selection.id} dropped: selection '
                       f'{s.waiting.id} is already waiting')
    if inp.queue_ids is not None:
        s = see_queue(s, inp.queue_ids)
    s, out = _PHASES[s.phase](s, inp, track, params)
    if out.cmd is None:
        s, out = _watchdog(s, inp, track, params, out)
    if (out.available is None and s.reannounce and s.phase is Phase.AT_STATION
            and s.package is None and s.waiting is None and not s.held):
        out = replace(out, available=True)
    if s.reannounce:
        s = replace(s, reannounce=False)
    if problem is not None:
        out = replace(out, problem=f'{out.problem}; {problem}' if out.problem else problem)
    return s, out


def _watchdog(s: DsState, inp: DsInputs, track: Track, params: DsParams,
              out: DsOutputs) -> tuple[DsState, DsOutputs]:
    """The leg's command again when the AGV does not do what the phase needs."""
    if s.phase is Phase.DELIVERING:
        stalled = s.still_since is None       # should stand, keeps moving
    elif s.phase is Phase.TO_HOUSE or s.phase is Phase.RETURNING:
        stalled = s.still_since is not None   # should drive, stands
    else:
        stalled = False
    if not stalled:
        return (s if s.unsettled_since is None else replace(s, unsettled_since=None)), out
    since = inp.t if s.unsettled_since is None else s.unsettled_since
    if since != s.unsettled_since:
        s = replace(s, unsettled_since=since)
    if inp.t - since < params.stall_after - 1e-9 or (
            s.reissued_at is not None and inp.t - s.reissued_at < params.stall_after):
        return s, out
    if s.phase is Phase.DELIVERING:
        action, direction = Action.STOP, 0
        target = (s.package.location_x, s.package.location_y)
    else:
        target = ((s.package.location_x, s.package.location_y) if s.package else
                  (track.pickup.x, track.pickup.y))
        action, direction = plan(track, inp.x, inp.y, inp.theta, *target, params)
    pid = s.package.id if s.package else NO_PACKAGE
    s, cmd = _command(replace(s, reissued_at=inp.t), action, direction, *target, pid)
    why = (f'the AGV {"keeps moving at the house" if action is Action.STOP else "stands"} '
           f'in phase {s.phase.value} since t={since:.1f} s: '
           f'{action.value} issued again at t={inp.t:.1f} s')
    return s, replace(out, cmd=cmd, reissued=why)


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
        action, direction = plan(track, inp.x, inp.y, inp.theta, p.location_x, p.location_y,
                                 params)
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
            return _leave_house(s, inp, track, params, problem=None)
        if inp.t - s.reported_at >= params.resend_after - 1e-9:
            if s.reports >= params.max_reports:
                return _leave_house(s, inp, track, params, problem=(
                    f'package {p.id}: the ECS did not take {s.reports} delivery reports; '
                    'returning to the station without confirmation'))
            s = replace(s, reported_at=inp.t, reports=s.reports + 1)
            return s, DsOutputs(delivered=(p.id, inp.t))
        return s, DsOutputs()
    if s.still_since is not None and inp.t - s.still_since >= p.delivery_time - 1e-9:
        s = replace(s, reported_at=inp.t, reports=1)
        return s, DsOutputs(delivered=(p.id, inp.t))
    return s, DsOutputs()


def _leave_house(s: DsState, inp: DsInputs, track: Track, params: DsParams,
                 problem: str | None) -> tuple[DsState, DsOutputs]:
    station = track.pickup
    action, direction = plan(track, inp.x, inp.y, inp.theta, station.x, station.y, params)
    s, cmd = _command(s, action, direction, station.x, station.y, NO_PACKAGE)
    s = replace(s, phase=Phase.RETURNING, last_delivered_id=s.package.id, package=None,
                delivered_count=s.delivered_count + (problem is None), reported_at=None)
    return s, DsOutputs(cmd=cmd, problem=problem)


def _returning(s: DsState, inp: DsInputs, track: Track,
               params: DsParams) -> tuple[DsState, DsOutputs]:
    station = track.pickup
    if s.depart:
        action, direction = plan(track, inp.x, inp.y, inp.theta, station.x, station.y, params)
        s, cmd = _command(replace(s, depart=False), action, direction, station.x, station.y,
                          NO_PACKAGE)
        return s, DsOutputs(cmd=cmd, available=False)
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
