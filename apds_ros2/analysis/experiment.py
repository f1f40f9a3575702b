"""FCFS vs EDF vs the optimum over many seeded random workloads (``./apds experiment``).

Workload i of seed S has seed S*10000 + i: ``--packages`` packages arriving at integer times
uniform in [0, --window] s, houses uniform, delivery times uniform 1..6 s, deadline = arrival
+ a slack uniform in [--slack-min, --slack-max] s. With the defaults (window 150 s, slack
100..700 s, against legs of 60 to 150 s) packages queue up while the AGV is out and their
deadline order is nearly independent of their arrival order, so FCFS and EDF pick different
orders on most workloads, and many packages are late, so max lateness has something to say.

Per workload: FCFS and EDF simulated by run_offline; the optimum by branch and bound
(apds_ros2/analysis/optimal.py) on the service model, started from the two simulated orders,
and replayed through the composition with a fixed-order SS (its simulated numbers are the
ones reported). With the exact model (--model pose, default) the prediction of every
replayed order equals the simulation, which the summary checks; with --model table also the
table model's optimum is known to be only as good as the table (it can lose to EDF in the
simulator). With the pose model the table model's own optimum is also scored exactly
(TABLE_OPT), to show what the simpler model would have chosen.

Writes experiment.json, summary.md and experiment.png to --out (drawn by
apds_ros2/report/experiment.py). Deterministic for a seed: nothing time-dependent goes into
the files, and the workloads are independent of --jobs.
"""

from __future__ import annotations

import multiprocessing
import random
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from apds_ros2 import constants as c
from apds_ros2.analysis import optimal as op
from apds_ros2.analysis import service as sv
from apds_ros2.ecs.world import rounded
from apds_ros2.system.offline import OfflineOptions, run_offline

POLICIES = (c.FCFS, c.EDF, op.OPTIMAL)
TABLE_OPT = 'TABLE_OPT'
METRICS = ('max_lateness', 'makespan')
EPS = 1e-6


@dataclass(frozen=True)
class Settings:
    workloads: int = 40
    packages: int = 8
    seed: int = 1
    window: int = 150
    slack_min: int = 100
    slack_max: int = 700
    model: str = 'pose'


def workload_seed(settings: Settings, index: int) -> int:
    return settings.seed * 10_000 + index


def workload(settings: Settings, index: int) -> dict[str, Any]:
    """Workload ``index`` as a scenario mapping (requests in arrival order)."""
    seed = workload_seed(settings, index)
    rng = random.Random(seed)
    requests = []
    for _ in range(settings.packages):
        at = rng.randint(0, settings.window)
        requests.append({'at': at, 'house': rng.choice((1, 2, 3)),
                         'delivery_time': rng.randint(1, 6),
                         'deadline': at + rng.randint(settings.slack_min, settings.slack_max)})
    requests.sort(key=lambda r: r['at'])
    return {'name': f'workload-{seed}', 'algorithm': c.FCFS,
            'end': {'all_delivered': True, 'max_time': 50_000}, 'requests': requests}


_MODELS: dict[str, Any] = {}


def _model(name: str) -> sv.ServiceModel:
    """One model per process: the pose model's legs are shared by every workload it runs."""
    if name not in _MODELS:
        _MODELS[name] = sv.PoseModel() if name == 'pose' else sv.calibrated_model()
    return _MODELS[name]


def _lex(block: dict[str, Any]) -> tuple[float, float]:
    return (block['max_lateness'], block['makespan'])


