"""The one-process-per-node supervisor: ``run_processes`` starts every node of the system
description as a process of its own, waits for the simulator's results file, restarts what is
to be restarted (a managed node's process that ended, with ``respawn``; a lifecycle manager
whose bring-up failed, before step 0), and stops every process at the end.
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

from apds_ros2 import constants as c
from apds_ros2.node_support import EXECUTOR_ENV
from apds_ros2.system.faults import Respawner, Restart, SupervisorNode, match_marks
from apds_ros2.system.processes import (
    LOG_FORMAT,
    POLL_S,
    ProcessOptions,
    ProcessRecord,
    bring_up_failed,
    commands,
    host_of,
    log_path,
    log_times,
    read_results,
    reap,
    spawn,
    stop,
    tail,
)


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
    cuts: list[dict[str, Any]] = field(default_factory=list)   # links cut: host, wall s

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


def _environment(o: ProcessOptions) -> dict[str, str]:
    env = dict(os.environ)
    env[EXECUTOR_ENV] = o.executor
    env['RCUTILS_CONSOLE_OUTPUT_FORMAT'] = LOG_FORMAT
    env['RCUTILS_LOGGING_BUFFERED_STREAM'] = '0'   # each line in the log as it is said
    env['PYTHONUNBUFFERED'] = '1'
    if o.domain_id is not None:
        env['ROS_DOMAIN_ID'] = str(o.domain_id)
    return env


def run_processes(options: ProcessOptions | None = None) -> MultiprocRun:
    """One run, one process per node; see the module docstring. Raises ``MultiprocError``
    if a process exits before the results are written (and is not to be restarted),
    ``TimeoutError`` after ``options.timeout`` wall seconds; every process is stopped either
    way."""
    o = options or ProcessOptions()
    tmp = tempfile.mkdtemp(prefix='apds-multiproc-')
    watcher = None
    net = None
    try:
        if o.hosts:       # each node on its own host: network namespaces on one bridge
            from apds_ros2.system.hosts import HostNetwork, sweep
            sweep()                # what a run that died left behind (docs/hosts.md)
            names = [c.SIM_NODE] + [n for n, _ in commands(o, '')]
            net = HostNetwork(list(dict.fromkeys(host_of(n) for n in names)),
                              tag=f'f{os.getpid() % 100000}').open()
        log_dir = Path(o.log_dir) if o.log_dir else Path(tmp)
        log_dir.mkdir(parents=True, exist_ok=True)
        results = Path(o.results_file) if o.results_file else Path(tmp) / 'results.json'
        results = results.resolve()
        results.unlink(missing_ok=True)
        env = _environment(o)
        records: list[ProcessRecord] = []       # every process started, restarts too
        live: dict[str, ProcessRecord] = {}     # each node's current process
        logs: list[IO[bytes]] = []
        restarts = 0
        respawner = Respawner(o, {n: _on_host(net, n, argv) for n, argv in
                                  commands(o, str(results), restart=True)}, log_dir)
        if o.kills or o.respawn:
            def make_watcher() -> SupervisorNode:
                return SupervisorNode(
                    o.domain_id, lockstep=o.lockstep,
                    on_time=(lambda t: respawner.inject(live, t)) if o.kills else None)
            watcher = make_watcher() if net is None else net.within('ss', make_watcher)
        pause = watcher.spin if watcher is not None else time.sleep

        started_wall, started = time.time(), time.monotonic()
        try:
            for node, argv in commands(o, str(results)):
                record = ProcessRecord(node=node, argv=_on_host(net, node, argv),
                                       log=log_path(log_dir, node))
                record.log.write_bytes(b'')
                spawn(record, _host_env(net, node, env), logs)
                records.append(record)
                live[node] = record
            manager = live[c.MANAGER_NODE]
            sim_log = log_dir / f'{c.SIM_NODE}.log'
            text = None
            stepping_seen = False
            next_check = 0.0
            cutter = _Cutter(net, o.cuts)
            while text is None:
                text = read_results(results)
                if text is not None:
                    break
                for r in list(live.values()):
                    if not reap(r, block=False):
                        continue
                    r.ended_by = r.ended_by or 'exit'
                    if not respawner.ended(r):
                        raise MultiprocError(
                            f'{r.node} exited with {r.returncode} before the run ended; its '
                            f'log ({r.log}):\n{tail(r.log)}')
                    del live[r.node]
                for restart, record in respawner.due():
                    spawn(record, _host_env(net, record.node, env), logs)
                    records.append(record)
                    live[record.node] = record
                    restart.new_pid, restart.started_at = record.pid, time.time()
                waited = time.monotonic() - started
                if waited > o.timeout:
                    raise TimeoutError(f'no results within {o.timeout:.0f} s; the simulator\'s '
                                       f'log:\n{tail(sim_log)}')
                if not stepping_seen and waited >= next_check:
                    next_check = waited + 0.25
                    stepping_seen = 'start' in log_times(sim_log)
                    if stepping_seen:
                        cutter.start()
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
                        spawn(manager, _host_env(net, manager.node, env), logs)
                    if (o.start_timeout is not None and not stepping_seen
                            and waited > o.start_timeout):
                        raise TimeoutError(f'no step 0 within {o.start_timeout:.0f} s; the '
                                           f'simulator\'s log:\n{tail(sim_log)}')
                cutter.poll()
                pause(POLL_S)
            wall = time.monotonic() - started
            cutter.restore_all()
        finally:
            stop(records, o.term_timeout)
            for log in logs:
                log.close()
        marks = log_times(log_dir / f'{c.SIM_NODE}.log')
        first = marks['start'] - started_wall if 'start' in marks else None
        stepping = (marks['complete'] - marks['start']
                    if {'start', 'complete'} <= set(marks) else None)
        if watcher is not None:
            match_marks(respawner.restarts, watcher.marks)
        return MultiprocRun(results=json.loads(text), results_text=text, wall=wall,
                            processes=records, first_step=first, stepping=stepping,
                            manager_restarts=restarts, restarts=respawner.restarts,
                            cuts=cutter.done)
    finally:
        if watcher is not None:
            watcher.close()
        if net is not None:
            net.close()
        shutil.rmtree(tmp, ignore_errors=True)


class _Cutter:
    """``ProcessOptions.cuts``: each host's link cut at its wall time after step 0 and
    restored after its length (docs/hosts.md)."""

    def __init__(self, net: Any, cuts: list[tuple[float, str, float]]) -> None:
        self._net, self._plan = net, sorted(cuts)
        self._t0: float | None = None
        self._open: list[tuple[float, str, dict[str, Any]]] = []   # (restore at, host, record)
        self.done: list[dict[str, Any]] = []

    def start(self) -> None:
        if self._t0 is None:
            self._t0 = time.monotonic()

    def poll(self) -> None:
        if self._t0 is None:
            return
        now = time.monotonic() - self._t0
        while self._plan and self._plan[0][0] <= now:
            at, host, length = self._plan.pop(0)
            self._net.cut(host)
            record = {'host': host, 'cut_s': round(now, 3), 'planned_s': at, 'for_s': length}
            self._open.append((now + length, host, record))
            self.done.append(record)
        for item in [x for x in self._open if x[0] <= now]:
            self._restore(item, now)

    def _restore(self, item: tuple[float, str, dict[str, Any]], now: float) -> None:
        self._open.remove(item)
        self._net.restore(item[1])
        item[2]['restored_s'] = round(now, 3)

    def restore_all(self) -> None:
        now = 0.0 if self._t0 is None else time.monotonic() - self._t0
        for item in list(self._open):
            self._restore(item, now)


def _on_host(net: Any, node: str, argv: list[str]) -> list[str]:
    """``argv`` run on node ``node``'s host (as it is without hosts)."""
    return argv if net is None else net.command(host_of(node), argv)


def _host_env(net: Any, node: str, env: dict[str, str]) -> dict[str, str]:
    """The environment of node ``node``'s process on its host (DDS across the subnet)."""
    return env if net is None else net.env(host_of(node), env)
