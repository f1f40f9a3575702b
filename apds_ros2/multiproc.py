"""Bring the system up one node per process: the six console scripts of setup.py (ecs_sim,
agv_node, ss_fcfs_node, ss_edf_node, ds_node, lifecycle_manager), each started as

    <script> --ros-args --params-file config/apds.yaml --params-file config/ecs_sim.yaml
             -p lockstep:=true ...            (the APDS nodes)
             -p mode:=lockstep -p scenario_file:=... -p algorithm:=... -p results_file:=...
                                              (the simulator)

exactly the processes ``ros2 launch apds_ros2 apds.launch.py`` starts on a full ROS install
(these machines have no ``launch`` package). ``run_processes`` waits for the simulator's
results file, stops every process (SIGINT, then SIGKILL after ``term_timeout``), and returns
the results with, per process, its exit, peak RSS and CPU time (``os.wait4``), and, from the
simulator's log, when stepping started and ended. In lockstep mode the results file is the
same, byte for byte, as an in-process run's (test/test_multiproc.py).

``launcher='timed-spin'`` runs the same mains with ``timed_spin_run_node``: the spin that
node_support.run_node has had since its ``EventsExecutor.spin()`` (which fires no timer on
rclpy 7.1.6) hung every console script (docs/performance.md); kept to compare with. A
lifecycle manager whose bring-up fails on an unanswered service call (it does not retry) is
restarted, up to ``manager_restarts`` times, before step 0. ``domain_id`` puts the processes
in a domain of their own, away from nodes an in-process run of the caller left behind.

    python -m apds_ros2.multiproc --algorithm EDF --launcher timed-spin --results out/m.json
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import signal
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

from apds_ros2 import constants as c
from apds_ros2.node_support import EXECUTOR_ENV

PACKAGE = 'apds_ros2'
# (node name, console script, module whose main() the script runs), in start order: the
# simulator first, so that it is there when the nodes join.
NODES: tuple[tuple[str, str, str], ...] = (
    (c.SIM_NODE, 'ecs_sim', 'apds_ros2.ecs.node'),
    (c.AGV_NODE, 'agv_node', 'apds_ros2.agv.node'),
    (c.SS_FCFS_NODE, 'ss_fcfs_node', 'apds_ros2.scheduler.fcfs_node'),
    (c.SS_EDF_NODE, 'ss_edf_node', 'apds_ros2.scheduler.edf_node'),
    (c.DS_NODE, 'ds_node', 'apds_ros2.delivery.node'),
    (c.MANAGER_NODE, 'lifecycle_manager', 'apds_ros2.manager.node'),
)
LOG_FORMAT = '[{severity}] [{time}] [{name}]: {message}'   # rcutils' default, made explicit
_LOG_LINE = re.compile(r'^\[(\w+)\] \[(\d+(?:\.\d+)?)\] \[([^\]]+)\]: (.*)$')
POLL_S = 0.01
LAUNCHERS = ('scripts', 'timed-spin')


@dataclass
class ProcessOptions:
    """How to run the system one node per process (fields as ``bringup.RunOptions``)."""

    mode: str = 'lockstep'
    scenario: str = ''                 # '' = Table 1
    algorithm: str = ''                # '' = the scenario's
    real_time_factor: float = 2.0
    results_file: str = ''             # '' = a temporary file, removed after reading
    params_files: list[str] = field(default_factory=list)
    executor: str = 'events'           # APDS_EXECUTOR of every process: 'events' or 'single'
    timeout: float = 600.0             # wall s from the first spawn to the results file
    term_timeout: float = 10.0         # wall s between SIGINT and SIGKILL
    start_timeout: float | None = None  # wall s to reach step 0 (the simulator's log says)
    manager_restarts: int = 3          # restarts of the lifecycle manager whose bring-up failed
    domain_id: int | None = None       # ROS_DOMAIN_ID of the processes (None: inherited)
    log_dir: str = ''                  # each process's output as <node>.log; '' = temporary
    agv_overrides: dict[str, Any] = field(default_factory=dict)
    sim_overrides: dict[str, Any] = field(default_factory=dict)
    extra_ros_args: list[str] = field(default_factory=list)   # e.g. a remapped domain
    # 'scripts': the installed console scripts, as shipped. 'timed-spin': the same mains
    # through this interpreter with ``timed_spin_run_node`` below as their run_node (what
    # node_support.run_node now does; before, its EventsExecutor.spin() hung them all).
    launcher: str = 'scripts'

    def __post_init__(self) -> None:
        if self.mode not in ('lockstep', 'realtime'):
            raise ValueError("mode must be 'lockstep' or 'realtime'")
        if self.algorithm and self.algorithm not in c.ALGORITHMS:
            raise ValueError(f'algorithm must be one of {c.ALGORITHMS}')
        if self.executor not in ('events', 'single'):
            raise ValueError("executor must be 'events' or 'single'")
        if self.launcher not in LAUNCHERS:
            raise ValueError(f'launcher must be one of {LAUNCHERS}')


@dataclass
class ProcessRecord:
    """One node's process: how it ended and what it used (from ``os.wait4``)."""

    node: str
    argv: list[str]
    log: Path
    pid: int = 0
    returncode: int | None = None
    ended_by: str = ''                 # 'exit' (before being asked), 'sigint' or 'sigkill'
    maxrss_kib: int = 0                # peak resident set size
    user_s: float = 0.0
    system_s: float = 0.0

    @property
    def cpu_s(self) -> float:
        return self.user_s + self.system_s


