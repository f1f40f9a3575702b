"""How fast the system does its job: Table 1 (FCFS and EDF) in lockstep mode with the full
ROS 2 graph, as a multiple of real time (simulated seconds / wall seconds) and of the course
simulator's 2x, brought up several ways, against the same composition without ROS; every
configuration first on the machine as it is (idle), then again under load: busy loops
(bench.BackgroundLoad) holding the 1-minute load average near --loaded (default 5), in the
same invocation, each run recording the load it saw.

* offline     run_offline (apds_ros2/system/offline.py): the same machines and world, no ROS; the
              ceiling, byte-identical results.
* events      one process, every node on rclpy.experimental.EventsExecutor (./apds run's
              default), as bringup.run_once does it, in a fresh process per run.
* multi-scripts-events   one process per node (apds_ros2/system/multiproc.py): the console
              scripts as shipped (node_support's default executor).
* demo        the whole ``./apds demo`` (both runs, the report and its plots) through a
              subprocess, against the simulated span of its two runs.
* on request (--only): single (one process, SingleThreadedExecutor, ~2 min a run),
              multi-scripts-single, multi-timed-spin-events, profile.

Per run: *end to end* is the wall time from bring-up to the results (rclpy.init, node
creation, discovery, lifecycle bring-up, every step; for multi: from the first spawn to the
results file); *stepping* is from the simulator's step 0 to its last step (in process: timed
at the simulator's step; multi: the simulator's log stamps). Each configuration is repeated
(--repeats, default 2, to keep a full ./apds bench within ~25 min) and the best and the median
are reported. Targets (issue 13): in one process >= 116x idle and >= 100x at load ~5, one
process per node >= 57x idle, the demo >= 112x idle, all end to end. --quick: one run of FCFS
on the one-package scenario (single.yaml), under load only offline and events, no settling.

--profile samples one in-process EventsExecutor FCFS run with py-spy --native (a separate
process) and sorts every sample of the executor's thread into where the time goes per step
(DDS publish, take and deserialisation, our Python, rclpy's, the executor's C++); the
per-thread CPU times of an unprofiled run show what the DDS threads add. Without py-spy
installed it falls back to cProfile (no native split).

    python bench/bench_speed.py [--repeats 2] [--loaded 5] [--only events,demo] [--profile]
"""

from __future__ import annotations

import collections
import json
import os
import re
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from argparse import SUPPRESS
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from apds_ros2 import constants as c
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
    under_load,
    write_result,
)

COMMAND = './apds bench speed'
COURSE = c.COURSE_REAL_TIME_FACTOR
LOADED = 5.0
QUICK_SCENARIO = str((SCENARIO_DIR / 'single.yaml').relative_to(ROOT))


# --- one run each way ---------------------------------------------------------------------------
def cpu_seconds(who: int = resource.RUSAGE_SELF) -> float:
    """User + system CPU seconds of this process (every thread), or of its waited children."""
    r = resource.getrusage(who)
    return r.ru_utime + r.ru_stime


def thread_cpu() -> dict[int, tuple[str, float]]:
    """CPU seconds per thread of this process, by thread id (Linux /proc)."""
    tick = os.sysconf('SC_CLK_TCK')
    out = {}
    for task in Path('/proc/self/task').iterdir():
        try:
            name = (task / 'comm').read_text().strip()
            fields = (task / 'stat').read_text().rsplit(')', 1)[1].split()
        except OSError:
            continue
        out[int(task.name)] = (name, (int(fields[11]) + int(fields[12])) / tick)
    return out


def thread_groups(before: dict, after: dict) -> dict[str, float]:
    """CPU seconds per thread kind over a run: the main thread, Fast DDS's, the rest."""
    groups: dict[str, float] = collections.Counter()
    main = os.getpid()
    for tid, (name, cpu) in after.items():
        used = cpu - before.get(tid, (name, 0.0))[1]
        if tid == main:
            kind = 'main thread (executor, callbacks, publish)'
        elif name.startswith('dds.'):
            kind = f'Fast DDS {name.split(".")[1]} threads'
        else:
            kind = 'other threads'
        groups[kind] += used
    return dict(groups)


