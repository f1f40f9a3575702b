"""The fleet (issue 16): lockstep speed and CPU per simulated second against the number of
vehicles N, in one process and across hosts, on Table 1 and on a seeded random workload.

* one process: ``bringup.run_once``'s system (every node, EventsExecutor) with
  ``RunOptions(vehicles=N)``, each run in a fresh process of its own (``--one``), as ./apds run
  would be; its stepping timed at the simulator's step, as bench_speed does (step 0 to the
  run's end); its CPU from the process's getrusage over the run (rclpy.init to shutdown) and
  over the stepping alone.
* hosts: ``supervisor.run_processes(ProcessOptions(vehicles=N, hosts=True))``, as
  ``./apds fleet --hosts`` runs it: one process per node, the simulator, the scheduling
  services and the manager, and each vehicle on a network namespace host of its own (root
  only); stepping from the simulator's log (``MultiprocRun.stepping``); CPU the sum of the node
  processes' own (os.wait4: start-up and bring-up included). By default only on Table 1:
  across hosts the workload runs at 6x to 18x real time, ~30 min a repetition more.

Lockstep speed = simulated s / stepping wall s. CPU per simulated second against N is fitted
by least squares (CPU s per sim s = a + b N): b is what each vehicle adds. The workload is 100
packages at random integer times over 0..600 s to houses 1..3 (analysis/experiment.py's
``workload``, seed 3), written as a scenario YAML to a temporary folder. Target (issue 16): 3
vehicles on Table 1 at least 50x real time in one process (stepping, the median).

Every configuration is repeated (--repeats, default 2; the median is reported), the
repetitions interleaved so that the load drifts over all of them alike. --quick: one
repetition of N = 1 and 2 on two_in_turn.yaml in one process (the hosts path has its own test,
test/fleet/test_fleet_hosts.py, so the suite does not run it twice).

    python bench/bench_fleet.py [--repeats 2] [--vehicles 1,2,3,5] [--hosts-vehicles 1,2,3,5]
                                [--hosts-on table1] [--out out/bench] [--quick]
"""

from __future__ import annotations

import os
import resource
import shutil
import statistics
import sys
import tempfile
import time
from argparse import SUPPRESS
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import yaml

from apds_ros2.analysis.experiment import Settings, workload
from apds_ros2.ecs.scenario import SCENARIO_DIR
from apds_ros2.tools.bench import (
    ROOT,
    bench_args,
    child_run,
    ensure_domain,
    figure,
    figures_table,
    fmt,
    hand_back,
    load_now,
    loads,
    markdown_table,
    measured,
    require_samples,
    spread,
    write_result,
)

COMMAND = './apds bench fleet'
VEHICLES = (1, 2, 3, 5)
QUICK_VEHICLES = (1, 2)
QUICK_HOSTS = (2,)
QUICK_SCENARIO = str((SCENARIO_DIR / 'two_in_turn.yaml').relative_to(ROOT))
# Seed 3: every N here delivers all 100 (seed 1 loses a vehicle off the road with 5 vehicles,
# seed 2 with 3: Composition(OfflineOptions(vehicles=N, scenario=workload(...))) says so too).
WORKLOAD = Settings(packages=100, window=600, seed=3)
TARGET = (3, 50.0)            # issue 16: 3 vehicles, Table 1, one process, >= 50x real time
ONE, HOSTS = 'one process', 'hosts'
RUN_TIMEOUT_S = 3600.0


# --- one run each way ------------------------------------------------------------------------
def cpu_seconds() -> float:
    """User + system CPU seconds of this process, every thread."""
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