@dataclass
class MultiprocRun:
    """A finished run: the simulator's results and the processes' records."""

    results: dict[str, Any]
    results_text: str                  # the results file as written (byte-identical check)
    wall: float                        # s from the first spawn to the results file
    processes: list[ProcessRecord]
    first_step: float | None = None    # s from the first spawn to the simulator's step 0
    stepping: float | None = None      # s from step 0 to the end of the run (simulator's log)
    manager_restarts: int = 0          # lifecycle manager restarts after a failed bring-up

    def record(self, node: str) -> ProcessRecord:
        return next(p for p in self.processes if p.node == node)


class MultiprocError(RuntimeError):
    """A process died or the run did not finish; the message has the logs' tails."""


def config_dir() -> Path:
    from apds_ros2.bringup import config_dir as bringup_config_dir
    return bringup_config_dir()


def _param(name: str, value: Any) -> list[str]:
    if isinstance(value, bool):
        text = 'true' if value else 'false'
    elif isinstance(value, float):
        text = repr(value)               # always with a '.' or an exponent: a double
    elif isinstance(value, (list, tuple)):
        text = '[' + ', '.join(str(v) for v in value) + ']'
    else:
        text = str(value)
    return ['-p', f'{name}:={text}']


def executable(script: str, module: str) -> list[str]:
    """The console script from the install space (AMENT_PREFIX_PATH, then ./install), or the
    module's main() through this interpreter when nothing is installed."""
    prefixes = [p for p in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep) if p]
    prefixes.append(str(Path(__file__).resolve().parent.parent / 'install' / PACKAGE))
    for prefix in prefixes:
        path = Path(prefix) / 'lib' / PACKAGE / script
        if path.is_file() and os.access(path, os.X_OK):
            return [str(path)]
    return [sys.executable, '-c', f'import sys; from {module} import main; main(sys.argv)']


def timed_spin_run_node(factory: Callable[[], Any], args: Sequence[str] | None = None,
                        period: float = 1.0) -> None:
    """``node_support.run_node`` with its ``executor.spin()`` replaced by
    ``spin_until_future_complete`` on a future that never completes, ``period`` s at a time,
    until the context shuts down (Ctrl-C / SIGINT): timers fire, SIGINT ends it."""
    import rclpy
    from rclpy.executors import ExternalShutdownException
    from rclpy.task import Future

    from apds_ros2.node_support import make_executor
    rclpy.init(args=args)
    node = None
    try:
        node = factory()
        executor = make_executor()
        executor.add_node(node)
        never = Future()
        while rclpy.ok():
            executor.spin_until_future_complete(never, timeout_sec=period)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()


def run_module_main(module: str) -> None:
    """The 'timed-spin' launcher: ``module.main()`` with ``timed_spin_run_node``."""
    import importlib
    mod = importlib.import_module(module)
    mod.run_node = timed_spin_run_node
    mod.main(sys.argv)


def commands(options: ProcessOptions, results_file: str) -> list[tuple[str, list[str]]]:
    """Each node's command line, in start order."""
    files = options.params_files or [str(config_dir() / 'apds.yaml'),
                                     str(config_dir() / 'ecs_sim.yaml')]
    base = ['--ros-args']
    for f in files:
        if Path(f).is_file():
            base += ['--params-file', f]
    lockstep = options.mode == 'lockstep'
    out = []
    for node, script, module in NODES:
        args = list(base)
        if node == c.SIM_NODE:
            sim = {'mode': options.mode, 'real_time_factor': float(options.real_time_factor),
                   'scenario_file': options.scenario, 'algorithm': options.algorithm,
                   'results_file': results_file, **options.sim_overrides}
            for k, v in sim.items():
                if v != '':            # '' is every string parameter's default
                    args += _param(k, v)
        else:
            args += _param('lockstep', lockstep)
            if node == c.AGV_NODE:
                for k, v in options.agv_overrides.items():
                    args += _param(k, v)
            if node == c.MANAGER_NODE and options.algorithm:
                args += _param('algorithm', options.algorithm)
        if options.launcher == 'timed-spin':
            exe = [sys.executable, '-c',
                   f'from apds_ros2.multiproc import run_module_main; run_module_main({module!r})']
        else:
            exe = executable(script, module)
        out.append((node, [*exe, *args, *options.extra_ros_args]))
    return out


