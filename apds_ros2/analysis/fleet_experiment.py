"""FCFS vs EDF vs the optimum for fleets of N vehicles (``./apds experiment --vehicles 1..5``).

Workloads are the one-vehicle experiment's (``analysis.experiment.workload``: arrivals uniform
in [0, window], houses uniform, delivery times 1..6 s, deadline = arrival + uniform slack),
with a window that grows with the packages (``WINDOW_PER_PACKAGE``) so that a few vehicles,
not one, are needed to keep up. For each workload and each N: the composition
(system/composition.py) under FCFS and under EDF, and for N >= 2 the optimum of the fleet
model (analysis/fleet_optimum.py) by branch and bound with a node limit.

The fleet model is calibrated from the composition (``calibrate``, cached per track): under
the one-way rule a leg to house h starts from where the vehicle waits at the station, so its
``to_drop(h)`` and ``busy(h)`` are constants plus the stand at the house. They are measured
on one vehicle with the fleet's DS rule (``one_way``), three packages to house h at t = 1 s
with delivery_time 0: leg 2 is a steady leg (to_drop = its drop - pickup, busy = the next
pickup - its pickup - lag) and the first pickup gives the lag. A lone leader of a 2-vehicle
fleet drives exactly these legs (checked to the tick on the course track, docs/fleet.md);
what the model leaves out is the traffic: a vehicle held behind another (at a house, or in
the line at the station). How much that costs is the *model error*: the model's FCFS
prediction minus the composition's FCFS, reported per workload and N. The vehicles' first
free times (``free_at``) are measured per N: N packages at t = 1 s, vehicle k's first pickup.

Utilisation: busy time / (N x makespan), busy = from pickup until the vehicle is back within
the arrival radius of the station (its own trace), clipped to the makespan's window
[earliest arrival, latest drop-off]; the carrying time (pickup -> drop-off) is given too.

Deterministic for a seed: no clock in the records, and the work is independent of --jobs.
"""

from __future__ import annotations

import math
import multiprocessing
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from apds_ros2 import constants as c
from apds_ros2.analysis import experiment as one
from apds_ros2.analysis import fleet_optimum as fo
from apds_ros2.analysis.service import STEP, jobs_from_scenario, wait_ticks
from apds_ros2.delivery import machine as ds
from apds_ros2.ecs.world import rounded
from apds_ros2.system.composition import Composition, OfflineOptions
from apds_ros2.track.geometry import Track, default_track

POLICIES = (c.FCFS, c.EDF)
OPTIMAL = 'OPTIMAL'
METRICS = ('makespan', 'max_lateness', 'utilisation')
WINDOW_PER_PACKAGE = 25          # s of arrival window per package (2500 s for 100)
NODE_LIMIT = fo.NODE_LIMIT      # prefixes bounded before branch and bound gives up proving
CAL_AT = 1.0                     # s: when the calibration's packages arrive
SKIP_ONE = ('one vehicle: the course DS chooses its way round (turning round where it pays), '
            'so the one-way fleet model does not hold; the one-vehicle optimum '
            '(analysis/optimal.py, `./apds experiment`) has no node limit and 100 packages '
            'are beyond it')


@dataclass(frozen=True)
class FleetSettings:
    vehicles: tuple[int, ...] = (1, 2, 3, 4, 5)
    workloads: int = 4
    packages: int = 100
    seed: int = 1
    window: int = 0                  # 0: WINDOW_PER_PACKAGE x packages
    slack_min: int = 100
    slack_max: int = 700
    node_limit: int = NODE_LIMIT

    def one(self) -> one.Settings:
        """The one-vehicle experiment's settings that generate the same workloads."""
        return one.Settings(workloads=self.workloads, packages=self.packages, seed=self.seed,
                            window=self.window or WINDOW_PER_PACKAGE * self.packages,
                            slack_min=self.slack_min, slack_max=self.slack_max)


def workload(settings: FleetSettings, index: int) -> dict[str, Any]:
    """Workload ``index`` as a scenario mapping (analysis/experiment.py's generator)."""
    return one.workload(settings.one(), index)


