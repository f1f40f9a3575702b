"""The offline optimum for one vehicle: Bratley's branch and bound over the service model.

The problem (Lee & Seshia §12.3): one AGV, non-preemptive, package j released at its arrival
r_j (it can be picked up only once it is queued and the AGV is back), due at d_j. A schedule is
an order; each package is served as soon as both it and the AGV are ready (the timeline of
apds_ros2/analysis/service.py, with its one-step links). Objective, lexicographic: first the
maximum lateness max_j (drop_j - d_j), then the makespan (latest drop-off - earliest arrival).

``branch_and_bound`` (Bratley et al. 1971): depth first over partial sequences, children in
EDF order so that good schedules come early; the incumbent starts as the best of any orders
given (FCFS, EDF), so the result is never worse than they are. A partial sequence is pruned

* when its max lateness, or the earliest lateness some unscheduled package can still have
  (the AGV cannot reach it sooner than the least out-time of its house after the next
  pickup), already exceeds the incumbent's (Bratley's "some unscheduled job would miss");
* on a tie in that bound, when no completion can finish before the incumbent's makespan
  (every remaining package still needs at least its pickup lag, least out, delivery time,
  and all but the last the least back);
* when it is dominated: the same packages done, from the same model state, no earlier and
  no better (the future of a partial schedule depends only on those, and monotonically on
  the time the AGV is free).

``brute_force`` tries every permutation (the tests hold the two equal). ``compare`` puts
FCFS, EDF and the optimum side by side for a simulated workload; ``python -m
apds_ros2.analysis.optimal`` prints it for Table 1.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Hashable, Iterable, Sequence
from dataclasses import dataclass, replace
from typing import Any

from apds_ros2 import constants as c
from apds_ros2.analysis import service as sv
from apds_ros2.analysis.service import Job, ServiceModel, Timeline
from apds_ros2.system.composition import OfflineOptions

EPS = 1e-6
POLICIES = (c.FCFS, c.EDF)
OPTIMAL = 'OPTIMAL'
TIMING = 'timing'          # compare()'s wall-clock figures (kept out of results files)


def fcfs_key(j: Job) -> tuple:
    return (j.release, j.id)


def edf_key(j: Job) -> tuple:
    return (j.deadline, j.release, j.id)


KEYS = {c.FCFS: fcfs_key, c.EDF: edf_key}


def better(a: tuple[float, float], b: tuple[float, float] | None) -> bool:
    """Is objective ``a`` = (max lateness, latest drop-off) strictly better than ``b``?"""
    if b is None:
        return True
    if a[0] < b[0] - EPS:
        return True
    return abs(a[0] - b[0]) <= EPS and a[1] < b[1] - EPS


def objective(tl: Timeline) -> tuple[float, float]:
    return (tl.max_lateness, tl.latest_drop)


@dataclass(frozen=True)
class Solution:
    order: tuple[int, ...]
    timeline: Timeline
    max_lateness: float
    makespan: float
    nodes: int = 0          # partial sequences expanded
    pruned: int = 0         # by the bounds
    dominated: int = 0      # by an earlier partial schedule
    seconds: float = 0.0    # wall clock: not in as_dict (results are the same every run)

    def as_dict(self) -> dict[str, Any]:
        return {'order': list(self.order), 'max_lateness': self.max_lateness,
                'makespan': self.makespan, 'nodes': self.nodes, 'pruned': self.pruned,
                'dominated': self.dominated}


def _solution(jobs: Sequence[Job], tl: Timeline, **stats: Any) -> Solution:
    return Solution(order=tl.order, timeline=tl, max_lateness=tl.max_lateness,
                    makespan=sv._q(tl.makespan(jobs)), **stats)


def evaluate(model: ServiceModel, jobs: Sequence[Job], order: Sequence[int]) -> Solution:
    """One order through the model."""
    return _solution(jobs, sv.timeline(model, jobs, order))


def dispatch(model: ServiceModel, jobs: Sequence[Job], algorithm: str) -> tuple[int, ...]:
    """The order a work-conserving SS under ``algorithm`` picks when the legs take what the
    model says: whenever the AGV is available (the SS hears it one tick after the DS said
    it), the best by the policy's key of the packages already queued, else the first to
    arrive."""
    key = KEYS[algorithm]
    remaining = sorted(jobs, key=fcfs_key)
    state, available, order = model.start(), 0.0, []
    while remaining:
        decision = available + sv.STEP
        ready = [j for j in remaining if j.release <= decision + EPS]
        if not ready:
            first = min(j.release for j in remaining)
            ready = [j for j in remaining if j.release <= first + EPS]
        pick = min(ready, key=key)
        leg, state = model.leg(state, pick, available)
        available = leg.available
        order.append(pick.id)
        remaining.remove(pick)
    return tuple(order)


def brute_force(model: ServiceModel, jobs: Sequence[Job]) -> Solution:
    """Every permutation (depth first, sharing prefixes); the first best in lexicographic
    order of the ids wins ties."""
    jobs = sorted(jobs, key=lambda j: j.id)
    best: list[Any] = [None, None]
    legs: list[sv.Leg] = []

    def go(state: Hashable, available: float, rest: list[Job]) -> None:
        if not rest:
            tl = Timeline(tuple(legs))
            if better(objective(tl), best[0]):
                best[0], best[1] = objective(tl), tl
            return
        for i, j in enumerate(rest):
            leg, nxt = model.leg(state, j, available)
            legs.append(leg)
            go(nxt, leg.available, rest[:i] + rest[i + 1:])
            legs.pop()

    go(model.start(), 0.0, list(jobs))
    return _solution(jobs, best[1])


def branch_and_bound(model: ServiceModel, jobs: Sequence[Job],
                     incumbents: Iterable[Sequence[int]] = ()) -> Solution:
    """Bratley's branch and bound for (max lateness, makespan); see the module docstring.
    ``incumbents``: orders to start from (default: the model's FCFS and EDF dispatch)."""
    started = time.perf_counter()
    jobs = sorted(jobs, key=edf_key)
    n = len(jobs)
    if n == 0:
        raise ValueError('no jobs to schedule')
    bounds = {h: model.lower_bounds(h) for h in {j.house for j in jobs}}
    min_out = [bounds[j.house][0] for j in jobs]
    min_back = [bounds[j.house][1] for j in jobs]
    wait = [sv.wait_ticks(j.delivery_time) * sv.STEP for j in jobs]

    best_obj: tuple[float, float] | None = None
    best_tl: Timeline | None = None
    starts = list(incumbents) or [dispatch(model, jobs, a) for a in POLICIES]
    for order in starts:
        tl = sv.timeline(model, jobs, order)
        if better(objective(tl), best_obj):
            best_obj, best_tl = objective(tl), tl

    stats = {'nodes': 0, 'pruned': 0, 'dominated': 0}
    seen: dict[tuple[int, Hashable], list[tuple[float, float, float]]] = {}
    legs: list[sv.Leg] = []

    def dominated(done: int, state: Hashable, available: float, late: float,
                  last: float) -> bool:
        key = (done, state)
        points = seen.setdefault(key, [])
        for a, lt, ls in points:
            if a <= available + EPS and lt <= late + EPS and ls <= last + EPS:
                return True
        points[:] = [p for p in points if not (available <= p[0] + EPS and late <= p[1] + EPS
                                               and last <= p[2] + EPS)]
        points.append((available, late, last))
        return False

    def go(state: Hashable, available: float, done: int, late: float, last: float) -> None:
        nonlocal best_obj, best_tl
        rest = [i for i in range(n) if not done >> i & 1]
        if not rest:
            tl = Timeline(tuple(legs))
            if better(objective(tl), best_obj):
                best_obj, best_tl = objective(tl), tl
            return
        # Bounds: the earliest each remaining package could be dropped off from here.
        earliest = [sv.first_pickup(jobs[i], available) + min_out[i] + wait[i] for i in rest]
        lb_late = max([late] + [e - jobs[i].deadline for e, i in zip(earliest, rest,
                                                                      strict=True)])
        if best_obj is not None:
            if lb_late > best_obj[0] + EPS:
                stats['pruned'] += 1
                return
            if lb_late >= best_obj[0] - EPS:
                work = sum(sv.LAG_AVAILABLE + min_out[i] + wait[i] + min_back[i] for i in rest)
                lb_last = max(last, max(earliest),
                              available + work - max(min_back[i] for i in rest))
                if lb_last >= best_obj[1] - EPS:
                    stats['pruned'] += 1
                    return
        if dominated(done, state, available, late, last):
            stats['dominated'] += 1
            return
        stats['nodes'] += 1
        for i in rest:
            leg, nxt = model.leg(state, jobs[i], available)
            legs.append(leg)
            go(nxt, leg.available, done | 1 << i, max(late, leg.lateness),
               max(last, leg.drop))
            legs.pop()

    go(model.start(), 0.0, 0, -float('inf'), -float('inf'))
    assert best_tl is not None
    return _solution(jobs, best_tl, seconds=time.perf_counter() - started, **stats)


# --- FCFS, EDF and the optimum side by side ---------------------------------------------------
def _policy_block(jobs: Sequence[Job], tl: Timeline,
                  simulated: dict[str, Any] | None) -> dict[str, Any]:
    sim = {p['id']: p for p in simulated['packages']} if simulated else {}
    rows = []
    for leg in tl.legs:
        p = sim.get(leg.id)
        rows.append({'id': leg.id, 'drop_predicted': leg.drop,
                     'lateness_predicted': leg.lateness,
                     'drop_simulated': None if p is None else p['dropped_off'],
                     'lateness_simulated': None if p is None else p['lateness']})
    block = {'order': list(tl.order), 'packages': rows,
             'predicted': {'max_lateness': tl.max_lateness,
                           'makespan': sv._q(tl.makespan(jobs))}}
    if simulated is not None:
        block['simulated'] = {'max_lateness': simulated['max_lateness'],
                              'makespan': simulated['makespan']}
    return block


def compare(by_algorithm_results: dict[str, dict], model: ServiceModel | None = None,
            replay: bool = True, options: OfflineOptions | None = None) -> dict[str, Any]:
    """FCFS, EDF and the optimum for one workload.

    ``by_algorithm_results``: the simulator's results of the same workload under FCFS and
    EDF (run_offline). Each policy's simulated order is replayed through ``model`` (default:
    a new exact PoseModel; the table model is faster but its optimum is only as good as its
    constants) for its predicted drop-offs; the optimum is the branch and bound on the
    model, started from those orders; with ``replay`` its order is also run through the
    composition (``options`` as the runs had; scenario = the jobs) with a fixed-order SS.
    Gaps are policy minus optimum, predicted (>= 0 by construction) and simulated.
    ``timing`` holds the search's wall-clock seconds, the one figure that differs from run to
    run: the report writes it to timing.json, apart from results.json."""
    model = model or sv.PoseModel(options)
    runs = {a: by_algorithm_results[a] for a in POLICIES if a in by_algorithm_results}
    if not runs:
        raise ValueError('need the results of an FCFS or an EDF run')
    first = next(iter(runs.values()))
    jobs = sv.jobs_from_results(first)
    for alg, r in runs.items():
        if sv.jobs_from_results(r) != jobs:
            raise ValueError(f'the {alg} run is not of the same workload')
    orders = {a: sv.simulated_order(r) for a, r in runs.items()}
    out: dict[str, Any] = {'model': model.name, 'jobs': [j.__dict__ for j in jobs]}
    for alg, r in runs.items():
        out[alg] = _policy_block(jobs, sv.timeline(model, jobs, orders[alg]), r)
    best = branch_and_bound(model, jobs, incumbents=list(orders.values()))
    replayed = None
    if replay:
        replayed = sv.simulate_order(best.order, replace(
            options or OfflineOptions(), scenario=scenario_of_jobs(jobs), algorithm=c.FCFS))
    out[OPTIMAL] = _policy_block(jobs, best.timeline, replayed)
    out[OPTIMAL]['search'] = best.as_dict()
    out[TIMING] = {'search_seconds': round(best.seconds, 3)}
    for alg in runs:
        gap = {}
        for kind in ('predicted', 'simulated'):
            if kind in out[alg] and kind in out[OPTIMAL]:
                gap[kind] = {m: sv._q(out[alg][kind][m] - out[OPTIMAL][kind][m])
                             for m in ('max_lateness', 'makespan')}
        out[alg]['gap_to_optimal'] = gap
    return out


def scenario_of_jobs(jobs: Sequence[Job], name: str = 'jobs',
                     max_time: float = 50_000) -> dict[str, Any]:
    """A scenario dict whose requests the ECS numbers as the jobs' ids."""
    ordered = sorted(jobs, key=lambda j: j.id)
    return {'name': name, 'algorithm': c.FCFS,
            'end': {'all_delivered': True, 'max_time': max_time},
            'requests': [{'at': j.release, 'house': j.house, 'delivery_time': j.delivery_time,
                          'deadline': j.deadline} for j in ordered]}


def format_compare(result: dict[str, Any]) -> str:
    """The comparison as a fixed-width table."""
    lines = [f'model: {result["model"]}']
    cols = [a for a in (*POLICIES, OPTIMAL) if a in result]
    rows = {a: {p['id']: p for p in result[a]['packages']} for a in cols}
    head = f"{'id':>3} {'house':>5} {'arrival':>7} {'deadline':>8}"
    for a in cols:
        head += f" {a + ' drop':>13} {a + ' late':>13}"
    lines += [head + '   (simulated drop-off and lateness, s)', '-' * len(head)]
    for j in sorted(result['jobs'], key=lambda j: j['id']):
        line = f"{j['id']:>3} {j['house']:>5} {j['release']:>7.1f} {j['deadline']:>8.1f}"
        for a in cols:
            p = rows[a][j['id']]
            drop = p['drop_simulated'] if p['drop_simulated'] is not None \
                else p['drop_predicted']
            late = p['lateness_simulated'] if p['lateness_simulated'] is not None \
                else p['lateness_predicted']
            line += f' {drop:>13.1f} {late:>13.1f}'
        lines.append(line)
    lines.append('')
    for a in cols:
        b = result[a]
        line = (f'{a:>8}: order {b["order"]}  predicted Lmax {b["predicted"]["max_lateness"]:7.1f}'
                f'  makespan {b["predicted"]["makespan"]:6.1f}')
        if 'simulated' in b:
            line += (f' | simulated Lmax {b["simulated"]["max_lateness"]:7.1f}  makespan '
                     f'{b["simulated"]["makespan"]:6.1f}')
        lines.append(line)
    for a in POLICIES:
        if a in result:
            for kind, g in result[a]['gap_to_optimal'].items():
                lines.append(f'{a:>8} - OPTIMAL ({kind}): Lmax {g["max_lateness"]:+.1f} s, '
                             f'makespan {g["makespan"]:+.1f} s')
    s = result[OPTIMAL]['search']
    seconds = result.get(TIMING, {}).get('search_seconds')
    lines.append(f'search: {s["nodes"]} nodes, {s["pruned"]} pruned, {s["dominated"]} '
                 f'dominated' + ('' if seconds is None else f', {seconds:.1f} s'))
    return '\n'.join(lines)


def jackson(instances: int = 200, packages: int = 6, seed: int = 5) -> dict[str, Any]:
    """Jackson's rule (EDF minimises max lateness when every job is released at 0) checked
    on seeded instances under three versions of the table model: ``equal-back`` (service
    independent of the sequence, one return time for every house: the rule's assumptions),
    ``uniform`` (independent of the sequence, a return time per house: EDD on deadline +
    return time is the optimal rule there) and the calibrated model (turn-arounds make it
    depend on the sequence). Counts of instances where each rule reaches the optimum."""
    import random
    rng = random.Random(seed)
    base = sv.calibrated_model()
    uniform = base.uniform()
    equal = sv.TableModel(out=uniform.out, back=dict.fromkeys(uniform.back, 40.0),
                          direction=uniform.direction, return_direction=uniform.return_direction,
                          name='equal-back')
    counts = {'instances': instances, 'packages': packages, 'seed': seed}
    gaps: dict[str, list[float]] = {}

    def check(name: str, model: ServiceModel, order_of: Any, jobs: list[Job],
              best: Solution) -> None:
        sol = evaluate(model, jobs, order_of(jobs))
        gap = sol.max_lateness - best.max_lateness
        gaps.setdefault(name, []).append(gap)

    for _ in range(instances):
        jobs = []
        for i in range(packages):
            jobs.append(Job(id=i + 1, house=rng.choice((1, 2, 3)), release=0.0,
                            deadline=float(rng.randint(20, 400)),
                            delivery_time=float(rng.randint(1, 6))))
        for model in (equal, uniform, base):
            best = branch_and_bound(model, jobs)
            check(f'{model.name}: EDF', model, lambda js, m=model: dispatch(m, js, c.EDF),
                  jobs, best)
            if model is uniform:
                def edd_back(js: list[Job], m: sv.TableModel = model) -> list[int]:
                    return [j.id for j in sorted(js, key=lambda j: (
                        j.deadline + m.back[(m.direction[(sv.START, j.house)], j.house)],
                        j.id))]
                check(f'{model.name}: EDD on deadline + return time', model, edd_back,
                      jobs, best)
    counts['rules'] = {name: {'optimal': sum(g <= EPS for g in gs), 'max_gap': max(gs),
                              'mean_gap': sum(gs) / len(gs)} for name, gs in gaps.items()}
    return counts


def main(argv: Sequence[str] | None = None, prog: str = 'python -m apds_ros2.analysis.optimal'
         ) -> int:
    """Table 1: FCFS and EDF simulated, the optimum under the chosen model, replayed."""
    p = argparse.ArgumentParser(prog=prog, description=(
        'Simulate Table 1 (or --scenario) under FCFS and EDF, find the optimal order by '
        'branch and bound on the service model, replay it in the composition, and print '
        'the three side by side (docs/scheduling.md).'))
    p.add_argument('--scenario', default='', help='scenario YAML (default: Table 1)')
    p.add_argument('--model', choices=('pose', 'table'), default='pose',
                   help="service model: 'pose' (default; every leg run through the machines: "
                        "exact, ~0.3 s per new leg) or 'table' (per-house constants, fast)")
    p.add_argument('--jackson', type=int, metavar='N', default=0,
                   help="instead: check Jackson's rule on N seeded instances of 6 packages "
                        'released at t = 0 under three versions of the table model')
    args = p.parse_args(argv)
    if args.jackson:
        r = jackson(args.jackson)
        print(f"{r['instances']} instances of {r['packages']} packages released at t = 0 "
              f"(seed {r['seed']}), deadlines uniform 20..400 s:")
        for name, v in r['rules'].items():
            print(f"  {name:<44} optimal max lateness on {v['optimal']:3d}/{r['instances']}"
                  f"  mean gap {v['mean_gap']:5.2f} s  max gap {v['max_gap']:5.1f} s")
        return 0
    options = OfflineOptions(scenario=args.scenario)
    by_alg = sv.table1_results(options)
    model = sv.calibrated_model() if args.model == 'table' else sv.PoseModel(options)
    result = compare(by_alg, model, options=options)
    print(format_compare(result))
    if isinstance(model, sv.PoseModel):
        print(f'pose model: {model.legs_run} legs run')
    return 0


if __name__ == '__main__':
    sys.exit(main())
