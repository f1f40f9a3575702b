"""Bring the system up one node per process: the console scripts of the system description
(apds_ros2/system/description.py: ecs_sim, agv_node, ss_fcfs_node, ss_edf_node, ds_node,
lifecycle_manager), each started as

    <script> --ros-args --params-file config/apds.yaml --params-file config/ecs_sim.yaml
             -p lockstep:=true ...            (the APDS nodes)
             -p mode:=lockstep -p scenario_file:=... -p algorithm:=... -p results_file:=...
                                              (the simulator)

exactly the processes ``ros2 launch apds_ros2 apds.launch.py`` starts on a full ROS install
(these machines have no ``launch`` package). ``run_processes`` (supervisor.py) waits for the
simulator's results file, stops every process (SIGINT, then SIGKILL after ``term_timeout``),
and returns the results with, per process, its exit, peak RSS and CPU time (``os.wait4``), and,
from the simulator's log, when stepping started and ended. In lockstep mode the results file
is the same, byte for byte, as an in-process run's (test/system/test_multiproc.py).

A lifecycle manager whose bring-up fails on an unanswered service call (it does not retry) is
restarted, up to ``manager_restarts`` times, before step 0. ``domain_id`` puts the processes
in a domain of their own, away from nodes an in-process run of the caller left behind.
``launcher='timed-spin'`` runs the same mains through this interpreter instead of the
installed scripts (bench/bench_speed.py compares the two).

``respawn`` is launch's ``respawn=True`` for the managed APDS nodes (agv, ss_fcfs, ss_edf,
ds): a process of theirs that ends mid-run is started again, ``respawn_delay`` s later and at
most ``respawn_limit`` times per node, with the join_settle of an in-process respawn
(``description.RESPAWN_JOIN_SETTLE_S``) so it joins the lockstep barrier with its inputs
settled; the lifecycle manager is run with ``respawn:=external`` and, once its heartbeat finds
the node lost, waits for the fresh one, configures it, loads its checkpoint and activates it.
``kills`` SIGKILLs nodes' processes at given simulated times (faults.py: the supervisor joins
the lockstep barrier to time them); each ``Restart`` of the run records when the manager found
the node lost and had it back, from the manager's ManagedNodeEvent messages.

This module is the command line and the names callers import:

    python -m apds_ros2.system.multiproc --algorithm EDF --launcher timed-spin --results out/m.json
    python -m apds_ros2.system.multiproc --scenario four.yaml --respawn --kill 15:ds,85:agv
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path

from apds_ros2 import constants as c
from apds_ros2.system import description as d
from apds_ros2.system.faults import Restart, SupervisorNode, event_mark, match_marks
from apds_ros2.system.processes import (
    LAUNCHERS,
    SUPERVISOR,
    ProcessOptions,
    ProcessRecord,
    commands,
    executable,
    log_times,
)
from apds_ros2.system.supervisor import MultiprocError, MultiprocRun, run_processes
from apds_ros2.tools.options import add_scenario, command_parser, exit_guarded, kills, positive

__all__ = ['LAUNCHERS', 'SUPERVISOR', 'MultiprocError', 'MultiprocRun', 'ProcessOptions',
           'ProcessRecord', 'Restart', 'SupervisorNode', 'commands', 'event_mark',
           'executable', 'log_times', 'main', 'match_marks', 'run_processes']


def main(argv: Sequence[str] | None = None,
         prog: str = 'python -m apds_ros2.system.multiproc') -> int:
    p = command_parser(prog, __doc__.split('\n\n')[0])
    p.add_argument('--mode', choices=c.MODES, default=c.LOCKSTEP)
    p.add_argument('--rtf', type=positive, default=c.COURSE_REAL_TIME_FACTOR)
    add_scenario(p)
    p.add_argument('--algorithm', choices=c.ALGORITHMS, default='')
    p.add_argument('--results', default='', help='keep the results file here')
    p.add_argument('--executor', choices=c.EXECUTORS, default=c.EVENTS_EXECUTOR)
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
    p.add_argument('--kill', type=kills, default=[],
                   help=f'SIGKILL nodes at these simulated times, e.g. 15:ds,85:agv '
                        f'(nodes: {", ".join(d.MANAGED_NAMES)})')
    p.add_argument('--heartbeat', type=float, default=0.0,
                   help="the manager's heartbeat_period, wall s (default: config/apds.yaml's)")
    p.add_argument('--ack-timeout', type=float, default=0.0,
                   help="the simulator's lockstep_ack_timeout, wall s (default: its own)")
    p.add_argument('--figures', default='', help='write the fault figures (JSON) here')
    args = p.parse_args(argv)
    planned = args.kill
    run = run_processes(ProcessOptions(
        mode=args.mode, real_time_factor=args.rtf, scenario=args.scenario,
        algorithm=args.algorithm, results_file=args.results, executor=args.executor,
        log_dir=args.log_dir, timeout=args.timeout, launcher=args.launcher,
        start_timeout=args.start_timeout, respawn=args.respawn,
        respawn_limit=args.respawn_limit, respawn_delay=args.respawn_delay, kills=planned,
        manager_overrides={'heartbeat_period': args.heartbeat} if args.heartbeat else {},
        sim_overrides={'lockstep_ack_timeout': args.ack_timeout} if args.ack_timeout else {}))
    r = run.results
    print(json.dumps({k: r.get(k) for k in ('requested', 'delivered', 'max_lateness',
                                            'makespan', 'complete', 'time')}))
    print(f'wall {run.wall:.2f} s (step 0 after {run.first_step} s, stepping {run.stepping} s)')
    for rec in run.processes:
        print(f'  {rec.node:<24} pid {rec.pid:<7} {rec.ended_by:<7} rc {rec.returncode!s:<4} '
              f'peak RSS {rec.maxrss_kib / 1024:6.1f} MiB  CPU {rec.cpu_s:6.2f} s')
    if run.restarts or planned:
        figures = run.figures()
        print(json.dumps(figures, indent=1))
        if args.figures:
            Path(args.figures).write_text(json.dumps(figures, indent=1) + '\n')
    return 0 if r.get('complete') else 1


if __name__ == '__main__':
    exit_guarded(main, 'python -m apds_ros2.system.multiproc')
