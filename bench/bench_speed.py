"""How fast the system does its job: Table 1 (FCFS and EDF) in lockstep mode with the full
ROS 2 graph, as a multiple of real time (simulated seconds / wall seconds) and of the course
simulator's 2x, brought up four ways, against the same composition without ROS:

* offline     run_offline (apds_ros2/system/offline.py): the same machines and world, no ROS; the
              ceiling, byte-identical results.
* events      one process, every node on rclpy.experimental.EventsExecutor (./apds run's
              default), as bringup.run_once does it.
* single      one process, SingleThreadedExecutor.
* multi       one process per node (apds_ros2/system/multiproc.py): the console scripts as shipped
              (APDS_EXECUTOR events = node_support's default, then single), and the same
              mains through multiproc's 'timed-spin' launcher (the spin node_support.run_node
              now has; it hung on EventsExecutor.spin() before, docs/performance.md).
* demo        the whole ``./apds demo`` (both runs, the report and its plots) through a
              subprocess, against the simulated span of its two runs.

Per run: *end to end* is the wall time from bring-up to the results (rclpy.init, node
creation, discovery, lifecycle bring-up, every step; for multi: from the first spawn to the
results file); *stepping* is from the simulator's step 0 to its last step (in process: timed
at the simulator's step; multi: the simulator's log stamps). Each configuration is repeated
(--repeats, default 3; the slow SingleThreadedExecutor ones once per algorithm unless
--repeats-slow) and the best and the median are reported. Targets: >= 100x real time in one
process, >= 30x with one process per node, >= 100x for the demo, all end to end.

--profile (default on, off with --quick) samples one in-process EventsExecutor FCFS run with
py-spy --native (a separate process) and sorts every sample of the executor's thread into
where the time goes per step (DDS publish, take and deserialisation, our Python, rclpy's,
the executor's C++); the per-thread CPU times of an unprofiled run show what the DDS threads
add. Without py-spy installed it falls back to cProfile (no native split).

    python bench/bench_speed.py [--repeats 3] [--repeats-slow 1] [--no-profile] [--quick]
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
from pathlib import Path

from apds_ros2 import constants as c
from apds_ros2.tools.bench import (
    ROOT,
    bench_args,
    ensure_domain,
    figure,
    figures_table,
    fmt,
    markdown_table,
    spread,
    write_result,
)

COMMAND = './apds bench speed'
TARGET_IN_PROCESS = 100.0
TARGET_MULTI = 30.0
TARGET_DEMO = 100.0
COURSE = c.COURSE_REAL_TIME_FACTOR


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
    options = RunOptions(algorithm=algorithm, executor=executor, timeout=3600.0)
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
    proc = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True)
    for line in reversed(proc.stdout.splitlines()):
        if line.startswith(RESULT):
            return json.loads(line[len(RESULT):])
    raise RuntimeError(f'in-process run exited {proc.returncode}: {proc.stderr[-1500:]}')


RESULT = 'BENCH_RESULT '
_NEVER_IDLE: list[bool] = []     # --never-idle given


def offline(algorithm: str) -> dict:
    from apds_ros2.system.offline import OfflineOptions, run_offline
    cpu0 = cpu_seconds()
    t0 = time.perf_counter()
    r = run_offline(OfflineOptions(algorithm=algorithm))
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
    out = Path(tempfile.mkdtemp(prefix='apds-bench-demo-'))
    try:
        cpu0 = cpu_seconds(resource.RUSAGE_CHILDREN)
        t0 = time.perf_counter()
        proc = subprocess.run([str(ROOT / 'apds'), 'demo', '--out', str(out)], cwd=ROOT,
                              capture_output=True, text=True)
        wall = time.perf_counter() - t0
        cpu = cpu_seconds(resource.RUSAGE_CHILDREN) - cpu0
        if proc.returncode != 0:
            raise RuntimeError(f'./apds demo exited {proc.returncode}: {proc.stdout[-1500:]}'
                               f'{proc.stderr[-1500:]}')
        sims = {alg: json.loads((out / f'sim-{alg}.json').read_text())
                for alg in c.ALGORITHMS if (out / f'sim-{alg}.json').is_file()}
        runs = {alg: float(m) for alg, m in re.findall(
            r'\[(\w+)\] \d+/\d+ delivered, sim [\d.]+ s in ([\d.]+) s wall', proc.stdout)}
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


def main(argv: list[str] | None = None) -> int:
    p = bench_args('speed', __doc__.split('\n\n')[0], argv)
    p.add_argument('--repeats', type=int, default=3)
    p.add_argument('--repeats-slow', type=int, default=1,
                   help='repeats of the SingleThreadedExecutor configurations (~2.5 min each)')
    p.add_argument('--no-profile', action='store_true')
    p.add_argument('--one', nargs=2, metavar=('EXECUTOR', 'ALGORITHM'), help=SUPPRESS)
    p.add_argument('--threads', action='store_true', help=SUPPRESS)
    p.add_argument('--never-idle', action='store_true',
                   help='in-process runs with every lockstep participant acking every step '
                        '(the protocol before idle members; to measure what that saves)')
    p.add_argument('--only', default='',
                   help='comma-separated configurations to run (offline, events, single, '
                        'multi-scripts-events, multi-scripts-single, multi-timed-spin-events, '
                        'demo)')
    args = p.parse_args(argv)
    ensure_domain()
    if args.never_idle:
        _NEVER_IDLE.append(True)
        never_idle()
    if args.one:
        r = in_process(args.one[1], args.one[0], with_threads=args.threads)
        print(RESULT + json.dumps(r), flush=True)
        return 0
    repeats = 1 if args.quick else args.repeats
    slow = 0 if args.quick else args.repeats_slow
    algorithms = (c.FCFS,) if args.quick else c.ALGORITHMS
    configs = {
        'offline': ('no ROS (run_offline): the ceiling', repeats, offline),
        'events': ('one process, EventsExecutor', repeats,
                   lambda a: isolated(a, 'events')),
        'single': ('one process, SingleThreadedExecutor', slow,
                   lambda a: isolated(a, 'single')),
        'multi-scripts-events': ('process per node, console scripts, EventsExecutor (default)',
                                 repeats, lambda a: multi(a, 'scripts', 'events', 120.0)),
        'multi-scripts-single': ('process per node, console scripts, SingleThreadedExecutor',
                                 slow, lambda a: multi(a, 'scripts', 'single', 120.0)),
        'multi-timed-spin-events': ('process per node, EventsExecutor, run_node spin fixed',
                                    repeats, lambda a: multi(a, 'timed-spin', 'events', 120.0)),
    }
    only = {x.strip() for x in args.only.split(',') if x.strip()}
    results: dict[str, dict] = {}
    for key, (label, n, fn) in configs.items():
        if (only and key not in only) or n == 0:
            continue
        per_alg = {}
        for alg in algorithms:
            runs, failure = [], None
            for i in range(n):
                try:
                    r = fn(alg)
                except (RuntimeError, TimeoutError) as exc:
                    failure = f'{type(exc).__name__}: {str(exc).splitlines()[0]}'
                    failure = failure.split('; the simulator')[0]
                    if key == 'multi-scripts-events':
                        failure += (' (if run_node calls EventsExecutor.spin(), which fires no '
                                    'timer on rclpy 7.1: docs/performance.md)')
                    print(f'  {key} {alg}: {failure}', flush=True)
                    break
                runs.append(r)
                print(f'  {key:<24} {alg:<4} run {i + 1}/{n}: end to end {r["wall"]:7.2f} s '
                      f'({rate(r["sim_time"], r["wall"]):6.1f}x), stepping '
                      f'{fmt(r["stepping"], 2)} s ({fmt(rate(r["sim_time"], r["stepping"]))}x)'
                      f' [load {os.getloadavg()[0]:.1f}]', flush=True)
            per_alg[alg] = {'runs': runs, 'failure': failure}
        results[key] = {'label': label, 'algorithms': per_alg}

    demo_runs = []
    if not only or 'demo' in only:
        for i in range(repeats):
            try:
                d = demo()
            except RuntimeError as exc:
                print(f'  demo: {exc}', flush=True)
                break
            demo_runs.append(d)
            print(f'  demo run {i + 1}/{repeats}: {d["wall"]:.1f} s wall for {d["sim_time"]:.1f} '
                  f'sim s ({d["sim_time"] / d["wall"]:.1f}x) [load {os.getloadavg()[0]:.1f}]',
                  flush=True)

    # Summaries: per configuration, the rate over both algorithms (sum of sim time / sum of
    # wall, best and median over the repeats), stepping likewise, and ms per step.
    figures, rows, summary = [], [], {}
    ceiling = None
    for key, entry in results.items():
        algs = entry['algorithms']
        if any(a['failure'] or not a['runs'] for a in algs.values()):
            why = next((a['failure'] for a in algs.values() if a['failure']), 'no runs')
            rows.append([entry['label'], '-', '-', '-', '-', '-', '-', '-', why])
            summary[key] = {'failure': why}
            continue
        n = min(len(a['runs']) for a in algs.values())
        sim = sum(a['runs'][0]['sim_time'] for a in algs.values())
        steps = sum(a['runs'][0]['steps'] for a in algs.values())
        walls = [sum(a['runs'][i]['wall'] for a in algs.values()) for i in range(n)]
        stepping = [sum(a['runs'][i]['stepping'] for a in algs.values()) for i in range(n)]
        cpus = [sum(a['runs'][i]['cpu'] for a in algs.values()) for i in range(n)]
        w, s, cpu = spread(walls), spread(stepping), spread(cpus)
        summary[key] = {'sim_time': sim, 'steps': steps, 'wall': w, 'stepping': s, 'cpu': cpu,
                        'sim_per_cpu_s_best': sim / cpu['best'],
                        'rate_best': sim / w['best'], 'rate_median': sim / w['median'],
                        'stepping_rate_best': sim / s['best'],
                        'stepping_rate_median': sim / s['median'],
                        'ms_per_step_best': s['best'] / steps * 1e3}
        if key == 'offline':
            ceiling = summary[key]
        v = summary[key]
        rows.append([entry['label'], f'{n}', f'{w["best"]:.2f} / {w["median"]:.2f}',
                     f'{v["rate_best"]:.1f} / {v["rate_median"]:.1f}',
                     f'{v["rate_best"] / COURSE:.1f}',
                     f'{v["stepping_rate_best"]:.1f} / {v["stepping_rate_median"]:.1f}',
                     f'{v["ms_per_step_best"]:.3f}', f'{v["sim_per_cpu_s_best"]:.1f}',
                     '-' if ceiling is None or key == 'offline' else
                     f'{ceiling["stepping_rate_best"] / v["stepping_rate_best"]:.1f}x slower'])
        target = {'events': TARGET_IN_PROCESS, 'single': TARGET_IN_PROCESS,
                  'multi-scripts-events': TARGET_MULTI, 'multi-scripts-single': TARGET_MULTI,
                  'multi-timed-spin-events': TARGET_MULTI}.get(key)
        figures.append(figure(f'Table 1 FCFS+EDF, {entry["label"]}: end to end (best)',
                              v['rate_best'], 'x real time', COMMAND,
                              target=f'>= {target:g}x' if target else '',
                              met=(v['rate_best'] >= target) if target else None,
                              note=f'median {v["rate_median"]:.1f}x; stepping only '
                                   f'{v["stepping_rate_best"]:.1f}x'))
    for key in ('multi-scripts-events',):
        if key in summary and 'failure' in summary[key]:
            figures.append(figure(f'Table 1, {results[key]["label"]}', None, '', COMMAND,
                                  target=f'>= {TARGET_MULTI:g}x', met=False,
                                  note=summary[key]['failure']))
    if demo_runs:
        dw = spread([d['wall'] for d in demo_runs])
        sim = demo_runs[0]['sim_time']
        summary['demo'] = {'sim_time': sim, 'wall': dw, 'rate_best': sim / dw['best'],
                           'rate_median': sim / dw['median'],
                           'run_walls': [d['run_walls'] for d in demo_runs]}
        rows.append(['./apds demo (both runs + report, subprocess)', f'{len(demo_runs)}',
                     f'{dw["best"]:.2f} / {dw["median"]:.2f}',
                     f'{sim / dw["best"]:.1f} / {sim / dw["median"]:.1f}',
                     f'{sim / dw["best"] / COURSE:.1f}', '-', '-',
                     f'{sim / min(d["cpu"] for d in demo_runs):.1f}', '-'])
        figures.append(figure('./apds demo: simulated span / wall (best)', sim / dw['best'],
                              'x real time', COMMAND, target=f'>= {TARGET_DEMO:g}x',
                              met=sim / dw['best'] >= TARGET_DEMO,
                              note=f'{sim:.1f} sim s; median {sim / dw["median"]:.1f}x'))

    profile = None
    if not args.quick and not args.no_profile and (not only or 'profile' in only):
        py_spy = shutil.which('py-spy')
        profile = profile_py_spy(py_spy) if py_spy else profile_cprofile()
        threads = isolated('FCFS', 'events', with_threads=True)
        profile['thread_cpu_s'] = threads['thread_cpu']
        profile['unprofiled_run'] = {k: threads[k] for k in ('wall', 'stepping', 'steps')}
        profile['messages'] = threads.get('messages')
    md = ['## Speed: Table 1 (FCFS + EDF) in lockstep mode\n',
          f'Repeats per configuration in the second column: best / median. `{COMMAND}`.\n',
          markdown_table(('bring-up', 'runs', 'end to end s', 'x real time', 'x course 2x',
                          'stepping x real time', 'ms per step (best)', 'sim s per CPU s',
                          'vs no ROS (stepping)'),
                         rows)]
    if profile is not None:
        md.append(profile_table(profile))
    md.append(figures_table(figures))
    write_result(args.out, 'speed', {'command': COMMAND, 'figures': figures, 'summary': summary,
                                     'configurations': results, 'demo': demo_runs,
                                     'profile': profile}, '\n'.join(md))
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