# --- the fleet model, calibrated -------------------------------------------------------------
@dataclass(frozen=True)
class Calibration:
    """The fleet model's constants on one track: per house the steady leg with delivery_time
    0, the pickup lag, and per fleet size the vehicles' first free times."""

    track: str
    lag: float
    to_drop: dict[int, float]
    busy: dict[int, float]
    free_at: dict[int, tuple[float, ...]] = field(default_factory=dict)

    def job(self, p: dict[str, Any]) -> fo.FleetJob:
        """A package record of the results as the model's job."""
        stand = (wait_ticks(p['delivery_time']) - wait_ticks(0.0)) * STEP
        return fo.FleetJob(id=p['id'], release=p['arrival'], deadline=p['deadline'],
                           to_drop=self.to_drop[p['house']] + stand,
                           busy=self.busy[p['house']] + stand)

    def as_dict(self) -> dict[str, Any]:
        return {'track': self.track, 'lag': self.lag,
                'to_drop': {str(h): v for h, v in self.to_drop.items()},
                'busy': {str(h): v for h, v in self.busy.items()},
                'free_at': {str(n): list(v) for n, v in self.free_at.items()}}


def _requests(houses: Sequence[int]) -> list[dict[str, Any]]:
    return [{'at': CAL_AT, 'house': h, 'delivery_time': 0, 'deadline': 10_000} for h in houses]


def _run_until(scenario: dict[str, Any], done: Callable[[Composition], bool],
               options: dict[str, Any], track: Track) -> Composition:
    comp = Composition(OfflineOptions(scenario=scenario, **options), track)
    while comp.step():
        if done(comp):
            return comp
    raise RuntimeError(f'calibration run {scenario["name"]} ended early: {comp.end}')


def _picked(comp: Composition, pid: int) -> float | None:
    p = comp.world.packages.get(pid)
    return None if p is None else p.picked_up


def measure_legs(track: Track) -> tuple[float, dict[int, float], dict[int, float]]:
    """(lag, to_drop per house, busy per house) from one one-way vehicle (module docstring)."""
    lag, to_drop, busy = math.nan, {}, {}
    one_way = {'ds': ds.DsParams(direction_rule=ds.DirectionRule.ONE_WAY),
               'controller': OfflineOptions.fleet_controller}   # as a fleet's AGV drives
    for h in sorted(track.houses):
        scenario = {'name': f'calibrate-house-{h}', 'requests': _requests([h, h, h]),
                    'end': {'all_delivered': True, 'max_time': 5000}}
        comp = _run_until(scenario, lambda k: _picked(k, 3) is not None, one_way, track)
        p1, p2, p3 = (comp.world.packages[i] for i in (1, 2, 3))
        lag = p1.picked_up - CAL_AT
        to_drop[h] = p2.dropped_off - p2.picked_up
        busy[h] = p3.picked_up - p2.picked_up - lag
    return lag, to_drop, busy


def measure_free_at(track: Track, vehicles: int, lag: float) -> tuple[float, ...]:
    """The first free time of each of ``vehicles`` (all at t = 0 but the ones that must drive
    to the station or wait in its line): vehicle k's first pickup of a waiting package - lag,
    less CAL_AT (the model's clock starts with the vehicles)."""
    if vehicles == 1:
        return (0.0,)
    scenario = {'name': f'calibrate-{vehicles}-starts', 'vehicles': vehicles,
                'requests': _requests([2] * vehicles),
                'end': {'all_delivered': True, 'max_time': 5000}}
    comp = _run_until(scenario, lambda k: all(_picked(k, i) is not None
                                              for i in range(1, vehicles + 1)), {}, track)
    firsts = {p.vehicle: p.picked_up for p in comp.world.packages.values()}
    return tuple(max(0.0, firsts[v] - lag - CAL_AT) for v in range(1, vehicles + 1))


_CALIBRATIONS: dict[str, Calibration] = {}


def calibrate(vehicles: Sequence[int], track: Track | None = None) -> Calibration:
    """The calibration of ``track`` (default: the course's) for these fleet sizes, cached per
    track in this process (forked workers inherit it)."""
    track = track or default_track()
    key = f'{track.name}:{track.length:.3f}'
    cal = _CALIBRATIONS.get(key)
    if cal is None:
        lag, to_drop, busy = measure_legs(track)
        cal = Calibration(track=track.name, lag=round(lag, 6), to_drop=to_drop, busy=busy)
    missing = {n: measure_free_at(track, n, cal.lag) for n in vehicles if n not in cal.free_at}
    if missing:
        cal = Calibration(cal.track, cal.lag, cal.to_drop, cal.busy, {**cal.free_at, **missing})
    _CALIBRATIONS[key] = cal
    return cal


