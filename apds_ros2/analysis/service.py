"""The service-time model of the APDS, measured in the simulator (docs/scheduling.md).

A schedule is a sequence of legs. Leg i picks package i up at the station, drives to its
house, stands there ``delivery_time`` seconds, reports the drop-off and drives back; the
next leg starts when the delivery service (DS) says the AGV is available again. In ticks of
``STEP`` = 0.1 s, with the one-step links of the composition (apds_ros2/system/composition.py):

    sigma_i  = max(j_{i-1} + 1, r_i)       the SS selects: it hears *available* (said by the
                                           DS at tick j_{i-1}; j_0 = 0) one tick later, or
                                           the package arrives (tick r_i) while it waits
    pickup_i = sigma_i + 1                 the DS hears the selection and sends /pickup, which
                                           the ECS applies at the next step
    stand_i  = pickup_i + out_i            standing still at the house (velocity zero)
    drop_i   = stand_i + delivery_time_i   the ECS records the drop-off
    j_i      = drop_i + back_i             the DS is back within 45 ft of the station

so a waiting package is picked up ``LAG_AVAILABLE`` = 0.2 s after the DS said *available*,
and one that arrives while the AGV waits ``LAG_ARRIVAL`` = 0.1 s after its arrival.

Two models give ``out`` and ``back``:

``TableModel``: constants per (where the AGV starts from, house). The AGV waits at the
station facing the way it came back (``side``: the return direction, or ``START`` for the
initial pose); the DS leaves by its way-round rule (``delivery.machine.way_round``: by the
expected time, a turn-around included, unless ``direction_rule`` says the shorter way) and
comes back by the same rule from where it stopped. So ``out`` is keyed by (side, house) and
``back`` by (direction of arrival at the house, house); the directions are the DS's rule
applied where the AGV stops (``rule_directions``: the point of the centreline, coming that
way, where the place is first within the arrival radius). The constants are means over
calibration legs (``calibrate``); a leg's real duration scatters around them by several
seconds, because the bang-bang AGV's number of entries into left/right (each restarts the
turn speed 30/(1+e^-(t-5)) from 0.2 ft/s) depends on the exact pose it departs from.

``PoseModel``: exact. Each leg is run through the real machines (World, AGV, DS, SS) from the
state the previous leg left, a copy of the whole composition, and memoised by the sequence of
houses (a leg does not depend on the package's deadline, and on its delivery time only by a
shift; idle time at the station changes nothing). It reproduces the simulator's drop-offs to
the tick (``verify``) at the cost of ~0.3 s per new leg.

Both step the one composition (apds_ros2/system/composition.py), the PoseModel with the
controller of its options; ``FixedOrderScheduler`` is the SS that replays a given order.
The calibration and the verification: ``python -m apds_ros2.analysis.calibration --help``
(apds_ros2/analysis/calibration.py; ``python -m apds_ros2.analysis.service`` runs it too).
"""

from __future__ import annotations

import math
import statistics
from collections.abc import Callable, Hashable, Iterable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Protocol

from apds_ros2 import constants as c
from apds_ros2.delivery import machine as ds
from apds_ros2.ecs.scenario import Scenario
from apds_ros2.scheduler.machine import SchedulerMachine, SsInputs, SsOutputs
from apds_ros2.scheduler.policies import HeapOrder
from apds_ros2.system.composition import Composition, OfflineOptions, scenario_of
from apds_ros2.system.offline import run_offline
from apds_ros2.track.geometry import CCW, CW, Place, Track, default_track

STEP = c.CONTROL_PERIOD_S
LAG_AVAILABLE = 2 * STEP     # s: DS says available -> a waiting package is picked up
LAG_ARRIVAL = 1 * STEP       # s: a package arrives while the AGV waits -> picked up
START = 0                    # side of the initial pose (CCW = +1 and CW = -1 otherwise)
SIDE_NAMES = {START: 'start', CCW: 'ccw', CW: 'cw'}
TIME_EPS = 1e-6


def tick_of(t: float) -> int:
    """The first tick at or after time ``t`` (the ECS applies a request due at t there)."""
    k = round(t / STEP)
    return k + 1 if k * STEP < t - 1e-9 else k


def wait_ticks(delivery_time: float) -> int:
    """Ticks from standing still to the drop-off: the DS reports once it has stood
    ``delivery_time`` (at least one tick, as it judges stillness between two ticks)."""
    return max(1, math.ceil(delivery_time / STEP - 1e-6))