def in_process(vehicles: int, scenario: str) -> dict[str, Any]:
    """One run as bringup.run_once does it, timed and its CPU taken from step 0 to the end
    (at the simulator's step) and over the whole run."""
    import rclpy
    from rclpy.context import Context

    from apds_ros2.system.bringup import ApdsSystem, RunOptions
    options = RunOptions(vehicles=vehicles, scenario=scenario, timeout=RUN_TIMEOUT_S)
    marks: dict[str, float] = {}
    cpu0 = cpu_seconds()
    t0 = time.perf_counter()
    context = Context()
    rclpy.init(args=['apds', *options.ros_args()], context=context)
    system = None
    try:
        system = ApdsSystem(options, context)
        sim = system.sim
        run_step = sim._run_step

        def timed_step(k: int) -> None:
            if k == 0:
                marks['start'], marks['cpu_start'] = time.perf_counter(), cpu_seconds()
            run_step(k)
            if sim.finished and 'end' not in marks:
                marks['end'], marks['cpu_end'] = time.perf_counter(), cpu_seconds()
        sim._run_step = timed_step
        results = system.run()
    finally:
        if system is not None:
            system.close()
        rclpy.shutdown(context=context)
    if not {'start', 'end'} <= set(marks):
        raise RuntimeError('the simulator never stepped to its end')
    return {'wall': time.perf_counter() - t0, 'cpu': cpu_seconds() - cpu0,
            'stepping': marks['end'] - marks['start'],
            'stepping_cpu': marks['cpu_end'] - marks['cpu_start'], **outcome(results)}


def outcome(results: dict[str, Any]) -> dict[str, Any]:
    """What a run's results say beside its timing: how far it got and how it ended."""
    return {'sim_time': results['time'], 'steps': results['steps'],
            'complete': results['complete'], 'end': results['end']['reason'],
            'requested': results['requested'], 'delivered': results['delivered']}


def isolated(vehicles: int, scenario: str) -> dict[str, Any]:
    """``in_process`` in a fresh process (``--one``): runs in one process leave nodes behind
    (ApdsSystem.close), which later runs would meet."""
    cmd = [sys.executable, __file__, '--one', str(vehicles), '--scenario', scenario]
    run, returncode, stderr = child_run(cmd)
    if run is None:
        raise RuntimeError(f'in-process run exited {returncode}: {stderr}')
    return run


def on_hosts(vehicles: int, scenario: str) -> dict[str, Any]:
    """One ./apds fleet --hosts run: one process per node, each vehicle on its own host."""
    from apds_ros2.system.processes import ProcessOptions
    from apds_ros2.system.supervisor import run_processes
    run = run_processes(ProcessOptions(vehicles=vehicles, hosts=True, scenario=scenario,
                                       timeout=RUN_TIMEOUT_S, start_timeout=120.0))
    if run.stepping is None:
        raise RuntimeError("the simulator's start and end lines are not in its log")
    return {'wall': run.wall, 'first_step': run.first_step, 'stepping': run.stepping,
            'cpu': sum(p.cpu_s for p in run.processes), 'processes': len(run.processes),
            **outcome(run.results)}


def hosts_unavailable() -> str:
    """Why hosts cannot run here ('' if they can)."""
    if os.geteuid() != 0:
        return 'network namespaces need root (this run is not root)'
    if shutil.which('ip') is None:
        return 'network namespaces need iproute2 (no ip command)'
    return ''


# --- the figures -----------------------------------------------------------------------------
def least_squares(xs: Sequence[float], ys: Sequence[float]) -> tuple[float, float] | None:
    """(intercept, slope) of the least-squares line through (xs, ys); None without two
    distinct xs."""
    if len(set(xs)) < 2:
        return None
    mx, my = statistics.fmean(xs), statistics.fmean(ys)
    slope = (sum((x - mx) * (y - my) for x, y in zip(xs, ys, strict=True))
             / sum((x - mx) ** 2 for x in xs))
    return my - slope * mx, slope


def summarise(runs: list[dict[str, Any]]) -> dict[str, Any]:
    """One configuration's repetitions: speed and CPU per simulated second (medians)."""
    speed = spread([r['sim_time'] / r['stepping'] for r in runs])
    per_sim = spread([r['cpu'] / r['sim_time'] for r in runs])
    out = {'runs': len(runs), 'speed': speed, 'cpu_per_sim_s': per_sim,
           'sim_time': statistics.median(r['sim_time'] for r in runs),
           'stepping': spread([r['stepping'] for r in runs]),
           'complete': all(r['complete'] for r in runs),
           'ends': sorted({r['end'] for r in runs}),
           'delivered': f'{min(r["delivered"] for r in runs)}/{runs[0]["requested"]}'}
    if all('stepping_cpu' in r for r in runs):
        out['stepping_cpu_per_sim_s'] = spread([r['stepping_cpu'] / r['sim_time']
                                                for r in runs])
    return out


