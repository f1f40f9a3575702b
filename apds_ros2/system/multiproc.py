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
same, byte for byte, as an in-process run's (test/system/test_multiproc.py).

``launcher='timed-spin'`` runs the same mains with ``timed_spin_run_node``: the spin that
node_support.run_node has had since its ``EventsExecutor.spin()`` (which fires no timer on
rclpy 7.1.6) hung every console script (docs/performance.md); kept to compare with. A
lifecycle manager whose bring-up fails on an unanswered service call (it does not retry) is
restarted, up to ``manager_restarts`` times, before step 0. ``domain_id`` puts the processes
in a domain of their own, away from nodes an in-process run of the caller left behind.

``respawn`` is launch's ``respawn=True`` for the four managed APDS nodes (agv, ss_fcfs,
ss_edf, ds): a process of theirs that ends mid-run is started again, ``respawn_delay`` s later
and at most ``respawn_limit`` times per node, with the join_settle of an in-process respawn
(``bringup.RESPAWN_JOIN_SETTLE_S``) so it joins the lockstep barrier with its inputs settled;
the lifecycle manager is run with ``respawn:=external`` and, once its heartbeat finds the
node lost, waits for the fresh one, configures it, loads its checkpoint and activates it.
``kills`` SIGKILLs nodes' processes at given simulated times (the supervisor joins the
lockstep barrier to time them: SimClock); each ``Restart`` of the run records when the
manager noticed and when the node was back.

    python -m apds_ros2.system.multiproc --algorithm EDF --launcher timed-spin --results out/m.json
    python -m apds_ros2.system.multiproc --scenario four.yaml --respawn --kill 15:ds,85:agv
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
from apds_ros2.ecs.config import DEFAULT_PARTICIPANTS
from apds_ros2.node_support import EXECUTOR_ENV
from apds_ros2.system.bringup import RESPAWN_JOIN_SETTLE_S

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
# The nodes the lifecycle manager manages: the ones ``respawn`` restarts and ``kills`` may hit.
RESPAWNABLE = (c.AGV_NODE, c.SS_FCFS_NODE, c.SS_EDF_NODE, c.DS_NODE)
SUPERVISOR = 'multiproc_supervisor'   # this process's node when it times ``kills`` (SimClock)
SUPERVISOR_SETTLE_S = 0.5             # wall s between its barrier topics matching and its JOIN
# The manager's log lines (apds_ros2/manager/node.py) that say a node was lost, and back.
_LOST = re.compile(r'^(\w+) .*: lost$')
_BACK = re.compile(r'^(\w+) respawned and (?:active|configured) again')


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
    manager_overrides: dict[str, Any] = field(default_factory=dict)
    extra_ros_args: list[str] = field(default_factory=list)   # e.g. a remapped domain
    # launch's respawn, for the RESPAWNABLE nodes (the module docstring)
    respawn: bool = False
    respawn_limit: int = 3             # restarts per node
    respawn_delay: float = 0.0         # wall s between a process ending and its restart
    kills: list[tuple[float, str]] = field(default_factory=list)   # (sim s, node): SIGKILL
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
        for _, node in self.kills:
            if node not in RESPAWNABLE:
                raise ValueError(f'kills: {node!r} is not one of {RESPAWNABLE}')
        if self.respawn_limit < 0 or self.respawn_delay < 0:
            raise ValueError('respawn_limit and respawn_delay must not be negative')


@dataclass
class ProcessRecord:
    """One node's process: how it ended and what it used (from ``os.wait4``)."""

    node: str
    argv: list[str]
    log: Path
    pid: int = 0
    returncode: int | None = None
    # 'exit' (before being asked), 'killed' (a SIGKILL of ``kills``), 'sigint' or 'sigkill'
    ended_by: str = ''
    incarnation: int = 0               # 0: the first process of the node; n: its n-th restart
    maxrss_kib: int = 0                # peak resident set size
    user_s: float = 0.0
    system_s: float = 0.0

    @property
    def cpu_s(self) -> float:
        return self.user_s + self.system_s