def never_idle() -> None:
    """For ``--never-idle``: every participant acks every step, as before idle members (the
    SS not in use, the manager between switches) were let off (docs/performance.md)."""
    from apds_ros2.lockstep import participant
    init = participant.LockstepParticipant.__init__

    def patched(self, *args, **kwargs) -> None:
        kwargs['idle'] = None
        init(self, *args, **kwargs)
    participant.LockstepParticipant.__init__ = patched


def in_process(algorithm: str, executor: str, with_threads: bool = False) -> dict:
    """One run as bringup.run_once does it, timed end to end and from step 0 to the end."""
    import rclpy
    from rclpy.context import Context

    from apds_ros2.system.bringup import ApdsSystem, RunOptions
    options = RunOptions(algorithm=algorithm, executor=executor, timeout=3600.0,
                         scenario=''.join(_SCENARIO))
    marks: dict[str, float] = {}
    before = thread_cpu() if with_threads else {}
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
                marks['start'] = time.perf_counter()
            run_step(k)
            if sim.finished and 'end' not in marks:
                marks['end'] = time.perf_counter()
        sim._run_step = timed_step
        results = system.run()
        after = thread_cpu() if with_threads else {}
        traffic = message_counts(system, results['steps']) if with_threads else None
    finally:
        if system is not None:
            system.close()
        rclpy.shutdown(context=context)
    wall = time.perf_counter() - t0
    out = {'wall': wall, 'cpu': cpu_seconds() - cpu0,
           'stepping': marks['end'] - marks['start'], 'sim_time': results['time'],
           'steps': results['steps'], 'complete': results['complete'],
           'makespan': results['makespan']}
    if with_threads:
        out['thread_cpu'] = thread_groups(before, after)
        out['messages'] = traffic
    return out


def message_counts(system, steps: int) -> dict:
    """DDS messages of the run: published per topic (the lockstep counts, plus ticks and
    acks) and deliveries (x the topic's subscribers), per step."""
    sim = system.sim
    co = sim._coordinator
    published = dict(co.totals())
    published[c.TICK] = steps
    published[c.ACK] = co.acks_received
    delivered = {t: n * sim.count_subscribers(t) for t, n in published.items()}
    return {'published_per_step': sum(published.values()) / steps,
            'delivered_per_step': sum(delivered.values()) / steps,
            'published': published, 'delivered': delivered}


def isolated(algorithm: str, executor: str, with_threads: bool = False) -> dict:
    """``in_process`` in a fresh process of its own (``--one``), as ./apds run would be: runs
    in one process leave nodes behind (ApdsSystem.close), which later runs would meet."""
    cmd = [sys.executable, __file__, '--one', executor, algorithm]
    cmd += ['--threads'] if with_threads else []
    cmd += ['--never-idle'] if _NEVER_IDLE else []
    cmd += ['--scenario', *_SCENARIO] if _SCENARIO else []
    run, returncode, stderr = child_run(cmd)
    if run is None:
        raise RuntimeError(f'in-process run exited {returncode}: {stderr}')
    return run


_NEVER_IDLE: list[bool] = []     # --never-idle given
_SCENARIO: list[str] = []        # --quick or --scenario: [its path]; [] = Table 1


def offline(algorithm: str) -> dict:
    from apds_ros2.system.offline import OfflineOptions, run_offline
    cpu0 = cpu_seconds()
    t0 = time.perf_counter()
    r = run_offline(OfflineOptions(algorithm=algorithm, scenario=''.join(_SCENARIO)))
    wall = time.perf_counter() - t0
    return {'wall': wall, 'cpu': cpu_seconds() - cpu0, 'stepping': wall, 'sim_time': r['time'],
            'steps': r['steps'], 'complete': r['complete'], 'makespan': r['makespan']}


_multi_domain: list[int] = []