# --- one run's numbers ------------------------------------------------------------------------
def _back_at_station(trace: np.ndarray, after: float, x: float, y: float) -> float | None:
    if trace.size == 0:
        return None
    near = (trace[:, 0] >= after - 1e-9) & (np.hypot(trace[:, 1] - x, trace[:, 2] - y)
                                            <= c.ARRIVAL_RADIUS_FT)
    idx = np.flatnonzero(near)
    return float(trace[idx[0], 0]) if idx.size else None


def utilisation(results: dict[str, Any], track: Track) -> dict[str, float | None]:
    """Round-trip and carrying utilisation of a run's vehicles (module docstring)."""
    packages = [p for p in results['packages'] if p['dropped_off'] is not None]
    if not packages or not results.get('makespan'):
        return {'utilisation': None, 'carrying_utilisation': None}
    start = results['earliest_arrival']
    end = results['latest_drop_off']
    fleet = results.get('vehicles') or [{'vehicle': 1, 'trace': results['trace']}]
    traces = {v['vehicle']: np.asarray(v['trace'], dtype=float).reshape(-1, 5) for v in fleet}
    station = track.pickup
    busy = carrying = 0.0
    for p in packages:
        trace = traces[p.get('vehicle') or 1]
        back = _back_at_station(trace, p['dropped_off'], station.x, station.y)
        back = results['time'] if back is None else back
        busy += max(0.0, min(back, end) - max(p['picked_up'], start))
        carrying += p['dropped_off'] - p['picked_up']
    span = len(fleet) * (end - start)
    return {'utilisation': busy / span, 'carrying_utilisation': carrying / span}


def run_block(results: dict[str, Any], track: Track) -> dict[str, Any]:
    """What the experiment keeps of one composition run."""
    block = {k: results.get(k) for k in ('makespan', 'max_lateness', 'complete', 'delivered',
                                         'requested', 'safety_violations', 'stalls',
                                         'min_separation', 'turn_arounds')}
    block['end'] = results['end']['reason']
    block['lost'] = results.get('lost')
    block.update(utilisation(results, track))
    if results.get('vehicles'):
        block['delivered_by_vehicle'] = [v['delivered'] for v in results['vehicles']]
    return block


def _schedule_block(s: fo.FleetSchedule, jobs: Sequence[fo.FleetJob], vehicles: int
                    ) -> dict[str, Any]:
    busy = {j.id: j.busy for j in jobs}
    first = min(j.release for j in jobs)
    last = max(s.drop.values())
    work = sum(min(s.pickup[i] + busy[i], last) - max(s.pickup[i], first) for i in s.order)
    return {'makespan': s.makespan, 'max_lateness': s.max_lateness,
            'utilisation': work / (vehicles * s.makespan) if s.makespan > 0 else None}


def model_error(predicted: fo.FleetSchedule, results: dict[str, Any]) -> dict[str, Any]:
    """The model's FCFS against the composition's FCFS: metric differences (model - run) and
    the drop-off residuals, and how many packages went to the same vehicle."""
    drops = {p['id']: p for p in results['packages']}
    res = [predicted.drop[i] - drops[i]['dropped_off'] for i in predicted.order]
    return {'makespan': predicted.makespan - results['makespan'],
            'max_lateness': predicted.max_lateness - results['max_lateness'],
            'mean_abs_drop': float(np.mean(np.abs(res))),
            'max_abs_drop': float(np.max(np.abs(res))),
            'same_vehicle': sum(predicted.vehicle[i] == drops[i].get('vehicle', 1)
                                for i in predicted.order) / len(res)}


def run_case(job: tuple[FleetSettings, int, int, Calibration]) -> dict[str, Any]:
    """Workload ``index`` on ``n`` vehicles: both policies run, and the model's numbers."""
    settings, index, n, cal = job
    track = default_track()
    scenario = workload(settings, index)
    by_alg = {alg: Composition(OfflineOptions(scenario=scenario, algorithm=alg, vehicles=n),
                               track).run() for alg in POLICIES}
    record: dict[str, Any] = {'index': index, 'seed': one.workload_seed(settings.one(), index),
                              'vehicles': n,
                              'policies': {a: run_block(r, track) for a, r in by_alg.items()}}
    if n == 1:
        record['model'] = {'skipped': SKIP_ONE}
        return rounded(record)
    jobs = [cal.job({'id': j.id, 'house': j.house, 'arrival': j.release,
                     'deadline': j.deadline, 'delivery_time': j.delivery_time})
            for j in jobs_from_scenario(scenario)]
    free_at = cal.free_at[n]
    model = {alg: fo.simulate_policy(jobs, alg, free_at, cal.lag) for alg in POLICIES}
    best = fo.branch_and_bound(jobs, free_at, cal.lag, node_limit=settings.node_limit)
    record['model'] = {
        **{alg: _schedule_block(s, jobs, n) for alg, s in model.items()},
        OPTIMAL: {**_schedule_block(best, jobs, n), 'proven': best.proven, 'nodes': best.nodes,
                  'pruned': best.pruned, 'dominated': best.dominated},
        'error': {alg: model_error(model[alg], by_alg[alg]) if by_alg[alg]['complete'] else
                  {'skipped': f'the run did not complete: {by_alg[alg]["end"]["reason"]}'}
                  for alg in POLICIES},
    }
    return rounded(record)