@dataclass
class Restart:
    """A managed node's process that ended mid-run and was started again (``respawn``).
    Wall times are ``time.time()``, the clock of the processes' log lines."""

    node: str
    old_pid: int
    returncode: int | None
    ended_at: float                    # the supervisor reaped the old process
    killed_at: float | None = None     # it sent the SIGKILL of ``kills``
    kill_sim_time: float | None = None  # the sim time it had heard then
    planned_sim_time: float | None = None
    new_pid: int = 0
    started_at: float | None = None    # the new process was spawned
    lost_at: float | None = None       # the manager logged the node lost
    back_at: float | None = None       # ... and active again (configured: the idle SS)

    @property
    def since(self) -> float:
        return self.killed_at if self.killed_at is not None else self.ended_at

    @property
    def noticed_s(self) -> float | None:
        """Wall s from the kill (or the death) to the manager finding the node lost."""
        return None if self.lost_at is None else self.lost_at - self.since

    @property
    def recovered_s(self) -> float | None:
        """Wall s from the kill (or the death) to the node active again."""
        return None if self.back_at is None else self.back_at - self.since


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
    restarts: list[Restart] = field(default_factory=list)   # ``respawn``, in order

    def record(self, node: str) -> ProcessRecord:
        """The node's last process (``processes`` holds every one, restarts too)."""
        return [p for p in self.processes if p.node == node][-1]

    def figures(self) -> dict[str, Any]:
        """The faults and the package books: kills injected and survived, wall s from each
        SIGKILL to the manager noticing and to the node active again, lost and duplicated
        deliveries (from the simulator's events)."""
        r = self.results
        delivered = [e['package_id'] for e in r.get('events', []) if e['kind'] == 'delivered']
        requested = [p['id'] for p in r.get('packages', [])]
        kills = [x for x in self.restarts if x.killed_at is not None]
        noticed = [x.noticed_s for x in kills if x.noticed_s is not None]
        back = [x.recovered_s for x in kills if x.recovered_s is not None]

        def rounded(v: float | None) -> float | None:
            return None if v is None else round(v, 3)
        return {
            'kills_injected': len(kills),
            'kills_survived': sum(x.back_at is not None for x in kills),
            'restarts': len(self.restarts),
            'noticed_s_max': rounded(max(noticed, default=None)),
            'recovered_s_max': rounded(max(back, default=None)),
            'requested': len(requested), 'delivered': len(set(delivered)),
            'lost': len(set(requested) - set(delivered)),
            'duplicates': len(delivered) - len(set(delivered)),
            'complete': r.get('complete'),
            'per_kill': [{'node': x.node, 'planned_sim_s': x.planned_sim_time,
                          'sim_s': rounded(x.kill_sim_time),
                          'restart_s': rounded(None if x.started_at is None
                                               else x.started_at - x.since),
                          'noticed_s': rounded(x.noticed_s),
                          'recovered_s': rounded(x.recovered_s)} for x in kills]}


class MultiprocError(RuntimeError):
    """A process died or the run did not finish; the message has the logs' tails."""


def config_dir() -> Path:
    from apds_ros2.system.bringup import config_dir as bringup_config_dir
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
    prefixes.append(str(Path(__file__).resolve().parents[2] / 'install' / PACKAGE))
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


def commands(options: ProcessOptions, results_file: str,
             restart: bool = False) -> list[tuple[str, list[str]]]:
    """Each node's command line, in start order; ``restart``: as started again mid-run."""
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
            if options.kills and lockstep:     # the supervisor times them from the barrier
                members = sim.get('lockstep_participants', DEFAULT_PARTICIPANTS)
                sim['lockstep_participants'] = [*members, SUPERVISOR]
            for k, v in sim.items():
                if v != '':            # '' is every string parameter's default
                    args += _param(k, v)
        else:
            args += _param('lockstep', lockstep)
            if node == c.AGV_NODE:
                for k, v in options.agv_overrides.items():
                    args += _param(k, v)
            if node == c.MANAGER_NODE:
                manager = dict(options.manager_overrides)
                if options.algorithm:
                    manager.setdefault('algorithm', options.algorithm)
                if options.respawn:
                    manager.setdefault('respawn', 'external')
                for k, v in manager.items():
                    args += _param(k, v)
            if restart and node in RESPAWNABLE:
                # A node joining a run under way must hear its latched inputs before it joins.
                args += _param('join_settle', RESPAWN_JOIN_SETTLE_S)
        if options.launcher == 'timed-spin':
            exe = [sys.executable, '-c',
                   'from apds_ros2.system.multiproc import run_module_main; '
                   f'run_module_main({module!r})']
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