def multi(algorithm: str, launcher: str, executor: str, start_timeout: float | None) -> dict:
    from apds_ros2.system.multiproc import ProcessOptions, run_processes
    from apds_ros2.tools.bench import second_domain
    if not _multi_domain:
        _multi_domain.append(second_domain())
    run = run_processes(ProcessOptions(algorithm=algorithm, launcher=launcher, executor=executor,
                                       scenario=''.join(_SCENARIO),
                                       timeout=3600.0, start_timeout=start_timeout,
                                       domain_id=_multi_domain[0]))
    r = run.results
    return {'wall': run.wall, 'cpu': sum(p.cpu_s for p in run.processes),
            'stepping': run.stepping, 'first_step': run.first_step,
            'sim_time': r['time'], 'steps': r['steps'], 'complete': r['complete'],
            'makespan': r['makespan'],
            'manager_restarts': run.manager_restarts,
            'processes': {p.node: {'cpu_s': p.cpu_s, 'maxrss_kib': p.maxrss_kib,
                                   'ended_by': p.ended_by} for p in run.processes}}


def demo() -> dict:
    """The whole ./apds demo in a subprocess; its CPU from os.wait4 (its worker included; not
    the load generator's loops, which are children of this process too)."""
    out = Path(tempfile.mkdtemp(prefix='apds-bench-demo-'))
    try:
        extra = ['--scenario', *_SCENARIO, '--no-plots'] if _SCENARIO else []
        t0 = time.perf_counter()
        with tempfile.TemporaryFile() as log:
            proc = subprocess.Popen([str(ROOT / 'apds'), 'demo', '--out', str(out), *extra],
                                    cwd=ROOT, stdout=log, stderr=subprocess.STDOUT)
            _, status, usage = os.wait4(proc.pid, 0)
            wall = time.perf_counter() - t0
            log.seek(0)
            stdout = log.read().decode(errors='replace')
        cpu = usage.ru_utime + usage.ru_stime
        returncode = proc.returncode = os.waitstatus_to_exitcode(status)
        if returncode != 0:
            raise RuntimeError(f'./apds demo exited {returncode}: {stdout[-1500:]}')
        sims = {alg: json.loads((out / f'sim-{alg}.json').read_text())
                for alg in c.ALGORITHMS if (out / f'sim-{alg}.json').is_file()}
        runs = {alg: float(m) for alg, m in re.findall(
            r'\[(\w+)\] \d+/\d+ delivered, sim [\d.]+ s in ([\d.]+) s wall', stdout)}
        return {'wall': wall, 'cpu': cpu, 'sim_time': sum(s['time'] for s in sims.values()),
                'run_walls': runs, 'complete': all(s['complete'] for s in sims.values())}
    finally:
        shutil.rmtree(out, ignore_errors=True)


# --- the profile ------------------------------------------------------------------------------
PROFILED_RUN = """
import sys
from apds_ros2.system.bringup import RunOptions, run_once
run_once(RunOptions(algorithm='FCFS', executor='events', timeout=3600.0))
"""
CATEGORIES = (
    'DDS publish: serialise, write, in-process delivery to readers',
    'take and deserialise: rmw take, CDR -> Python message objects',
    'our Python: simulator world and track projection',
    'our Python: lockstep barrier (coordinator, participants)',
    'our Python: nodes and machines',
    'message objects built by our code (rosidl Python __init__/setters)',
    'rclpy Python (publish wrappers, lifecycle publisher, logging)',
    "executor C++: event queue, dispatch into Python",
)
_PY_FRAME = re.compile(r'^(.*) \((.+\.py):\d+\)$')