def growth(summary: dict[tuple[str, str, int], dict[str, Any]], scenario: str,
           mode: str) -> dict[str, Any] | None:
    """How CPU per simulated second grows with N for one scenario and bring-up."""
    points = sorted((n, s['cpu_per_sim_s']['median']) for (sc, m, n), s in summary.items()
                    if sc == scenario and m == mode)
    fit = least_squares([n for n, _ in points], [y for _, y in points])
    if fit is None:
        return None
    intercept, slope = fit
    return {'points': points, 'intercept': intercept, 'slope': slope,
            'ratio': points[-1][1] / points[0][1], 'span': (points[0][0], points[-1][0])}


def report(summary: dict, scenarios: dict[str, str], runs: list[dict], hosts_plan: str,
           quick: bool) -> tuple[list[dict], str]:
    """The figures and the Markdown of the whole benchmark."""
    figures, rows, fits = [], [], []
    target_n, target_x = TARGET
    for (sc, mode, n), s in summary.items():
        mine = [r for r in runs if (r['scenario'], r['mode'], r['vehicles']) == (sc, mode, n)]
        is_target = not quick and (sc, mode, n) == ('Table 1', ONE, target_n)
        med = s['speed']['median']
        figures.append(figure(
            f'fleet, {sc}, {n} vehicle{"s" * (n > 1)}, lockstep, {mode}: stepping (median)',
            med, 'x real time', COMMAND,
            target=f'>= {target_x:g}x' if is_target else '',
            met=med >= target_x if is_target else None, readme='performance' if is_target
            else '', load=loads(mine),
            note=f'slowest run {s["speed"]["best"]:.1f}x, {s["cpu_per_sim_s"]["median"]:.3f} CPU s '
                 f'per sim s' + ('' if s['complete'] else f', ended: {", ".join(s["ends"])}')))
        rows.append([sc, mode, n, s['runs'], f'{s["sim_time"]:.1f}',
                     f'{s["stepping"]["median"]:.2f}',
                     f'{med:.1f} / {s["speed"]["best"]:.1f}',
                     f'{s["cpu_per_sim_s"]["median"]:.3f}',
                     fmt(s.get('stepping_cpu_per_sim_s', {}).get('median'), 3),
                     s['delivered'] + ('' if s['complete'] else f' ({", ".join(s["ends"])})'),
                     f'{min(loads(mine)):.1f}-{max(loads(mine)):.1f}'])
    for sc in scenarios:
        for mode in (ONE, HOSTS):
            g = growth(summary, sc, mode)
            if g is None:
                continue
            fits.append([sc, mode, ', '.join(f'{n}: {y:.3f}' for n, y in g['points']),
                         f'{g["slope"]:+.4f}', f'{g["intercept"]:.4f}', f'{g["ratio"]:.2f}'])
            figures.append(figure(
                f'fleet, {sc}, {mode}: CPU per simulated s added per vehicle (least squares '
                f'over N = {", ".join(str(n) for n, _ in g["points"])})',
                round(g['slope'] * 1e3, 2), 'CPU ms per sim s per vehicle', COMMAND, load=loads(
                    r for r in runs if (r['scenario'], r['mode']) == (sc, mode)),
                readme='performance' if (sc, mode) == ('Table 1', ONE) and not quick else '',
                note=f'CPU s per sim s = {g["intercept"]:.3f} + {g["slope"]:.4f} N; N = '
                     f'{g["span"][1]} takes '
                     f'{g["ratio"]:.2f}x the CPU per sim s of N = {g["span"][0]}'))
    target = summary.get(('Table 1', ONE, target_n))
    verdict = ('not measured (--quick, or 3 vehicles not among --vehicles)' if quick
               or target is None else
               f'**{"met" if target["speed"]["median"] >= target_x else "not met"}**: '
               f'{target["speed"]["median"]:.1f}x (median of {target["runs"]})')
    md = ['## Fleet: lockstep speed and CPU per simulated second against N vehicles\n',
          f'Scenarios: {"; ".join(f"{k} ({describe(v)})" for k, v in scenarios.items())}. '
          f'One process: every node in one process, EventsExecutor, a fresh process per run. '
          f'Hosts: one process per node, the simulator, the scheduling services and the '
          f'manager, and each vehicle on a network namespace host of its own '
          f'(`./apds fleet --hosts`): {hosts_plan}. Speed = simulated s / stepping wall s '
          f'(step 0 to the run\'s end); CPU per sim s: one process, the process\'s own over '
          f'the run (and over the stepping alone); hosts, the node processes\' sum, start-up '
          f'and bring-up included. `{COMMAND}`.\n',
          f'Target (issue 16), 3 vehicles on Table 1 at least {target_x:g}x real time in one '
          f'process: {verdict}.\n',
          markdown_table(('scenario', 'bring-up', 'N', 'runs', 'sim s', 'stepping s (median)',
                          'x real time (median / slowest run)', 'CPU s per sim s',
                          'stepping CPU s per sim s', 'delivered', 'load'), rows)]
    if fits:
        md.append('\nHow CPU per simulated second grows with N (least squares, a + b N):\n\n'
                  + markdown_table(('scenario', 'bring-up', 'CPU s per sim s by N',
                                    'b: per vehicle', 'a', 'largest N / N = 1'), fits))
    md.append('\n' + figures_table(figures))
    return figures, '\n'.join(md)