def manager_marks(path: Path) -> list[tuple[float, str, str]]:
    """(wall time, node, 'lost' or 'back') of each node the lifecycle manager's log says it
    found lost and brought back."""
    out = []
    try:
        lines = path.read_text(errors='replace').splitlines()
    except OSError:
        return out
    for line in lines:
        m = _LOG_LINE.match(line)
        if m is None or m.group(3) != c.MANAGER_NODE:
            continue
        for kind, pattern in (('lost', _LOST), ('back', _BACK)):
            hit = pattern.match(m.group(4))
            if hit is not None:
                out.append((float(m.group(2)), hit.group(1), kind))
    return out


def match_marks(restarts: Sequence[Restart], marks: Sequence[tuple[float, str, str]]) -> None:
    """Fill in each restart's lost_at and back_at: the first such marks of its node after it
    died (each mark serves one restart)."""
    used: set[int] = set()

    def first(node: str, kind: str, after: float) -> float | None:
        for i, (t, n, k) in enumerate(marks):
            if i not in used and n == node and k == kind and t >= after:
                used.add(i)
                return t
        return None
    for r in restarts:
        r.lost_at = first(r.node, 'lost', r.since - POLL_S)
        if r.lost_at is not None:
            r.back_at = first(r.node, 'back', r.lost_at)


class SimClock:
    """The simulator's time as the supervisor sees it, in a context of its own, with
    ``on_time(t)`` called at each step. In lockstep the supervisor is a member of the barrier
    (``SUPERVISOR``, added to the simulator's lockstep_participants), so the world waits for
    ``on_time`` at every step: a kill lands on the step it is planned for however starved of
    CPU the supervisor is (heard on /time alone, kills landed up to 1.8 sim s late under a load
    of 12 on 2 cores). In real time it hears /time. ``spin`` stands in for the supervisor's
    sleep between polls, so no thread is needed."""

    def __init__(self, domain_id: int | None = None, lockstep: bool = True,
                 on_time: Callable[[float], None] | None = None) -> None:
        import rclpy
        from rclpy.context import Context
        from rclpy.experimental import EventsExecutor
        from rclpy.node import Node
        from rclpy.signals import SignalHandlerOptions
        from rclpy.task import Future

        from apds_ros2.lockstep.participant import LockstepParticipant
        self.time = -1.0
        self._hook = on_time
        self._context = Context()
        rclpy.init(args=['multiproc'], context=self._context, domain_id=domain_id,
                   signal_handler_options=SignalHandlerOptions.NO)
        self._node = Node(SUPERVISOR, context=self._context)
        self._gate = LockstepParticipant(self._node, lockstep=lockstep, on_step=self._on_step)
        self._matched_at: float | None = None
        self._executor = EventsExecutor(context=self._context)
        self._executor.add_node(self._node)
        self._never = Future()

    def _on_step(self, step: int, t: float) -> None:
        self.time = max(self.time, t)
        if self._hook is not None:
            self._hook(self.time)

    def _try_join(self) -> None:
        """Join once the ticks and the simulator's ack reader are matched, and a settle
        later (a JOIN sent before its reader is matched is lost, and step 0 never comes)."""
        node = self._node
        if self._matched_at is None:
            if node.count_publishers(c.TICK) and node.count_subscribers(c.ACK):
                self._matched_at = time.monotonic()
        elif time.monotonic() - self._matched_at >= SUPERVISOR_SETTLE_S:
            self._gate.join()

    def spin(self, seconds: float) -> None:
        if self._gate.lockstep and not self._gate.joined:
            self._try_join()
        self._executor.spin_until_future_complete(self._never, timeout_sec=seconds)

    def close(self) -> None:
        import rclpy
        self._gate.close()
        self._executor.shutdown(timeout_sec=1.0)
        self._node.destroy_node()
        rclpy.try_shutdown(context=self._context)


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