def classify(frames: list[str]) -> str:
    """The category of one py-spy --native sample (frames root first)."""
    top = next((i for i, f in enumerate(frames) if f.startswith('ApdsSystem.run ')), None)
    if top is None:
        return 'start-up and shut-down (init, node creation, discovery, teardown)'
    message = False
    for frame in reversed(frames[top + 1:]):       # below the spin call only
        m = _PY_FRAME.match(frame)
        if m is None:                                    # a native frame
            if 'convert_from_py' in frame or 'rcl_publish' in frame or '__rmw_publish' in frame:
                return CATEGORIES[0]
            if 'convert_to_py' in frame or 'rcl_take' in frame or 'deserializ' in frame:
                return CATEGORIES[1]
            continue
        path = m.group(2)
        if '/msg/_' in path:
            message = True
            continue
        if path.startswith('apds_ros2/'):
            if message:
                return CATEGORIES[5]
            if path.startswith(('apds_ros2/ecs/world', 'apds_ros2/track/')):
                return CATEGORIES[2]
            if path.startswith('apds_ros2/lockstep/'):
                return CATEGORIES[3]
            return CATEGORIES[4]
        if path.startswith('rclpy/') and not message:
            return CATEGORIES[6]
    return CATEGORIES[1] if message else CATEGORIES[7]


def profile_py_spy(py_spy: str) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        raw = Path(tmp) / 'profile.raw'
        proc = subprocess.run([py_spy, 'record', '--native', '--rate', '100', '--format', 'raw',
                               '--output', str(raw), '--', sys.executable, '-c', PROFILED_RUN],
                              cwd=ROOT, capture_output=True, text=True)
        if not raw.is_file():
            raise RuntimeError(f'py-spy wrote no profile: {proc.stderr[-1500:]}')
        counts: dict[str, int] = collections.Counter()
        top: dict[str, int] = collections.Counter()
        for line in raw.read_text().splitlines():
            stack, _, n = line.rpartition(' ')
            frames = stack.split(';')
            category = classify(frames)
            counts[category] += int(n)
            if category in CATEGORIES[2:5]:
                py = [f for f in frames if _PY_FRAME.match(f)]
                if py:
                    top[re.sub(r':\d+\)$', ')', py[-1])] += int(n)
    return {'tool': 'py-spy --native (100 Hz, the executor thread)', 'samples': dict(counts),
            'top_python_leaves': top.most_common(15)}   # of our Python's samples


def profile_cprofile() -> dict:
    import cProfile
    import pstats
    prof = cProfile.Profile()
    prof.enable()
    in_process('FCFS', 'events')
    prof.disable()
    stats = pstats.Stats(prof)
    counts: dict[str, float] = collections.Counter()
    for (path, _, func), (_, _, tottime, _, _) in stats.stats.items():
        if 'apds_ros2/ecs/world' in path or 'apds_ros2/track/' in path:
            counts[CATEGORIES[2]] += tottime
        elif 'apds_ros2/lockstep/' in path:
            counts[CATEGORIES[3]] += tottime
        elif 'apds_ros2/' in path:
            counts[CATEGORIES[4]] += tottime
        elif '/msg/_' in path:
            counts['rosidl message objects (ours and deserialisation)'] += tottime
        elif "'publish'" in func:
            counts[CATEGORIES[0]] += tottime
        elif 'rclpy/' in path:
            counts[CATEGORIES[6]] += tottime
        elif 'spin' in func:
            counts[CATEGORIES[7] + ' (with take and deserialise)'] += tottime
        else:
            counts['other'] += tottime
    return {'tool': 'cProfile (tottime, s; no native split)', 'samples': dict(counts),
            'top_python_leaves': []}


# --- the benchmark ---------------------------------------------------------------------------
def rate(sim: float, wall: float | None) -> float | None:
    return None if not wall else sim / wall


DEFAULT_CONFIGS = ('offline', 'events', 'multi-scripts-events', 'demo')
QUICK_LOADED = ('offline', 'events')
# Targets (issue 13): at least where the landed code was on an idle machine, and 100x in one
# process at load ~5.
TARGETS = {('events', 'idle'): 116.0, ('events', 'loaded'): 100.0,
           ('multi-scripts-events', 'idle'): 57.0, ('demo', 'idle'): 112.0}
IN_README = ('offline', 'events', 'multi-scripts-events', 'demo')