def run_workload(job: tuple[Settings, int]) -> dict[str, Any]:
    """Everything the experiment records about one workload."""
    settings, index = job
    scenario = workload(settings, index)
    by_alg = {alg: run_offline(OfflineOptions(scenario=scenario, algorithm=alg))
              for alg in (c.FCFS, c.EDF)}
    for alg, r in by_alg.items():
        if not r['complete']:
            raise RuntimeError(f'workload {index}: the {alg} run did not complete: {r["end"]}')
    model = _model(settings.model)
    cmp = op.compare(by_alg, model, replay=True)
    jobs = sv.jobs_from_results(by_alg[c.FCFS])
    policies: dict[str, Any] = {}
    for name in POLICIES:
        block = cmp[name]
        sim_rows = [r for r in block['packages'] if r['drop_simulated'] is not None]
        policies[name] = {
            'order': block['order'],
            'max_lateness': block['simulated']['max_lateness'],
            'makespan': block['simulated']['makespan'],
            'predicted': block['predicted'],
            'max_abs_residual': max(abs(r['drop_predicted'] - r['drop_simulated'])
                                    for r in sim_rows),
        }
    search = dict(cmp[op.OPTIMAL]['search'])
    policies[op.OPTIMAL]['search'] = search
    dispatched = {alg: list(op.dispatch(model, jobs, alg)) for alg in (c.FCFS, c.EDF)}
    if settings.model == 'pose':
        table = sv.calibrated_model()
        chosen = op.branch_and_bound(table, jobs)
        exact = op.evaluate(model, jobs, chosen.order)
        policies[TABLE_OPT] = {'order': list(chosen.order), 'max_lateness': exact.max_lateness,
                               'makespan': exact.makespan,
                               'predicted': {'max_lateness': chosen.max_lateness,
                                             'makespan': chosen.makespan},
                               'scored_by': 'pose model'}
    best = _lex(policies[op.OPTIMAL])
    record = {
        'index': index, 'seed': workload_seed(settings, index),
        'packages': [{'id': j.id, 'house': j.house, 'arrival': j.release,
                      'delivery_time': j.delivery_time, 'deadline': j.deadline} for j in jobs],
        'differ': policies[c.FCFS]['order'] != policies[c.EDF]['order'],
        'policies': policies,
        'gap': {name: {m: policies[name][m] - policies[op.OPTIMAL][m] for m in METRICS}
                for name in policies if name != op.OPTIMAL},
        'is_optimal': {name: not op.better(best, _lex(policies[name]))
                       for name in policies if name != op.OPTIMAL},
        'model_dispatch_matches': {alg: dispatched[alg] == policies[alg]['order']
                                   for alg in dispatched},
    }
    return rounded(record)


def run(settings: Settings, jobs: int = 1, progress: bool = False) -> dict[str, Any]:
    """The whole experiment as the JSON document."""
    work = [(settings, i) for i in range(settings.workloads)]
    records: list[dict[str, Any]] = []

    def show(r: dict[str, Any]) -> None:
        if progress:
            p = r['policies']
            print(f"[{r['index'] + 1:3d}/{settings.workloads}] seed {r['seed']}: Lmax FCFS "
                  f"{p['FCFS']['max_lateness']:7.1f} EDF {p['EDF']['max_lateness']:7.1f} OPT "
                  f"{p['OPTIMAL']['max_lateness']:7.1f} | makespan FCFS "
                  f"{p['FCFS']['makespan']:6.1f} EDF {p['EDF']['makespan']:6.1f} OPT "
                  f"{p['OPTIMAL']['makespan']:6.1f}{'' if r['differ'] else '  (FCFS = EDF)'}",
                  flush=True)

    if jobs > 1 and len(work) > 1:
        with multiprocessing.get_context('fork').Pool(min(jobs, len(work))) as pool:
            for r in pool.imap(run_workload, work, chunksize=1):
                records.append(r)
                show(r)
    else:
        for w in work:
            records.append(run_workload(w))
            show(records[-1])
    return {'settings': asdict(settings), 'workloads': records}


# --- summary --------------------------------------------------------------------------------
def describe(values: Sequence[float]) -> dict[str, float]:
    a = np.asarray(values, dtype=float)
    return {'mean': float(a.mean()), 'median': float(np.median(a)),
            'p90': float(np.percentile(a, 90)), 'max': float(a.max()), 'min': float(a.min())}


def summarize(doc: dict[str, Any]) -> dict[str, Any]:
    recs = doc['workloads']
    names = [n for n in (*POLICIES, TABLE_OPT) if n in recs[0]['policies']]
    n = len(recs)
    stats = {name: {m: describe([r['policies'][name][m] for r in recs]) for m in METRICS}
             for name in names}
    others = [x for x in names if x != op.OPTIMAL]
    optimal = {name: {'lexicographic': sum(r['is_optimal'][name] for r in recs),
                      'max_lateness': sum(abs(r['gap'][name]['max_lateness']) <= EPS
                                          for r in recs)} for name in others}
    gaps = {name: {m: describe([r['gap'][name][m] for r in recs]) for m in METRICS}
            for name in others}
    differ = [r for r in recs if r['differ']]

    def head_to_head(metric: str) -> dict[str, int]:
        d = [r['policies'][c.EDF][metric] - r['policies'][c.FCFS][metric] for r in differ]
        return {'EDF_better': sum(x < -EPS for x in d), 'FCFS_better': sum(x > EPS for x in d),
                'equal': sum(abs(x) <= EPS for x in d)}

    residual = max(r['policies'][p]['max_abs_residual'] for r in recs for p in POLICIES)
    matches = {alg: sum(r['model_dispatch_matches'][alg] for r in recs)
               for alg in (c.FCFS, c.EDF)}
    nodes = [r['policies'][op.OPTIMAL]['search']['nodes'] for r in recs]
    return {'workloads': n, 'differ': len(differ), 'stats': stats, 'optimal': optimal,
            'gaps': gaps, 'fcfs_vs_edf': {m: head_to_head(m) for m in METRICS},
            'max_abs_residual': residual, 'model_dispatch_matches': matches,
            'search_nodes': describe(nodes)}