class _Respawner:
    """The supervisor's side of ``respawn`` and ``kills``: which process to SIGKILL when, and
    which ended process to start again when."""

    def __init__(self, o: ProcessOptions, restart_argv: dict[str, list[str]],
                 log_dir: Path) -> None:
        self._o = o
        self._argv = restart_argv
        self._log_dir = log_dir
        self._plan = sorted(o.kills)
        self._killed: dict[str, tuple[float, float, float]] = {}   # node -> wall, sim, plan
        self._count: dict[str, int] = {}
        self._due: list[tuple[float, Restart]] = []
        self.restarts: list[Restart] = []

    def inject(self, live: dict[str, ProcessRecord], now: float) -> None:
        """SIGKILL the processes whose kill time the simulator has reached (``now``, sim s):
        called on each /time the supervisor hears, so a kill lands within a step or two."""
        while self._plan:
            at, node = self._plan[0]
            if now < at - 1e-9 or node not in live:
                return       # not yet, or the node is between processes: wait for it
            self._plan.pop(0)
            record = live[node]
            try:
                os.kill(record.pid, signal.SIGKILL)
            except ProcessLookupError:
                continue     # it died by itself just now: that restart is not ours
            record.ended_by = 'killed'
            self._killed[node] = (time.time(), now, at)

    def ended(self, record: ProcessRecord) -> bool:
        """A process ended mid-run: schedule its restart; False if it is not to restart."""
        node = record.node
        if not (self._o.respawn and node in RESPAWNABLE
                and self._count.get(node, 0) < self._o.respawn_limit):
            return False
        self._count[node] = self._count.get(node, 0) + 1
        killed_at, sim_time, planned = self._killed.pop(node, (None, None, None))
        restart = Restart(node=node, old_pid=record.pid, returncode=record.returncode,
                          ended_at=time.time(), killed_at=killed_at, kill_sim_time=sim_time,
                          planned_sim_time=planned)
        self.restarts.append(restart)
        self._due.append((time.monotonic() + self._o.respawn_delay, restart))
        with open(record.log, 'ab') as log:
            log.write(f'--- multiproc: pid {record.pid} ended ({record.ended_by}, rc '
                      f'{record.returncode}); restart {self._count[node]} of '
                      f'{self._o.respawn_limit} ---\n'.encode())
        return True

    def due(self) -> list[tuple[Restart, ProcessRecord]]:
        """The restarts whose delay has passed, each with the record of its new process."""
        now = time.monotonic()
        ready = [r for when, r in self._due if when <= now]
        self._due = [(when, r) for when, r in self._due if when > now]
        return [(r, ProcessRecord(node=r.node, argv=self._argv[r.node],
                                  log=self._log_dir / f'{r.node}.log',
                                  incarnation=self._count[r.node])) for r in ready]