def configurations(repeats: int, slow: int) -> dict[str, tuple[str, int, Any]]:
    return {
        'offline': ('no ROS (run_offline): the ceiling', repeats, offline),
        'events': ('one process, EventsExecutor', repeats,
                   lambda a: isolated(a, 'events')),
        'single': ('one process, SingleThreadedExecutor', slow,
                   lambda a: isolated(a, 'single')),
        'multi-scripts-events': ('one process per node, console scripts, EventsExecutor',
                                 repeats, lambda a: multi(a, 'scripts', 'events', 120.0)),
        'multi-scripts-single': ('one process per node, console scripts, '
                                 'SingleThreadedExecutor', slow,
                                 lambda a: multi(a, 'scripts', 'single', 120.0)),
        'multi-timed-spin-events': ('one process per node, EventsExecutor, timed-spin launcher',
                                    repeats, lambda a: multi(a, 'timed-spin', 'events', 120.0)),
        'demo': ('./apds demo as a whole (both runs, the report)', repeats, None),
    }


def measure_phase(phase: str, configs: dict, keys: Sequence[str], algorithms: Sequence[str],
                  runs: list[dict]) -> None:
    """Every repetition of ``keys`` in this phase, appended to ``runs`` (raw, with loads)."""
    for key in keys:
        _, n, fn = configs[key]
        for i in range(n):
            for alg in ('FCFS+EDF',) if key == 'demo' else algorithms:
                started = load_now()
                try:
                    r = demo() if key == 'demo' else fn(alg)
                except (RuntimeError, TimeoutError) as exc:
                    print(f'  {phase} {key} {alg}: {type(exc).__name__}: '
                          f'{str(exc).splitlines()[0]}', flush=True)
                    continue
                runs.append(measured({'phase': phase, 'config': key, 'algorithm': alg,
                                      'repetition': i, **r}, started))
                print(f'  {phase:<6} {key:<24} {alg:<8} {i + 1}/{n}: end to end '
                      f'{r["wall"]:7.2f} s ({rate(r["sim_time"], r["wall"]):6.1f}x), stepping '
                      f'{fmt(r.get("stepping"), 2)} s '
                      f'({fmt(rate(r["sim_time"], r.get("stepping")))}x) '
                      f'[load {load_now():.1f}]', flush=True)


def summarise(phase: str, key: str, label: str, runs: list[dict], load_text: str,
              held: float) -> tuple[dict, list, dict]:
    """One configuration in one phase: its summary, its table row and its figure."""
    by_rep: dict[int, list[dict]] = collections.defaultdict(list)
    for r in runs:
        by_rep[r['repetition']].append(r)
    reps = [rs for _, rs in sorted(by_rep.items())]
    sim = sum(r['sim_time'] for r in reps[0])
    walls = spread([sum(r['wall'] for r in rs) for rs in reps])
    cpus = spread([sum(r['cpu'] for r in rs) for rs in reps])
    v = {'sim_time': sim, 'wall': walls, 'cpu': cpus, 'rate_best': sim / walls['best'],
         'rate_median': sim / walls['median'], 'sim_per_cpu_s_best': sim / cpus['best']}
    stepping = None
    if all(r.get('stepping') for rs in reps for r in rs):
        stepping = spread([sum(r['stepping'] for r in rs) for rs in reps])
        steps = sum(r['steps'] for r in reps[0])
        v.update(stepping=stepping, steps=steps, stepping_rate_best=sim / stepping['best'],
                 ms_per_step_best=stepping['best'] / steps * 1e3)
    row = [label, phase, load_text, f'{len(reps)}', f'{walls["best"]:.2f} / {walls["median"]:.2f}',
           f'{v["rate_best"]:.1f} / {v["rate_median"]:.1f}', f'{v["rate_best"] / COURSE:.1f}',
           '-' if stepping is None else f'{v["stepping_rate_best"]:.1f}',
           '-' if stepping is None else f'{v["ms_per_step_best"]:.3f}',
           f'{v["sim_per_cpu_s_best"]:.1f}']
    target = None if _SCENARIO else TARGETS.get((key, phase))    # Table 1's targets
    names = {r['algorithm'] for r in runs}
    algs = '+'.join(a for a in c.ALGORITHMS if a in names) or ', '.join(sorted(names))
    what = f'{Path(_SCENARIO[0]).name if _SCENARIO else "Table 1"} {algs}'
    name = (f'./apds demo as a whole ({what}), simulated span / wall (best)' if key == 'demo'
            else f'{what}, lockstep, {label}: end to end (best)')
    f = figure(f'{name}, {f"load held near {held:g}" if held else "no load added"}',
               v['rate_best'],
               'x real time', COMMAND, target=f'>= {target:g}x' if target else '',
               met=v['rate_best'] >= target if target else None, load=loads(runs),
               readme='performance' if key in IN_README and (phase == 'idle' or key != 'offline')
               else '',
               note=f'median {v["rate_median"]:.1f}x, {v["sim_per_cpu_s_best"]:.1f} sim s per '
                    f'CPU s' + ('' if stepping is None else
                                f', stepping {v["stepping_rate_best"]:.1f}x'))
    return v, row, f