# --- workloads ----------------------------------------------------------------------------
@dataclass(frozen=True)
class Job:
    """A package as the schedulers see it; ``release`` is its arrival (a tick time)."""

    id: int
    house: int
    release: float
    deadline: float
    delivery_time: float


def jobs_from_scenario(spec: str | Path | dict | Scenario) -> tuple[Job, ...]:
    """The scenario's requests as jobs, with the ids the ECS will give them (it numbers them
    in the order it applies them: by time, ties in file order)."""
    scenario = scenario_of(spec)
    if scenario.random is not None:
        raise ValueError('a scenario with random requests has no fixed jobs')
    ordered = sorted(enumerate(scenario.requests), key=lambda item: (item[1].at, item[0]))
    return tuple(Job(id=i + 1, house=r.house, release=tick_of(r.at) * STEP, deadline=r.deadline,
                     delivery_time=r.delivery_time) for i, (_, r) in enumerate(ordered))


def jobs_from_results(results: dict[str, Any]) -> tuple[Job, ...]:
    """The jobs of a simulated run, from the ECS's package records."""
    return tuple(Job(id=p['id'], house=p['house'], release=p['arrival'], deadline=p['deadline'],
                     delivery_time=p['delivery_time'])
                 for p in sorted(results['packages'], key=lambda p: p['id']))


def simulated_order(results: dict[str, Any]) -> tuple[int, ...]:
    """The order in which a run picked its packages up."""
    picked = [p for p in results['packages'] if p['picked_up'] is not None]
    return tuple(p['id'] for p in sorted(picked, key=lambda p: (p['picked_up'], p['id'])))


# --- the fixed-order SS -------------------------------------------------------------------------
@dataclass
class FixedOrderScheduler(SchedulerMachine):
    """The SS with a fixed order: it selects only the next package of ``sequence`` (waiting for
    it to arrive if need be, even with others waiting); ids not in it come last, by id."""

    sequence: tuple[int, ...] = ()

    def __post_init__(self) -> None:
        super().__post_init__()
        rank = {pid: i for i, pid in enumerate(self.sequence)}
        n = len(self.sequence)
        self._rank = lambda p: (rank.get(p.id, n + p.id),)
        self.order = HeapOrder(self._rank)
        self._next = 0

    def react(self, inp: SsInputs) -> SsOutputs:
        arrived, withdrawn = self.observe(inp)
        selected = None
        n = len(self.sequence)
        if self.agv_available and self.pending:
            (rank,) = self._rank(self.order.peek())
            if rank == self._next or (rank >= n and self._next >= n):
                selected = self.order.pop()
                self.dispatched.add(selected.id)
                self.agv_available = False
                self._next += rank < n
        return SsOutputs(selected=selected, arrived=tuple(arrived), withdrawn=tuple(withdrawn),
                         pending=self.pending, mode=self.mode)


def fixed_order(sequence: Sequence[int]) -> Callable[[str], SchedulerMachine]:
    """A scheduler factory for ``Composition``: both SS machines replay ``sequence``."""
    seq = tuple(sequence)
    return lambda algorithm: FixedOrderScheduler(algorithm, sequence=seq)


def simulate_order(order: Sequence[int], options: OfflineOptions | None = None,
                   track: Track | None = None) -> dict[str, Any]:
    """Run the composition with an SS that picks the packages in ``order`` (ids)."""
    return Composition(options, track, scheduler=fixed_order(order)).run()


# --- the timeline -----------------------------------------------------------------------------
@dataclass(frozen=True)
class Leg:
    """One package's times on a timeline (s)."""

    id: int
    pickup: float
    stand: float          # standing still at the house
    drop: float
    available: float      # the DS says the AGV is back
    lateness: float


class ServiceModel(Protocol):
    """What the schedulers need: a start state and one leg at a time."""

    name: str

    def start(self) -> Hashable: ...

    def leg(self, state: Hashable, job: Job, available: float) -> tuple[Leg, Hashable]: ...

    def lower_bounds(self, house: int) -> tuple[float, float]: ...


def first_pickup(job: Job, available: float) -> float:
    """When a leg starts: LAG_AVAILABLE after the DS said available, or LAG_ARRIVAL after the
    package arrived, whichever is later (``available`` = 0 at the start of a run)."""
    return max(available + LAG_AVAILABLE, tick_of(job.release) * STEP + LAG_ARRIVAL)