def _read_results(path: Path) -> str | None:
    """The results file once it is complete (results_json ends it with a newline)."""
    try:
        text = path.read_text()
    except OSError:
        return None
    if not text.endswith('\n'):
        return None
    try:
        json.loads(text)
    except ValueError:
        return None
    return text


def _reap(record: ProcessRecord, block: bool) -> bool:
    """wait4 the process; True once it is reaped (its record filled in)."""
    if record.returncode is not None:
        return True
    try:
        pid, status, usage = os.wait4(record.pid, 0 if block else os.WNOHANG)
    except ChildProcessError:
        record.returncode = -1
        return True
    if pid == 0:
        return False
    record.returncode = os.waitstatus_to_exitcode(status)
    record.maxrss_kib = int(usage.ru_maxrss)
    record.user_s, record.system_s = usage.ru_utime, usage.ru_stime
    return True


def _tail(path: Path, lines: int = 15) -> str:
    try:
        text = path.read_text(errors='replace').splitlines()
    except OSError:
        return '(no log)'
    return '\n'.join(text[-lines:])


def log_times(path: Path, node: str = c.SIM_NODE) -> dict[str, float]:
    """Wall times (time.time()) of the simulator's milestones, from its log: 'start' (step 0,
    lockstep; the node's first line in realtime) and 'complete' (the run's end)."""
    out: dict[str, float] = {}
    try:
        lines = path.read_text(errors='replace').splitlines()
    except OSError:
        return out
    for line in lines:
        m = _LOG_LINE.match(line)
        if m is None or m.group(3) != node:
            continue
        t, message = float(m.group(2)), m.group(4)
        realtime_start = 'start' not in out and message.startswith('realtime run of')
        if message.startswith('lockstep: starting') or realtime_start:
            out['start'] = t
        elif message.startswith('run complete at'):
            out['complete'] = t
    return out


def bring_up_failed(path: Path) -> bool:
    """The lifecycle manager logged an error since its last (re)start: its bring-up stopped."""
    try:
        text = path.read_text(errors='replace')
    except OSError:
        return False
    text = text.rsplit('--- multiproc:', 1)[-1]
    return any(line.startswith('[ERROR]') for line in text.splitlines())


def stop(records: Sequence[ProcessRecord], term_timeout: float) -> None:
    """SIGINT every live process, SIGKILL those still there after ``term_timeout``; reap all."""
    live = [r for r in records if r.pid and not _reap(r, block=False)]
    for r in live:
        try:
            os.kill(r.pid, signal.SIGINT)
            r.ended_by = 'sigint'
        except ProcessLookupError:
            pass
    deadline = time.monotonic() + term_timeout
    while time.monotonic() < deadline and not all(_reap(r, block=False) for r in live):
        time.sleep(POLL_S)
    for r in live:
        if r.returncode is None:
            try:
                os.kill(r.pid, signal.SIGKILL)
                r.ended_by = 'sigkill'
            except ProcessLookupError:
                pass
            _reap(r, block=True)