def main(argv: list[str] | None = None) -> int:
    p = bench_args('speed', __doc__.split('\n\n')[0], argv)
    p.add_argument('--repeats', type=int, default=2)
    p.add_argument('--repeats-slow', type=int, default=1,
                   help='repeats of the SingleThreadedExecutor configurations (~2 min each)')
    p.add_argument('--loaded', type=float, default=LOADED,
                   help=f'then every configuration again with busy loops holding the 1-minute '
                        f'load near this (default {LOADED:g}; 0: idle only)')
    p.add_argument('--profile', action='store_true',
                   help='also sample one in-process run with py-spy (where the time goes)')
    p.add_argument('--scenario', default='', help=SUPPRESS)
    p.add_argument('--one', nargs=2, metavar=('EXECUTOR', 'ALGORITHM'), help=SUPPRESS)
    p.add_argument('--threads', action='store_true', help=SUPPRESS)
    p.add_argument('--never-idle', action='store_true',
                   help='in-process runs with every lockstep participant acking every step '
                        '(the protocol before idle members; to measure what that saves)')
    p.add_argument('--only', default='',
                   help=f'comma-separated configurations (default {",".join(DEFAULT_CONFIGS)}; '
                        'also single, multi-scripts-single, multi-timed-spin-events, profile)')
    args = p.parse_args(argv)
    if not (1 <= args.repeats <= 20 and 0 <= args.loaded <= 64):
        p.error('--repeats 1..20, --loaded 0..64')
    if args.scenario or args.quick:
        _SCENARIO.append(args.scenario or QUICK_SCENARIO)
    ensure_domain()
    if args.never_idle:
        _NEVER_IDLE.append(True)
        never_idle()
    if args.one:
        r = in_process(args.one[1], args.one[0], with_threads=args.threads)
        hand_back(r)
        return 0
    repeats = 1 if args.quick else args.repeats
    algorithms = (c.FCFS,) if args.quick else c.ALGORITHMS
    configs = configurations(repeats, 0 if args.quick else args.repeats_slow)
    only = [x.strip() for x in args.only.split(',') if x.strip()]
    unknown = [x for x in only if x not in configs and x != 'profile']
    if unknown:
        p.error(f'--only: unknown configuration(s) {", ".join(unknown)}')
    keys = [k for k in configs if k in (only or DEFAULT_CONFIGS)]
    phases = [('idle', 0.0, keys)]
    if args.loaded > 0:
        phases.append(('loaded', args.loaded,
                       [k for k in keys if k in QUICK_LOADED] if args.quick else keys))
    runs: list[dict] = []
    for phase, target, phase_keys in phases:
        if phase_keys:
            print(f'  {phase}: {", ".join(phase_keys)}'
                  + (f' (busy loops for a 1-minute load near {target:g})' if target else ''),
                  flush=True)
        with under_load(target if phase_keys else 0.0, settle_s=0.0 if args.quick else 150.0):
            measure_phase(phase, configs, phase_keys, algorithms, runs)
    planned = sum(configs[k][1] * (1 if k == 'demo' else len(algorithms))
                  for _, _, ks in phases for k in ks)
    require_samples('runs with steps (see the failures above)',
                    sum(bool(r.get('steps', r['sim_time'])) for r in runs), planned)

    figures, rows, summary = [], [], {}
    for phase, held, phase_keys in phases:
        for key in phase_keys:
            mine = [r for r in runs if r['phase'] == phase and r['config'] == key]
            ls = loads(mine)
            v, row, f = summarise(phase, key, configs[key][0], mine,
                                  f'{min(ls):.1f}-{max(ls):.1f}', held)
            summary[f'{phase} {key}'] = v
            rows.append(row)
            figures.append(f)

    profile = None
    if args.profile or 'profile' in only:
        py_spy = shutil.which('py-spy')
        profile = profile_py_spy(py_spy) if py_spy else profile_cprofile()
        threads = isolated('FCFS', 'events', with_threads=True)
        profile['thread_cpu_s'] = threads['thread_cpu']
        profile['unprofiled_run'] = {k: threads[k] for k in ('wall', 'stepping', 'steps')}
        profile['messages'] = threads.get('messages')
    what = 'Table 1 (FCFS + EDF)' if not _SCENARIO else f'{_SCENARIO[0]} (FCFS)'
    md = [f'## Speed: {what} in lockstep mode, idle and under load\n',
          f'Runs per configuration in the fourth column: best / median; `{COMMAND}`.\n',
          markdown_table(('bring-up', 'phase', '1-min load', 'runs', 'end to end s',
                          'x real time', 'x course 2x', 'stepping x real time',
                          'ms per step (best)', 'sim s per CPU s'), rows)]
    if profile is not None:
        md.append(profile_table(profile))
    md.append(figures_table(figures))
    write_result(args.out, 'speed', {'figures': figures, 'summary': summary, 'runs': runs,
                                     'scenario': ''.join(_SCENARIO) or 'Table 1',
                                     'loaded_target': args.loaded, 'profile': profile},
                 '\n'.join(md))
    return 0


