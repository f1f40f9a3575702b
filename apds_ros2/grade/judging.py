"""The verdict of one test case, decided from the simulator's record as the run goes.

Pure: no ROS, no I/O, no clock reads. The case runner calls ``CaseJudge.observe`` with the
World (the simulator's pure core, read between executor slices, so never mid-step) and what it
knows of the program; the first verdict ends the case. Every verdict names the rule that
decided it and when (docs/grading.md lists the rules and why each is fair to a course program).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

from apds_ros2 import constants as c
from apds_ros2.ecs.world import PICKED_UP, REFUSED, World
from apds_ros2.grade.cases import ARRIVAL_RADIUS_FT, LAP, Case

VISIBLE_AFTER_S = 1.0     # sim s a package must have waited to count against a pick-up's order:
                          # /request reaches a program by polling, 0.1-0.5 s of sim time late
FLOOD_REFUSALS = 1500     # requests refused by the rate limit that make a flood (a full burst)
LAP_SHORT_FT = 2 * ARRIVAL_RADIUS_FT   # a lap: round in one direction to at most this short of
                                      # the start, and within the arrival radius of it ("at")
STILL_FT = 0.5            # the AGV "never moved": it stayed within this of its start


@dataclass(frozen=True)
class Program:
    """What the runner knows of the program when it asks the judge."""

    running: bool
    exit: str = ''            # how it ended (the sandbox's words) when not running
    requests: int = 0         # requests the endpoint answered
    rate_limited: int = 0     # requests it refused for the rate limit
    wall_s: float = 0.0       # wall s since the program started
    silent_s: float = 0.0     # wall s since its last request (a course program polls always)


@dataclass(frozen=True)
class Verdict:
    passed: bool
    reason: str
    time: float               # sim s when it was decided


@dataclass
class CaseJudge:
    """Decides ``case``; keeps the lap's progress between observations."""

    case: Case
    rate_limit: float = 0.0           # the endpoint's requests/s per client, for the reason
    connect_within_s: float = 30.0    # wall s a program has to send its first request
    silent_within_s: float = 20.0     # wall s without a request that make a program hung
    progress: float = 0.0             # ft along the centreline, signed (+: increasing s)
    _s: float | None = None
    _segment: int | None = None
    _seen_trace: int = 0
    _seen_events: int = 0
    _start: tuple[float, float] | None = None
    moved: bool = False
    lap_time: float | None = None
    evidence: dict[str, Any] = field(default_factory=dict)

    # --- the rules, in the order they are asked ----------------------------------------
    def observe(self, world: World, program: Program) -> Verdict | None:
        """A verdict once the case is decided, else None."""
        self._follow(world)
        t = world.time
        if world.judge.lost is not None:
            lost = world.judge.lost
            return self._fail(world, lost['time'],
                              f'the AGV was lost at {lost["time"]:.1f} s: |e| = '
                              f'{abs(lost["e"]):.1f} ft, beyond {world.judge.lost_limit:.1f} ft, '
                              'where no house and not the pickup station is within reach')
        if program.rate_limited >= FLOOD_REFUSALS:
            return self._fail(world, t, f'the program flooded the endpoint: '
                                        f'{program.rate_limited:,} requests refused by its rate '
                                        f'limit ({self.rate_limit:,.0f} requests/s) by {t:.1f} s')
        verdict = self._lap(world) if self.case.kind == LAP else self._deliveries(world)
        if verdict is not None:
            return verdict
        if program.requests == 0 and program.wall_s >= self.connect_within_s:
            return self._fail(world, t, 'the program never connected to '
                                        'http://localhost:3000: no request in '
                                        f'{self.connect_within_s:g} s')
        if program.requests and program.running and program.silent_s >= self.silent_within_s:
            return self._fail(world, t, f'the program hangs: it is running but has sent no '
                                        f'request for {self.silent_within_s:g} s (by {t:.1f} s; '
                                        'a course program polls its subscriptions always): '
                                        f'{self._short(world)}')
        if not program.running:
            return self._fail(world, t, f'the program ended at {t:.1f} s ({program.exit}) '
                                        f'before the case was done: {self._short(world)}')
        if t >= self.case.limit_s - 1e-6:
            return self.timeout(world, f'time limit {self.case.limit_s:g} s reached')
        return None

    def timeout(self, world: World, why: str) -> Verdict:
        """The verdict when time runs out (the case's limit, or the grader's --timeout)."""
        self._follow(world)
        return self._fail(world, world.time, f'{why}: {self._short(world)}')

    # --- case 1 ---------------------------------------------------------------------------
    def _lap(self, world: World) -> Verdict | None:
        """On the road means never lost (checked first, for every case): the spec's own
        machine, its eps2 = 10 ft beyond the road's 8.6 ft half-width, spends most of a run
        past the edge and seconds past 2 * eps2 (docs/grading.md), and must pass."""
        j = world.judge
        off = j.time_beyond_limit
        length = world.track.length
        if self.lap_time is not None:
            way = 'increasing' if self.progress > 0 else 'decreasing'
            return self._pass(world, self.lap_time,
                              f'a full lap ({abs(self.progress):,.0f} of {length:,.0f} ft, '
                              f'{way} arc length, back within {ARRIVAL_RADIUS_FT:g} ft of the '
                              f'start) by {self.lap_time:.1f} s; max |e| {j.max_abs_e:.1f} ft, '
                              f'{j.time_beyond_half_width:.1f} s beyond the half-width '
                              f'{j.half_width:.1f} ft, {off:.1f} s beyond {j.off_track_limit:g} ft')
        return None

    # --- cases 2-5 ------------------------------------------------------------------------
    def _deliveries(self, world: World) -> Verdict | None:
        order = self.case.order
        events = world.events
        for ev in events[self._seen_events:]:
            if ev.kind == PICKED_UP and order:
                wrong = self._out_of_order(world, ev.package_id, ev.time)
                if wrong:
                    self._seen_events = len(events)
                    return self._fail(world, ev.time, wrong)
        self._seen_events = len(events)
        packages = list(world.packages.values())
        if packages and all(p.dropped_off is not None for p in packages):
            last = max(p.dropped_off for p in packages)
            ids = ', '.join(str(p.id) for p in sorted(packages, key=lambda p: p.picked_up))
            how = f' in {order} order' if order else ''
            return self._pass(world, last, f'{len(packages)} of {len(packages)} delivered{how} '
                                           f'(picked up {ids}), the last at {last:.1f} s')
        return None

    def _out_of_order(self, world: World, pid: int, t: float) -> str:
        """Why picking ``pid`` up at ``t`` breaks the case's order; '' when it does not."""
        key = ((lambda p: p.deadline) if self.case.order == 'EDF'
               else (lambda p: p.arrival))
        waiting = [p for p in world.packages.values()
                   if (p.picked_up is None or p.picked_up >= t) and p.id != pid
                   and p.arrival <= t - VISIBLE_AFTER_S]
        chosen = world.packages[pid]
        better = [p for p in waiting if key(p) < key(chosen)]
        if not better:
            return ''
        b = min(better, key=lambda p: (key(p), p.arrival, p.id))
        what = (f'deadline {b.deadline:g} s against {chosen.deadline:g} s'
                if self.case.order == 'EDF' else
                f'arrived at {b.arrival:g} s against {chosen.arrival:g} s')
        return (f'package {pid} picked up at {t:.1f} s under {world.algorithm}, but '
                f'{self.case.order} picks package {b.id} first ({what}, waiting since '
                f'{b.arrival:g} s)')

    # --- what a failing case had achieved -------------------------------------------------
    def _short(self, world: World) -> str:
        if self.case.kind == LAP:
            moved = '' if self.moved else ' (it never moved)'
            return (f'the AGV covered {abs(self.progress):,.0f} of {world.track.length:,.0f} ft '
                    f'of a lap{moved}')
        for p in sorted(world.packages.values(), key=lambda p: (p.arrival, p.id)):
            if p.dropped_off is not None:
                continue
            if p.picked_up is None:
                return (f'package {p.id} was never picked up: '
                        + self._refusal(world, c.PICKUP, p.id, 'no /pickup was posted for it'))
            return (f'package {p.id} (house {p.house}), picked up at {p.picked_up:.1f} s, was '
                    'never delivered: '
                    + self._refusal(world, c.DELIVERED, p.id, 'no /delivered was posted for it'))
        return 'no package was requested'

    def _refusal(self, world: World, topic: str, pid: int, otherwise: str) -> str:
        refusals = [e for e in world.events if e.kind == REFUSED and e.topic == topic
                    and e.package_id == pid]
        moved = '' if self.moved else ' (the AGV never moved)'
        if not refusals:
            return otherwise + moved
        last = refusals[-1]
        more = f' ({len(refusals)} refused in all)' if len(refusals) > 1 else ''
        return f'{topic} at {last.time:.1f} s refused: {last.reason}{more}'

    # --- bookkeeping ----------------------------------------------------------------------
    def _follow(self, world: World) -> None:
        """Take the trace rows since the last observation: the lap's progress, movement."""
        track, length = world.track, world.track.length
        for row in world.trace[self._seen_trace:]:
            t, x, y = row[0], row[1], row[2]
            if self._start is None:
                self._start = (x, y)
            elif not self.moved and math.hypot(x - self._start[0], y - self._start[1]) > STILL_FT:
                self.moved = True
            where = track.project(x, y, self._segment)
            s, self._segment = where.s, where.segment
            if self._s is not None:
                ds = s - self._s
                if ds > length / 2:
                    ds -= length
                elif ds < -length / 2:
                    ds += length
                self.progress += ds
                if (self.lap_time is None and abs(self.progress) >= length - LAP_SHORT_FT
                        and math.hypot(x - self._start[0], y - self._start[1])
                        <= ARRIVAL_RADIUS_FT):
                    self.lap_time = t
            self._s = s
        self._seen_trace = len(world.trace)

    def _record(self, world: World) -> None:
        j = world.judge
        self.evidence = {
            'sim_time': world.time, 'lap_progress_ft': abs(self.progress),
            'lap_time': self.lap_time, 'moved': self.moved, 'max_abs_e': j.max_abs_e,
            'time_beyond_half_width': j.time_beyond_half_width,
            'time_beyond_off_track_limit': j.time_beyond_limit, 'lost': j.lost,
            'packages': [{'id': p.id, 'house': p.house, 'arrival': p.arrival,
                          'deadline': p.deadline, 'picked_up': p.picked_up,
                          'dropped_off': p.dropped_off} for p in world.packages.values()],
            'refusals': sum(e.kind == REFUSED for e in world.events),
        }

    def _pass(self, world: World, t: float, reason: str) -> Verdict:
        self._record(world)
        return Verdict(True, reason, t)

    def _fail(self, world: World, t: float, reason: str) -> Verdict:
        self._record(world)
        return Verdict(False, reason, t)