def run_processes(options: ProcessOptions | None = None) -> MultiprocRun:
    """One run, one process per node; see the module docstring. Raises ``MultiprocError``
    if a process exits before the results are written, ``TimeoutError`` after
    ``options.timeout`` wall seconds; every process is stopped either way."""
    import subprocess

    o = options or ProcessOptions()
    tmp = tempfile.mkdtemp(prefix='apds-multiproc-')
    try:
        log_dir = Path(o.log_dir) if o.log_dir else Path(tmp)
        log_dir.mkdir(parents=True, exist_ok=True)
        results = Path(o.results_file) if o.results_file else Path(tmp) / 'results.json'
        results = results.resolve()
        results.unlink(missing_ok=True)
        env = dict(os.environ)
        env[EXECUTOR_ENV] = o.executor
        env['RCUTILS_CONSOLE_OUTPUT_FORMAT'] = LOG_FORMAT
        env['PYTHONUNBUFFERED'] = '1'
        if o.domain_id is not None:
            env['ROS_DOMAIN_ID'] = str(o.domain_id)
        records: list[ProcessRecord] = []
        logs: list[IO[bytes]] = []
        restarts = 0

        def spawn(record: ProcessRecord) -> None:
            log = open(record.log, 'ab')         # noqa: SIM115 - closed in finally
            logs.append(log)
            proc = subprocess.Popen(record.argv, stdin=subprocess.DEVNULL, stdout=log,
                                    stderr=subprocess.STDOUT, env=env)
            proc.returncode = 0                  # reaped by os.wait4 here, never by Popen
            record.pid = proc.pid

        started_wall, started = time.time(), time.monotonic()
        try:
            for node, argv in commands(o, str(results)):
                record = ProcessRecord(node=node, argv=argv, log=log_dir / f'{node}.log')
                record.log.write_bytes(b'')
                spawn(record)
                records.append(record)
            manager = next(r for r in records if r.node == c.MANAGER_NODE)
            sim_log = log_dir / f'{c.SIM_NODE}.log'
            text = None
            stepping_seen = False
            next_check = 0.0
            while text is None:
                text = _read_results(results)
                if text is not None:
                    break
                for r in records:
                    if _reap(r, block=False):
                        r.ended_by = 'exit'
                        raise MultiprocError(
                            f'{r.node} exited with {r.returncode} before the run ended; its '
                            f'log ({r.log}):\n{_tail(r.log)}')
                waited = time.monotonic() - started
                if waited > o.timeout:
                    raise TimeoutError(f'no results within {o.timeout:.0f} s; the simulator\'s '
                                       f'log:\n{_tail(sim_log)}')
                if not stepping_seen and waited >= next_check:
                    next_check = waited + 0.25
                    stepping_seen = 'start' in log_times(sim_log)
                    if (not stepping_seen and restarts < o.manager_restarts
                            and bring_up_failed(manager.log)):
                        # The first service call to a node whose process has just started
                        # can go unanswered (its reply writer not yet matched), and the
                        # manager gives up on the whole bring-up: start it again.
                        restarts += 1
                        stop([manager], o.term_timeout)
                        with open(manager.log, 'ab') as log:
                            log.write(f'--- multiproc: bring-up failed, manager restart '
                                      f'{restarts} ---\n'.encode())
                        manager.returncode, manager.ended_by = None, ''
                        spawn(manager)
                    if (o.start_timeout is not None and not stepping_seen
                            and waited > o.start_timeout):
                        raise TimeoutError(f'no step 0 within {o.start_timeout:.0f} s; the '
                                           f'simulator\'s log:\n{_tail(sim_log)}')
                time.sleep(POLL_S)
            wall = time.monotonic() - started
        finally:
            stop(records, o.term_timeout)
            for log in logs:
                log.close()
        marks = log_times(log_dir / f'{c.SIM_NODE}.log')
        first = marks['start'] - started_wall if 'start' in marks else None
        stepping = (marks['complete'] - marks['start']
                    if {'start', 'complete'} <= set(marks) else None)
        return MultiprocRun(results=json.loads(text), results_text=text, wall=wall,
                            processes=records, first_step=first, stepping=stepping,
                            manager_restarts=restarts)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def main(argv: Sequence[str] | None = None, prog: str = 'python -m apds_ros2.multiproc') -> int:
    p = argparse.ArgumentParser(prog=prog, description=__doc__.split('\n\n')[0])
    p.add_argument('--mode', choices=('lockstep', 'realtime'), default='lockstep')
    p.add_argument('--rtf', type=float, default=c.COURSE_REAL_TIME_FACTOR)
    p.add_argument('--scenario', default='', help='scenario YAML (default: Table 1)')
    p.add_argument('--algorithm', choices=c.ALGORITHMS, default='')
    p.add_argument('--results', default='', help='keep the results file here')
    p.add_argument('--executor', choices=('events', 'single'), default='events')
    p.add_argument('--launcher', choices=LAUNCHERS, default='scripts')
    p.add_argument('--log-dir', default='', help="keep each process's log here")
    p.add_argument('--timeout', type=float, default=1800.0)
    p.add_argument('--start-timeout', type=float, default=120.0,
                   help='give up when step 0 has not come after this many wall s (default 120)')
    args = p.parse_args(argv)
    run = run_processes(ProcessOptions(
        mode=args.mode, real_time_factor=args.rtf, scenario=args.scenario,
        algorithm=args.algorithm, results_file=args.results, executor=args.executor,
        log_dir=args.log_dir, timeout=args.timeout, launcher=args.launcher,
        start_timeout=args.start_timeout))
    r = run.results
    print(json.dumps({k: r.get(k) for k in ('requested', 'delivered', 'max_lateness',
                                            'makespan', 'complete', 'time')}))
    print(f'wall {run.wall:.2f} s (step 0 after {run.first_step} s, stepping {run.stepping} s)')
    for rec in run.processes:
        print(f'  {rec.node:<24} pid {rec.pid:<7} {rec.ended_by:<7} rc {rec.returncode!s:<4} '
              f'peak RSS {rec.maxrss_kib / 1024:6.1f} MiB  CPU {rec.cpu_s:6.2f} s')
    return 0 if r.get('complete') else 1


if __name__ == '__main__':
    sys.exit(main())