def describe(scenario: str) -> str:
    if not scenario:
        return "the spec's 8 packages"
    if Path(scenario).is_relative_to(ROOT) or not Path(scenario).is_absolute():
        return scenario
    return (f'arrivals at random integer times over 0..{WORKLOAD.window} s, houses 1..3: '
            f'analysis/experiment.py\'s workload, its seed {WORKLOAD.seed * 10_000}')


# --- the benchmark ---------------------------------------------------------------------------
def counts(text: str) -> tuple[int, ...]:
    try:
        out = tuple(int(x) for x in text.split(',') if x.strip())
    except ValueError:
        out = ()
    if not out or any(not 1 <= n <= 32 for n in out):
        raise SystemExit(f'bench_fleet: {text!r}: give vehicle counts 1..32, comma-separated')
    return out


def main(argv: list[str] | None = None) -> int:
    p = bench_args('fleet', __doc__.split('\n\n')[0], argv)
    p.add_argument('--repeats', type=int, default=2,
                   help='repetitions of every configuration (default 2; the median is reported)')
    p.add_argument('--vehicles', default=','.join(map(str, VEHICLES)),
                   help='vehicle counts in one process (default 1,2,3,5)')
    p.add_argument('--hosts-vehicles', default=','.join(map(str, VEHICLES)),
                   help='vehicle counts across hosts (default 1,2,3,5; root only)')
    p.add_argument('--hosts-on', default='table1',
                   help="the scenarios across hosts: table1 (default), workload, both "
                        "(table1,workload: ~30 min more a repetition) or none")
    p.add_argument('--one', type=int, help=SUPPRESS)
    p.add_argument('--scenario', default='', help=SUPPRESS)
    args = p.parse_args(argv)
    if not 1 <= args.repeats <= 20:
        p.error(f'--repeats {args.repeats}: give 1..20')
    ensure_domain()
    if args.one:
        hand_back(in_process(args.one, args.scenario))
        return 0
    hosts_on = {x.strip() for x in args.hosts_on.replace('both', 'table1,workload').split(',')
                if x.strip()} - {'none'}
    if hosts_on - {'table1', 'workload'}:
        p.error(f'--hosts-on {args.hosts_on}: give table1, workload or both (or none)')
    repeats = 1 if args.quick else args.repeats
    one_ns = QUICK_VEHICLES if args.quick else counts(args.vehicles)
    hosts_ns = QUICK_HOSTS if args.quick else counts(args.hosts_vehicles)
    skipped = hosts_unavailable()
    with tempfile.TemporaryDirectory(prefix='apds-bench-fleet-') as tmp:
        if args.quick:
            scenarios = {Path(QUICK_SCENARIO).stem: QUICK_SCENARIO}
            hosts_keys = set()      # the hosts path's own test: test/fleet/test_fleet_hosts.py
        else:
            path = Path(tmp) / 'fleet-workload.yaml'
            path.write_text(yaml.safe_dump(workload(WORKLOAD, 0), sort_keys=False))
            name = f'workload ({WORKLOAD.packages} packages, seed {WORKLOAD.seed})'
            scenarios = {'Table 1': '', name: str(path)}
            hosts_keys = set() if skipped else {k for k, short in
                                                (('Table 1', 'table1'), (name, 'workload'))
                                                if short in hosts_on}
        plan = [(sc, mode, n) for sc in scenarios
                for mode, ns in ((ONE, one_ns), (HOSTS, hosts_ns if sc in hosts_keys else ()))
                for n in ns]
        runs = measure(plan, scenarios, repeats)
    require_samples('runs (see the failures above)', len(runs), len(plan) * repeats)
    summary = {key: summarise([r for r in runs if (r['scenario'], r['mode'],
                                                    r['vehicles']) == key]) for key in plan}
    hosts_plan = hosts_text(skipped, hosts_keys, scenarios, hosts_ns, args.quick)
    figures, md = report(summary, scenarios, runs, hosts_plan, args.quick)
    write_result(args.out, 'fleet', {
        'figures': figures, 'runs': runs, 'scenarios': scenarios,
        'summary': {f'{sc} | {mode} | {n}': s for (sc, mode, n), s in summary.items()},
        'hosts': hosts_plan, 'hosts_skipped': skipped or None,
        'workload': None if args.quick else vars(WORKLOAD)}, md)
    return 0