@dataclass(frozen=True)
class Timeline:
    legs: tuple[Leg, ...]

    @property
    def order(self) -> tuple[int, ...]:
        return tuple(leg.id for leg in self.legs)

    @property
    def max_lateness(self) -> float:
        return max(leg.lateness for leg in self.legs)

    @property
    def latest_drop(self) -> float:
        return max(leg.drop for leg in self.legs)

    def makespan(self, jobs: Iterable[Job]) -> float:
        return self.latest_drop - min(j.release for j in jobs)


def timeline(model: ServiceModel, jobs: Sequence[Job], order: Sequence[int]) -> Timeline:
    """The predicted times of every package when they are served in ``order``."""
    by_id = {j.id: j for j in jobs}
    state, available, legs = model.start(), 0.0, []
    for pid in order:
        leg, state = model.leg(state, by_id[pid], available)
        available = leg.available
        legs.append(leg)
    return Timeline(tuple(legs))


def _q(x: float) -> float:
    """Times rounded to a microsecond: sums of tenths compare equal when they should."""
    return round(x, 6) + 0.0


# --- the table model ---------------------------------------------------------------------------
@dataclass(frozen=True)
class TableModel:
    """Per-(side, house) constants (see the module docstring). ``out``: pickup -> standing at
    the house; ``back``: drop-off -> available; keyed as the ``direction`` and
    ``return_direction`` tables say. Sides and directions are START, CCW (+1), CW (-1)."""

    out: dict[tuple[int, int], float]
    back: dict[tuple[int, int], float]
    direction: dict[tuple[int, int], int]          # (side, house) -> way to the house
    return_direction: dict[tuple[int, int], int]   # (arrival way, house) -> way back
    name: str = 'table'

    def start(self) -> int:
        return START

    def leg(self, state: Hashable, job: Job, available: float) -> tuple[Leg, int]:
        side, house = int(state), job.house
        way = self.direction[(side, house)]
        pickup = _q(first_pickup(job, available))
        stand = _q(pickup + self.out[(side, house)])
        drop = _q(stand + wait_ticks(job.delivery_time) * STEP)
        back = _q(drop + self.back[(way, house)])
        return (Leg(job.id, pickup, stand, drop, back, _q(drop - job.deadline)),
                self.return_direction[(way, house)])

    def lower_bounds(self, house: int) -> tuple[float, float]:
        """The least out and back over every side a leg to ``house`` can start from."""
        outs = [v for (side, h), v in self.out.items() if h == house]
        backs = [v for (way, h), v in self.back.items() if h == house]
        return min(outs), min(backs)

    def houses(self) -> list[int]:
        return sorted({h for _, h in self.out})

    def as_dict(self) -> dict[str, Any]:
        def rows(table: dict[tuple[int, int], Any]) -> list[list[Any]]:
            return [[SIDE_NAMES[a], h, v] for (a, h), v in sorted(table.items())]
        return {'out': rows(self.out), 'back': rows(self.back),
                'direction': rows({k: SIDE_NAMES[v] for k, v in self.direction.items()}),
                'return_direction': rows({k: SIDE_NAMES[v]
                                          for k, v in self.return_direction.items()})}

    def uniform(self) -> TableModel:
        """The same model without sides: every out and back of a house is its mean over
        sides (sequence-independent service: what Jackson's rule assumes)."""
        def mean_by_house(table: dict[tuple[int, int], float]) -> dict[int, float]:
            by: dict[int, list[float]] = {}
            for (_, h), v in table.items():
                by.setdefault(h, []).append(v)
            return {h: round(statistics.fmean(vs), 2) for h, vs in by.items()}
        out, back = mean_by_house(self.out), mean_by_house(self.back)
        return TableModel(out={(a, h): out[h] for a, h in self.out},
                          back={(a, h): back[h] for a, h in self.back},
                          direction=self.direction, return_direction=self.return_direction,
                          name='table-uniform')


def stop_s(track: Track, place: Place, coming: int,
           radius: float = c.ARRIVAL_RADIUS_FT) -> float:
    """Arc length where an AGV coming ``coming`` (CCW/CW) along the centreline first has
    ``place`` within ``radius`` (the DS stops there), to a foot."""
    for back in range(1, int(track.length / 2)):
        x, y = track.point_at(place.s - coming * back)
        if math.hypot(x - place.x, y - place.y) > radius:
            return (place.s - coming * (back - 1)) % track.length
    raise ValueError(f'{place.name}: the centreline never leaves its {radius:g} ft circle')