def run_processes(options: ProcessOptions | None = None) -> MultiprocRun:
    """One run, one process per node; see the module docstring. Raises ``MultiprocError``
    if a process exits before the results are written (and is not to be restarted),
    ``TimeoutError`` after ``options.timeout`` wall seconds; every process is stopped either
    way."""
    import subprocess

    o = options or ProcessOptions()
    tmp = tempfile.mkdtemp(prefix='apds-multiproc-')
    clock = None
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
        records: list[ProcessRecord] = []       # every process started, restarts too
        live: dict[str, ProcessRecord] = {}     # each node's current process
        logs: list[IO[bytes]] = []
        restarts = 0
        respawner = _Respawner(o, dict(commands(o, str(results), restart=True)), log_dir)
        if o.kills:
            clock = SimClock(o.domain_id, lockstep=o.mode == 'lockstep',
                             on_time=lambda t: respawner.inject(live, t))
        pause = clock.spin if clock is not None else time.sleep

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
                live[node] = record
            manager = live[c.MANAGER_NODE]
            sim_log = log_dir / f'{c.SIM_NODE}.log'
            text = None
            stepping_seen = False
            next_check = 0.0
            while text is None:
                text = _read_results(results)
                if text is not None:
                    break
                for r in list(live.values()):
                    if not _reap(r, block=False):
                        continue
                    r.ended_by = r.ended_by or 'exit'
                    if not respawner.ended(r):
                        raise MultiprocError(
                            f'{r.node} exited with {r.returncode} before the run ended; its '
                            f'log ({r.log}):\n{_tail(r.log)}')
                    del live[r.node]
                for restart, record in respawner.due():
                    spawn(record)
                    records.append(record)
                    live[record.node] = record
                    restart.new_pid, restart.started_at = record.pid, time.time()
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
                pause(POLL_S)
            wall = time.monotonic() - started
        finally:
            stop(records, o.term_timeout)
            for log in logs:
                log.close()
        marks = log_times(log_dir / f'{c.SIM_NODE}.log')
        first = marks['start'] - started_wall if 'start' in marks else None
        stepping = (marks['complete'] - marks['start']
                    if {'start', 'complete'} <= set(marks) else None)
        match_marks(respawner.restarts, manager_marks(log_dir / f'{c.MANAGER_NODE}.log'))
        return MultiprocRun(results=json.loads(text), results_text=text, wall=wall,
                            processes=records, first_step=first, stepping=stepping,
                            manager_restarts=restarts, restarts=respawner.restarts)
    finally:
        if clock is not None:
            clock.close()
        shutil.rmtree(tmp, ignore_errors=True)


def main(argv: Sequence[str] | None = None,
         prog: str = 'python -m apds_ros2.system.multiproc') -> int:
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
    p.add_argument('--respawn', action='store_true',
                   help='restart a managed APDS node whose process ends mid-run (the manager '
                        'waits for it: respawn:=external)')
    p.add_argument('--respawn-limit', type=int, default=3, help='restarts per node (default 3)')
    p.add_argument('--respawn-delay', type=float, default=0.0,
                   help='wall s between a process ending and its restart (default 0)')
    p.add_argument('--kill', default='',
                   help=f'SIGKILL nodes at these simulated times, e.g. 15:ds,85:agv '
                        f'(nodes: {", ".join(RESPAWNABLE)})')
    p.add_argument('--heartbeat', type=float, default=0.0,
                   help="the manager's heartbeat_period, wall s (default: config/apds.yaml's)")
    p.add_argument('--ack-timeout', type=float, default=0.0,
                   help="the simulator's lockstep_ack_timeout, wall s (default: its own)")
    p.add_argument('--figures', default='', help='write the fault figures (JSON) here')
    args = p.parse_args(argv)
    kills = [(float(t), node) for t, node in
             (item.split(':') for item in args.kill.split(',') if item)]
    run = run_processes(ProcessOptions(
        mode=args.mode, real_time_factor=args.rtf, scenario=args.scenario,
        algorithm=args.algorithm, results_file=args.results, executor=args.executor,
        log_dir=args.log_dir, timeout=args.timeout, launcher=args.launcher,
        start_timeout=args.start_timeout, respawn=args.respawn,
        respawn_limit=args.respawn_limit, respawn_delay=args.respawn_delay, kills=kills,
        manager_overrides={'heartbeat_period': args.heartbeat} if args.heartbeat else {},
        sim_overrides={'lockstep_ack_timeout': args.ack_timeout} if args.ack_timeout else {}))
    r = run.results
    print(json.dumps({k: r.get(k) for k in ('requested', 'delivered', 'max_lateness',
                                            'makespan', 'complete', 'time')}))
    print(f'wall {run.wall:.2f} s (step 0 after {run.first_step} s, stepping {run.stepping} s)')
    for rec in run.processes:
        print(f'  {rec.node:<24} pid {rec.pid:<7} {rec.ended_by:<7} rc {rec.returncode!s:<4} '
              f'peak RSS {rec.maxrss_kib / 1024:6.1f} MiB  CPU {rec.cpu_s:6.2f} s')
    if run.restarts or kills:
        figures = run.figures()
        print(json.dumps(figures, indent=1))
        if args.figures:
            Path(args.figures).write_text(json.dumps(figures, indent=1) + '\n')
    return 0 if r.get('complete') else 1


if __name__ == '__main__':
    sys.exit(main())
