"""What the full graph costs the machine over the Table 1 run (lockstep): peak memory (the
resident set's high-water mark, ru_maxrss) and CPU time (user + system), from ``os.wait4`` of
each process, so that every thread (the executor's and Fast DDS's) and the whole life of the
process (start-up to shut-down) counts.

* in process: ``apds_bringup --algorithm A --executor E`` (every node and the simulator in one
  process, as ./apds run), on the EventsExecutor (./apds run's default); with --with-single
  also on the SingleThreadedExecutor (once, FCFS only: ~2 min);
* one process per node (apds_ros2/system/multiproc.py), per process and summed: the console scripts
  as shipped on the EventsExecutor (node_support's default), and with --with-single
  APDS_EXECUTOR=single (FCFS only);
* a floor: ``python -c 'import rclpy; rclpy.init(); Node(...)'`` in one process, for what
  the interpreter, rclpy and one DDS participant take before any of our code.

CPU time is repeated (--repeats, default 2; best and median); peak RSS is the maximum seen.
--quick: one repetition of FCFS on the one-package scenario (single.yaml).

    python bench/bench_resources.py [--repeats 2] [--with-single] [--out out/bench] [--quick]
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from apds_ros2 import constants as c
from apds_ros2.ecs.scenario import SCENARIO_DIR
from apds_ros2.system.multiproc import ProcessOptions, executable, run_processes
from apds_ros2.tools.bench import (
    ROOT,
    bench_args,
    ensure_domain,
    figure,
    figures_table,
    load_now,
    loads,
    markdown_table,
    measured,
    require_samples,
    second_domain,
    spread,
    write_result,
)

COMMAND = './apds bench resources'
QUICK_SCENARIO = str((SCENARIO_DIR / 'single.yaml').relative_to(ROOT))
_scenario: list[str] = []         # --quick: [QUICK_SCENARIO]
FLOOR = ("import rclpy, time; from rclpy.node import Node; rclpy.init(); n = Node('floor'); "
         "time.sleep(2.0); n.destroy_node(); rclpy.shutdown()")


def waited(argv: list[str], env: dict | None = None) -> dict:
    """Run argv to its end; its wall time, CPU time and peak RSS (os.wait4)."""
    t0 = time.perf_counter()
    with tempfile.TemporaryFile() as log:
        proc = subprocess.Popen(argv, stdin=subprocess.DEVNULL, stdout=log,
                                stderr=subprocess.STDOUT, cwd=ROOT, env=env)
        _, status, usage = os.wait4(proc.pid, 0)
        proc.returncode = os.waitstatus_to_exitcode(status)
        if proc.returncode != 0:
            log.seek(0)
            raise RuntimeError(f'{argv[0]} exited {proc.returncode}: '
                               f'{log.read()[-1500:].decode(errors="replace")}')
    return {'wall': time.perf_counter() - t0, 'cpu_s': usage.ru_utime + usage.ru_stime,
            'user_s': usage.ru_utime, 'system_s': usage.ru_stime,
            'maxrss_mib': usage.ru_maxrss / 1024}


def in_process(algorithm: str, executor: str) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        results = Path(tmp) / 'results.json'
        out = waited([*executable('apds_bringup', 'apds_ros2.system.bringup'),
                      '--algorithm', algorithm, *(['--scenario', *_scenario] if _scenario else []),
                      '--executor', executor, '--results', str(results)])
        r = json.loads(results.read_text())
    out['sim_time'] = r['time']
    return out


_multi_domain: list[int] = []


def multi(algorithm: str, launcher: str, executor: str) -> dict:
    if not _multi_domain:
        _multi_domain.append(second_domain())
    run = run_processes(ProcessOptions(algorithm=algorithm, launcher=launcher, executor=executor,
                                       scenario=''.join(_scenario),
                                       timeout=3600.0, start_timeout=120.0,
                                       domain_id=_multi_domain[0]))
    procs = {p.node: {'cpu_s': p.cpu_s, 'user_s': p.user_s, 'system_s': p.system_s,
                      'maxrss_mib': p.maxrss_kib / 1024, 'ended_by': p.ended_by}
             for p in run.processes}
    return {'wall': run.wall, 'sim_time': run.results['time'], 'processes': procs,
            'cpu_s': sum(p['cpu_s'] for p in procs.values()),
            'maxrss_mib': max(p['maxrss_mib'] for p in procs.values()),
            'sum_maxrss_mib': sum(p['maxrss_mib'] for p in procs.values())}


def main(argv: list[str] | None = None) -> int:
    p = bench_args('resources', __doc__.split('\n\n')[0], argv)
    p.add_argument('--repeats', type=int, default=2)
    p.add_argument('--with-single', action='store_true',
                   help='also on the SingleThreadedExecutor (~4 min more)')
    args = p.parse_args(argv)
    if not 1 <= args.repeats <= 20:
        p.error(f'--repeats {args.repeats}: give 1..20')
    ensure_domain()
    repeats = 1 if args.quick else args.repeats
    algorithms = (c.FCFS,) if args.quick else c.ALGORITHMS
    if args.quick:
        _scenario.append(QUICK_SCENARIO)
    single = args.with_single and not args.quick
    plan = [('in process, EventsExecutor', 'events', a, repeats, lambda a: in_process(a, 'events'))
            for a in algorithms]
    if single:
        plan.append(('in process, SingleThreadedExecutor', 'single', c.FCFS, 1,
                     lambda a: in_process(a, 'single')))
    plan += [('process per node, console scripts, EventsExecutor', 'multi-events', a, repeats,
              lambda a: multi(a, 'scripts', 'events')) for a in algorithms]
    if single:
        plan.append(('process per node, console scripts, SingleThreadedExecutor', 'multi-single',
                     c.FCFS, 1, lambda a: multi(a, 'scripts', 'single')))

    floor = []
    for _ in range(repeats):
        started = load_now()
        floor.append(measured(waited([sys.executable, '-c', FLOOR]), started))
    done = []
    for label, key, alg, n, fn in plan:
        runs = []
        for i in range(n):
            started = load_now()
            try:
                runs.append(measured(fn(alg), started))
            except (RuntimeError, TimeoutError) as exc:
                print(f'  {label} {alg}: {str(exc).splitlines()[0]}', flush=True)
                break
            r = runs[-1]
            print(f'  {label:<58} {alg:<4} {i + 1}/{n}: CPU {r["cpu_s"]:6.2f} s, peak RSS '
                  f'{r["maxrss_mib"]:6.1f} MiB, wall {r["wall"]:6.1f} s '
                  f'[load {os.getloadavg()[0]:.1f}]', flush=True)
        done.append({'label': label, 'key': key, 'algorithm': alg, 'runs': runs})
    require_samples('process usages (runs)', sum(len(m['runs']) for m in done),
                    sum(n for *_, n, _ in plan))

    rows, figures, per_process_rows = [], [], []
    f = spread([x['cpu_s'] for x in floor])
    rows.append(['floor: python + rclpy.init + one node (2 s idle)', '-', f'{f["best"]:.2f} / '
                 f'{f["median"]:.2f}', '-', f'{max(x["maxrss_mib"] for x in floor):.1f}', '-'])
    for m in done:
        if not m['runs']:
            rows.append([m['label'], m['algorithm'], 'failed', '-', '-', '-'])
            continue
        cpu = spread([r['cpu_s'] for r in m['runs']])
        sim = m['runs'][0]['sim_time']
        peak = max(r['maxrss_mib'] for r in m['runs'])
        total = (f'{max(r["sum_maxrss_mib"] for r in m["runs"]):.1f} (sum)'
                 if 'sum_maxrss_mib' in m['runs'][0] else '-')
        rows.append([m['label'], m['algorithm'], f'{cpu["best"]:.2f} / {cpu["median"]:.2f}',
                     f'{cpu["best"] / sim * 1e3:.1f}', f'{peak:.1f}', total])
        m['summary'] = {'cpu_s': cpu, 'peak_rss_mib': peak, 'sim_time': sim,
                        'cpu_ms_per_sim_s': cpu['best'] / sim * 1e3}
        shown = 'performance' if m['key'] == 'events' and m['algorithm'] == c.FCFS else ''
        what = f'{m["label"]}, {"single.yaml" if _scenario else "Table 1"} {m["algorithm"]}'
        figures.append(figure(f'{what}: CPU time (best)', cpu['best'], 's', COMMAND,
                              note=f'median {cpu["median"]:.2f} s', load=loads(m['runs']),
                              readme=shown))
        figures.append(figure(f'{what}: peak RSS' + (' (largest process)' if total != '-'
                                                     else ''), peak, 'MiB', COMMAND,
                              load=loads(m['runs']), readme=shown))
        if total != '-':
            figures.append(figure(f'{what}: peak RSS, all processes', float(total.split()[0]),
                                  'MiB', COMMAND, load=loads(m['runs'])))
        if 'processes' in m['runs'][0]:
            for node in m['runs'][0]['processes']:
                cpus = spread([r['processes'][node]['cpu_s'] for r in m['runs']])
                rss = max(r['processes'][node]['maxrss_mib'] for r in m['runs'])
                per_process_rows.append([m['label'], m['algorithm'], node,
                                         f'{cpus["best"]:.2f} / {cpus["median"]:.2f}',
                                         f'{rss:.1f}'])
    md = ('## Resources: the full graph over Table 1 (lockstep), from os.wait4\n\n'
          f'CPU = user + system over the process\'s whole life, best / median of the runs; '
          f'`{COMMAND}`.\n\n'
          + markdown_table(('bring-up', 'alg', 'CPU s', 'CPU ms per sim s', 'peak RSS MiB',
                            'RSS all processes MiB'), rows)
          + '\nPer process, one process per node:\n\n'
          + markdown_table(('bring-up', 'alg', 'process', 'CPU s', 'peak RSS MiB'),
                           per_process_rows)
          + '\n' + figures_table(figures))
    runs = [{'label': 'floor', **r} for r in floor] + [
        {'label': m['label'], 'algorithm': m['algorithm'], **r} for m in done for r in m['runs']]
    write_result(args.out, 'resources', {'figures': figures, 'runs': runs,
                                         'scenario': ''.join(_scenario) or 'Table 1'}, md)
    return 0


if __name__ == '__main__':
    sys.exit(main(sys.argv[1:]))