def profile_table(profile: dict) -> str:
    samples = profile['samples']
    stepping = {k: v for k, v in samples.items() if not k.startswith('start-up')}
    total = sum(stepping.values()) or 1
    run = profile['unprofiled_run']
    per_step_us = run['stepping'] / run['steps'] * 1e6
    rows = [[k, f'{v / total * 100:.1f} %', f'{v / total * per_step_us:.0f}']
            for k, v in sorted(stepping.items(), key=lambda kv: -kv[1])]
    startup = sum(v for k, v in samples.items() if k.startswith('start-up'))
    rows.append(['(start-up and shut-down: not in the shares above)', f'{startup} samples', ''])
    threads = profile['thread_cpu_s']
    t_rows = [[k, f'{v:.2f}', f'{v / run["steps"] * 1e6:.0f}']
              for k, v in sorted(threads.items(), key=lambda kv: -kv[1])]
    top = profile.get('top_python_leaves') or []
    msgs = profile.get('messages')
    traffic = ('' if not msgs else
               f'\nDDS messages per step: {msgs["published_per_step"]:.1f} published, '
               f'{msgs["delivered_per_step"]:.1f} delivered (x subscribers), so '
               f'{per_step_us / msgs["delivered_per_step"]:.0f} us of the executor thread per '
               'delivered message.\n')
    return (f'\n### Where the time goes, one process, EventsExecutor, Table 1 FCFS\n\n'
            f'{profile["tool"]}: shares of the executor thread\'s busy samples while stepping; '
            f'us per step from an unprofiled run ({per_step_us:.0f} us per step).\n\n'
            + markdown_table(('where', 'share', 'us per step'), rows)
            + '\nCPU per thread kind over an unprofiled run (s, and us per step):\n\n'
            + markdown_table(('threads', 'CPU s', 'us per step'), t_rows) + traffic
            + ('\nOur Python: the innermost frames of its busiest samples:\n\n'
               + markdown_table(('frame', 'samples'), top[:10]) if top else ''))


if __name__ == '__main__':
    sys.exit(main(sys.argv[1:]))