def run(settings: FleetSettings, jobs: int = 1, progress: Callable[[dict], None] | None = None
        ) -> dict[str, Any]:
    """The whole experiment as the JSON document (records sorted by N, then workload)."""
    if settings.workloads < 1 or not settings.vehicles:
        raise RuntimeError('the fleet experiment has nothing to record: no workloads or no '
                           'fleet sizes')
    cal = calibrate(settings.vehicles)
    work = [(settings, i, n, cal) for n in settings.vehicles for i in range(settings.workloads)]
    records: list[dict[str, Any]] = []
    if jobs > 1 and len(work) > 1:
        # Largest fleets first: their runs are the longest, so the pool ends together.
        order = sorted(work, key=lambda w: (-w[2], w[1]))
        with multiprocessing.get_context('fork').Pool(min(jobs, len(work))) as pool:
            for r in pool.imap_unordered(run_case, order, chunksize=1):
                records.append(r)
                if progress:
                    progress(r)
    else:
        for w in work:
            records.append(run_case(w))
            if progress:
                progress(records[-1])
    records.sort(key=lambda r: (r['vehicles'], r['index']))
    if len(records) != len(work):
        raise RuntimeError(f'the fleet experiment recorded {len(records)} of {len(work)} runs')
    return {'settings': {**asdict(settings), 'window': settings.one().window},
            'calibration': rounded(cal.as_dict()), 'records': records}


# --- summary ----------------------------------------------------------------------------------
def _mean(values: Sequence[float | None]) -> float | None:
    vs = [v for v in values if v is not None]
    return float(np.mean(vs)) if vs else None


def summarize(doc: dict[str, Any]) -> dict[str, Any]:
    """Per N: each policy's mean metrics over the workloads (the runs': over those that
    completed), the judge's counts, the optimum's proofs and the model error (over the runs
    that completed)."""
    out: dict[str, Any] = {}
    for n in doc['settings']['vehicles']:
        recs = [r for r in doc['records'] if r['vehicles'] == n]
        if not recs:
            continue
        runs = {alg: {m: _mean([r['policies'][alg][m] for r in recs
                                if r['policies'][alg]['complete']])
                      for m in (*METRICS, 'carrying_utilisation')} for alg in POLICIES}
        for alg in POLICIES:
            ps = [r['policies'][alg] for r in recs]
            runs[alg]['safety_violations'] = sum(p['safety_violations'] or 0 for p in ps)
            runs[alg]['stalls'] = sum(p['stalls'] or 0 for p in ps)
            seps = [p['min_separation'] for p in ps if p['min_separation'] is not None]
            runs[alg]['min_separation'] = min(seps) if seps else None
            runs[alg]['complete'] = sum(bool(p['complete']) for p in ps)
        entry: dict[str, Any] = {'workloads': len(recs), 'runs': runs}
        if 'skipped' in recs[0]['model']:
            entry['model'] = {'skipped': recs[0]['model']['skipped']}
        else:
            names = (*POLICIES, OPTIMAL)
            entry['model'] = {name: {m: _mean([r['model'][name][m] for r in recs])
                                     for m in METRICS} for name in names}
            entry['model']['proven'] = sum(r['model'][OPTIMAL]['proven'] for r in recs)
            entry['model']['nodes_max'] = max(r['model'][OPTIMAL]['nodes'] for r in recs)
            errors = {alg: [r['model']['error'][alg] for r in recs
                            if 'skipped' not in r['model']['error'][alg]] for alg in POLICIES}
            entry['model']['error'] = {
                alg: {'runs': len(es),
                      **{k: _mean([e[k] for e in es]) for k in (
                          'makespan', 'max_lateness', 'mean_abs_drop', 'same_vehicle')},
                      'max_abs_drop': max((e['max_abs_drop'] for e in es), default=None)}
                for alg, es in errors.items()}
        out[str(n)] = entry
    return rounded(out)