def rule_directions(params: ds.DsParams | None = None, track: Track | None = None
                    ) -> tuple[dict[tuple[int, int], int], dict[tuple[int, int], int]]:
    """The DS's way-round rule (``ds.way_round``) at the station and at each house: the
    ``direction`` and ``return_direction`` tables of a TableModel."""
    params, track = params or ds.DsParams(), track or default_track()
    station = track.pickup
    start = track.travel_direction(station.s, track.start_heading)
    direction, back = {}, {}
    for house, place in track.houses.items():
        for side in (START, CCW, CW):
            s_from = station.s if side == START else stop_s(track, station, side)
            going = start if side == START else side
            direction[(side, house)] = ds.way_round(track, s_from, going, place.s, params)
        for way in (CCW, CW):
            back[(way, house)] = ds.way_round(track, stop_s(track, place, way), way,
                                              station.s, params)
    return direction, back


# Measured by `python -m apds_ros2.analysis.service calibrate` (defaults: 24 seeded runs of
# 8 packages released at t = 0 to uniform houses, delivery times 1..6 s, FCFS, spec AGV,
# the DS's default way-round rule):
# the mean over that command's legs of each key (docs/scheduling.md lists n, sd, min, max).
CALIBRATED_OUT = {
    (START, 1): 66.1, (START, 2): 26.1, (START, 3): 31.4,
    (CCW, 1): 72.39, (CCW, 2): 33.94, (CCW, 3): 32.24,
    (CW, 1): 65.06, (CW, 2): 37.62, (CW, 3): 29.93,
}
CALIBRATED_BACK = {
    (CCW, 1): 60.61, (CW, 1): 75.08, (CCW, 2): 38.75, (CW, 3): 31.85,
}


def calibrated_model() -> TableModel:
    """The table model of the course track with the spec's AGV and the DS's default rule
    (constants above, directions by ``rule_directions``)."""
    direction, back = rule_directions()
    return TableModel(out=dict(CALIBRATED_OUT), back=dict(CALIBRATED_BACK),
                      direction=direction, return_direction=back, name='table')


# --- the exact model ---------------------------------------------------------------------------
@dataclass
class _Node:
    """The composition just after the SS heard *available*, after a sequence of houses."""

    comp: Composition
    legs: dict[int, tuple[int, int, int]] = field(default_factory=dict)  # house -> a, b, w


