"""The one-process-per-node runner's processes: each node's command line (from the system
description), spawning, reaping with ``os.wait4``, stopping, and reading what the processes
leave behind (the results file, the simulator's milestones in its log).

Each node is started as its console script with the parameter files and the description's
overrides as ``-p name:=value``, exactly the processes ``ros2 launch apds_ros2 apds.launch.py``
starts on a full ROS install.
"""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

from apds_ros2 import constants as c
from apds_ros2.system import description as d
from apds_ros2.system.description import SystemOptions

LOG_FORMAT = '[{severity}] [{time}] [{name}]: {message}'   # rcutils' default, made explicit
_LOG_LINE = re.compile(r'^\[(\w+)\] \[(\d+(?:\.\d+)?)\] \[([^\]]+)\]: (.*)$')
POLL_S = 0.01
# 'scripts': the installed console scripts, as shipped. 'timed-spin': the same mains through
# this interpreter (their run_node spins with spin_until_future_complete; bench/bench_speed.py
# compares the two).
LAUNCHERS = ('scripts', 'timed-spin')
SUPERVISOR = 'multiproc_supervisor'   # the supervisor's node (faults.SupervisorNode)


@dataclass
class ProcessOptions(SystemOptions):
    """How to run the system one node per process (the module docstring of multiproc)."""

    term_timeout: float = 10.0         # wall s between SIGINT and SIGKILL
    start_timeout: float | None = None  # wall s to reach step 0 (the simulator's log says)
    manager_restarts: int = 3          # restarts of the lifecycle manager whose bring-up failed
    domain_id: int | None = None       # ROS_DOMAIN_ID of the processes (None: inherited)
    log_dir: str = ''                  # each process's output as <node>.log; '' = temporary
    extra_ros_args: list[str] = field(default_factory=list)   # e.g. a remapped domain
    # launch's respawn, for the managed nodes (description.MANAGED)
    respawn: bool = False
    respawn_limit: int = 3             # restarts per node
    respawn_delay: float = 0.0         # wall s between a process ending and its restart
    kills: list[tuple[float, str]] = field(default_factory=list)   # (sim s, node): SIGKILL
    hosts: bool = False                # each node on its host's network namespace (hosts.py)
    # (wall s after step 0, host, wall s): a host's link cut for that long, then restored
    cuts: list[tuple[float, str, float]] = field(default_factory=list)
    launcher: str = 'scripts'          # one of LAUNCHERS

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.launcher not in LAUNCHERS:
            raise ValueError(f'launcher must be one of {LAUNCHERS}')
        managed = d.managed_names(d.vehicle_count(self))
        for _, node in self.kills:
            if node not in managed:
                raise ValueError(f'kills: {node!r} is not one of {managed}')
        if self.cuts and not self.hosts:
            raise ValueError('cuts: a link can be cut only between hosts (hosts=True)')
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


def _module_main(module: str) -> list[str]:
    return [sys.executable, '-c', f'import sys; from {module} import main; main(sys.argv)']


def executable(script: str, module: str) -> list[str]:
    """The console script from the install space (AMENT_PREFIX_PATH, then ./install), or the
    module's main() through this interpreter when nothing is installed."""
    prefixes = [p for p in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep) if p]
    prefixes.append(str(Path(__file__).resolve().parents[2] / 'install' / d.PACKAGE))
    for prefix in prefixes:
        path = Path(prefix) / 'lib' / d.PACKAGE / script
        if path.is_file() and os.access(path, os.X_OK):
            return [str(path)]
    return _module_main(module)


def commands(options: ProcessOptions, results_file: str,
             restart: bool = False) -> list[tuple[str, list[str]]]:
    """Each node's command line, in the description's start order; ``restart``: as started
    again mid-run."""
    base = options.ros_args()
    # In lockstep the supervisor times kills as a member of the barrier.
    extra = (SUPERVISOR,) if options.kills else ()
    out = []
    for spec in d.fleet_nodes(d.vehicle_count(options)):
        args = list(base)
        if spec.vehicle:
            args += ['-r', f'__ns:={spec.namespace}']
        values = d.parameters(spec, options, results_file=results_file, restart=restart,
                              external_respawn=options.respawn, extra_participants=extra)
        for k, v in values.items():
            if v != '':            # '' is every string parameter's default
                args += _param(k, v)
        exe = (_module_main(spec.module) if options.launcher == 'timed-spin'
               else executable(spec.script, spec.module))
        out.append((spec.full_name, [*exe, *args, *options.extra_ros_args]))
    return out


def log_path(log_dir: Path, node: str) -> Path:
    """Node ``node``'s log (a fleet vehicle's agv2/ds: agv2.ds.log)."""
    return log_dir / f'{node.replace("/", ".")}.log'


def host_of(node: str) -> str:
    """The host a node runs on with ``hosts`` (docs/hosts.md): the simulator on 'sim', vehicle
    k's nodes on 'agv<k>', the scheduling services and the manager on 'ss'."""
    if node == c.SIM_NODE:
        return 'sim'
    head, _, _ = node.partition('/')
    return head if head != node else 'ss'


def spawn(record: ProcessRecord, env: dict[str, str], logs: list[IO[bytes]]) -> None:
    """Start ``record``'s process, its output appended to its log (kept open in ``logs``)."""
    log = open(record.log, 'ab')         # noqa: SIM115 - the caller closes ``logs``
    logs.append(log)
    proc = subprocess.Popen(record.argv, stdin=subprocess.DEVNULL, stdout=log,
                            stderr=subprocess.STDOUT, env=env)
    proc.returncode = 0                  # reaped by os.wait4 here, never by Popen
    record.pid = proc.pid


def reap(record: ProcessRecord, block: bool) -> bool:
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


def stop(records: Sequence[ProcessRecord], term_timeout: float) -> None:
    """SIGINT every live process, SIGKILL those still there after ``term_timeout``; reap all."""
    live = [r for r in records if r.pid and not reap(r, block=False)]
    for r in live:
        try:
            os.kill(r.pid, signal.SIGINT)
            r.ended_by = 'sigint'
        except ProcessLookupError:
            pass
    deadline = time.monotonic() + term_timeout
    while time.monotonic() < deadline and not all(reap(r, block=False) for r in live):
        time.sleep(POLL_S)
    for r in live:
        if r.returncode is None:
            try:
                os.kill(r.pid, signal.SIGKILL)
                r.ended_by = 'sigkill'
            except ProcessLookupError:
                pass
            reap(r, block=True)


def read_results(path: Path) -> str | None:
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


def tail(path: Path, lines: int = 15) -> str:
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