def hosts_text(skipped: str, keys: set[str], scenarios: dict[str, str], ns: tuple[int, ...],
               quick: bool) -> str:
    """What ran across hosts, and why not more (the .md says it)."""
    if quick:
        return 'not run (--quick; test/fleet/test_fleet_hosts.py runs the fleet across hosts)'
    if skipped:
        return f'skipped: {skipped}'
    if not keys:
        return 'not run (--hosts-on none)'
    text = (f'on {" and ".join(k for k in scenarios if k in keys)} with N = '
            f'{", ".join(map(str, ns))}')
    if quick:
        return text
    if len(keys) < len(scenarios):
        return text + (' only, to keep the benchmark short: the workload across hosts runs at '
                       '6x to 18x real time (`--hosts-on table1,workload` adds ~30 min a '
                       'repetition)')
    return text if ns == VEHICLES else text + ' (--hosts-vehicles)'


def measure(plan: list[tuple[str, str, int]], scenarios: dict[str, str],
            repeats: int) -> list[dict[str, Any]]:
    """Every repetition of the plan, interleaved (each repetition runs the whole plan)."""
    runs = []
    for i in range(repeats):
        for sc, mode, n in plan:
            started = load_now()
            try:
                r = (isolated if mode == ONE else on_hosts)(n, scenarios[sc])
            except (RuntimeError, TimeoutError, OSError) as exc:
                print(f'  {sc} {mode} N={n} {i + 1}/{repeats}: {type(exc).__name__}: '
                      f'{(str(exc).splitlines() or [""])[0]}', flush=True)
                continue
            runs.append(measured({'scenario': sc, 'mode': mode, 'vehicles': n,
                                  'repetition': i, **r}, started))
            print(f'  {sc:<32} {mode:<11} N={n} {i + 1}/{repeats}: '
                  f'{r["sim_time"] / r["stepping"]:6.1f}x ({r["stepping"]:.1f} s stepping, '
                  f'{r["wall"]:.1f} s wall), {r["cpu"] / r["sim_time"]:.3f} CPU s per sim s, '
                  f'{r["delivered"]}/{r["requested"]} {r["end"]} [load {load_now():.1f}]',
                  flush=True)
    return runs


if __name__ == '__main__':
    sys.exit(main(sys.argv[1:]))