class PoseModel:
    """The exact model: every leg run through the machines from the state the previous legs
    left (memoised per sequence of houses). State = the tuple of houses served so far.

    A leg is run with a reference package (delivery time ``REF_DELIVERY`` s; its deadline is
    irrelevant) injected the tick after the SS heard *available*: with a selection tick
    sigma, it gives a = drop tick - sigma and b = available tick - drop tick; a package
    of another delivery time shifts the drop-off (and everything after) by the difference
    of ``wait_ticks``. The state it leaves is the composition one tick after the DS said
    *available* again, with nothing waiting: an AGV standing still, in mode stop."""

    REF_DELIVERY = 1.0
    REF_DEADLINE = 0.0            # irrelevant to the leg; any time the ECS accepts
    MAX_LEG_STEPS = 20_000

    def __init__(self, options: OfflineOptions | None = None, track: Track | None = None,
                 name: str = 'pose') -> None:
        o = options or OfflineOptions()
        # The options' AGV, controller, DS and ECS settings; an empty workload of its own.
        base = replace(o, scenario={'name': 'pose-model', 'algorithm': c.FCFS,
                                    'end': {'all_delivered': False, 'max_time': 1e6}},
                       algorithm='')
        if abs(o.step - STEP) > 1e-12:
            raise ValueError('the model counts in ticks of the course step, 0.1 s')
        comp = Composition(base, track)
        comp.step()                       # tick 0: the DS says available
        comp.step()                       # tick 1: the SS hears it
        comp.forget()
        self.track = comp.track
        self.name = name
        self.controller = comp.controller.name   # the legs are this controller's
        self._nodes: dict[tuple[int, ...], _Node] = {(): _Node(comp)}
        self.legs_run = 0

    def start(self) -> tuple[int, ...]:
        return ()

    def _leg(self, houses: tuple[int, ...], house: int) -> tuple[int, int, int]:
        node = self._nodes[houses]
        if house in node.legs:
            return node.legs[house]
        comp = node.comp.copy()
        sigma = comp.k
        pid = max(comp.world.packages, default=0) + 1
        comp.inject.append((house, self.REF_DELIVERY, self.REF_DEADLINE))
        drop_tick = avail_tick = None
        for _ in range(self.MAX_LEG_STEPS):
            if not comp.step() or avail_tick is not None:
                break                     # one tick after available: the SS has heard it
            pkg = comp.world.packages[pid]
            if drop_tick is None and pkg.dropped_off is not None:
                drop_tick = round(pkg.dropped_off / STEP)
            if drop_tick is not None and comp.available_ticks:
                avail_tick = comp.available_ticks[-1]
        if drop_tick is None or avail_tick is None:
            raise RuntimeError(f'a leg to house {house} after {houses} did not end')
        if comp.selections[0] != (sigma, pid):
            raise RuntimeError('the leg did not start at the tick its package arrived')
        comp.forget()
        result = (drop_tick - sigma, avail_tick - drop_tick, wait_ticks(self.REF_DELIVERY))
        node.legs[house] = result
        self._nodes[(*houses, house)] = _Node(comp)
        self.legs_run += 1
        return result

    def leg(self, state: Hashable, job: Job, available: float) -> tuple[Leg, tuple[int, ...]]:
        houses = tuple(state)  # type: ignore[arg-type]
        a, b, w = self._leg(houses, job.house)
        sigma = max(round(available / STEP) + 1, tick_of(job.release))
        drop = sigma + a + wait_ticks(job.delivery_time) - w
        t = {name: _q(k * STEP) for name, k in (
            ('pickup', sigma + 1), ('stand', drop - wait_ticks(job.delivery_time)),
            ('drop', drop), ('available', drop + b))}
        return (Leg(job.id, t['pickup'], t['stand'], t['drop'], t['available'],
                    _q(t['drop'] - job.deadline)), (*houses, job.house))

    def lower_bounds(self, house: int) -> tuple[float, float]:
        """Out and back can be no shorter than the straight line between the two 45 ft
        circles at 30 ft/s (the AGV's top speed), plus the ticks the links take."""
        p, h = self.track.pickup, self.track.houses[house]
        gap = max(0.0, math.hypot(p.x - h.x, p.y - h.y) - 2 * c.ARRIVAL_RADIUS_FT)
        travel = gap / c.STRAIGHT_SPEED_FTPS
        return travel + 2 * STEP, travel


# --- verification --------------------------------------------------------------------------
def residuals(model: ServiceModel, results: dict[str, Any]) -> dict[str, Any]:
    """A run's order replayed through ``model``: predicted minus simulated times."""
    jobs = jobs_from_results(results)
    order = simulated_order(results)
    predicted = timeline(model, jobs, order)
    sim = {p['id']: p for p in results['packages']}
    rows = []
    for leg in predicted.legs:
        p = sim[leg.id]
        rows.append({'id': leg.id, 'house': p['house'],
                     'pickup_predicted': leg.pickup, 'pickup_simulated': p['picked_up'],
                     'drop_predicted': leg.drop, 'drop_simulated': p['dropped_off'],
                     'drop_residual': _q(leg.drop - p['dropped_off'])})
    worst = max((abs(r['drop_residual']) for r in rows), default=0.0)
    return {'model': model.name, 'order': list(order), 'packages': rows,
            'max_abs_drop_residual': worst,
            'max_lateness_predicted': predicted.max_lateness,
            'max_lateness_simulated': results['max_lateness'],
            'makespan_predicted': _q(predicted.makespan(jobs)),
            'makespan_simulated': results['makespan']}


def table1_results(options: OfflineOptions | None = None) -> dict[str, dict[str, Any]]:
    """Table 1 simulated under FCFS and under EDF (run_offline)."""
    o = options or OfflineOptions()
    return {alg: run_offline(OfflineOptions(**{**o.__dict__, 'algorithm': alg}))
            for alg in c.ALGORITHMS}




if __name__ == '__main__':
    import sys

    from apds_ros2.analysis.calibration import main
    sys.exit(main(prog='python -m apds_ros2.analysis.service'))
