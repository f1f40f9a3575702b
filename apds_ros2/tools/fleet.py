"""``./apds fleet``: a fleet run with every node a process of its own, each vehicle's nodes on
a host of their own (``--hosts``: network namespaces on one bridge, DDS across the subnet,
docs/hosts.md), with links cut and nodes killed on the way if asked (docs/fleet.md)."""

from __future__ import annotations

import argparse
import json
from collections.abc import Sequence
from pathlib import Path

from apds_ros2 import constants as c
from apds_ros2.system import description as d
from apds_ros2.tools.options import (
    CommandLineError,
    add_scenario,
    add_vehicles,
    command_parser,
    kills,
    output_file,
    positive,
)

DEFAULT_VEHICLES = 3


def cut(text: str) -> tuple[float, str, float]:
    """HOST:AFTER:FOR (e.g. agv2:5:10): host agv2's link cut 5 wall s after step 0, for 10 s."""
    parts = text.split(':')
    try:
        host, after, length = parts[0], float(parts[1]), float(parts[2])
    except (IndexError, ValueError) as exc:
        raise argparse.ArgumentTypeError(f'{text!r} is not HOST:AFTER:FOR (e.g. agv2:5:10)') \
            from exc
    if len(parts) != 3 or after < 0 or length <= 0:
        raise argparse.ArgumentTypeError(f'{text!r}: AFTER must be >= 0 s and FOR > 0 s')
    return after, host, length


def parser() -> argparse.ArgumentParser:
    p = command_parser('./apds fleet', __doc__.split('\n\n')[0])
    add_scenario(p, default_is='Table 1 of the spec')
    add_vehicles(p)
    p.add_argument('--hosts', action='store_true',
                   help="each vehicle's nodes on a host of its own (root: network namespaces "
                        "'sim', 'ss', 'agv1'..'agvN' on one bridge, DDS across the subnet)")
    p.add_argument('--mode', choices=c.MODES, default=c.LOCKSTEP)
    p.add_argument('--rtf', type=positive, default=c.COURSE_REAL_TIME_FACTOR)
    p.add_argument('--algorithm', choices=c.ALGORITHMS, default='')
    p.add_argument('--results', type=output_file, default='',
                   help="write the simulator's results JSON here")
    p.add_argument('--log-dir', default='', help="keep each process's log here")
    p.add_argument('--cut', type=cut, action='append', default=[],
                   help='HOST:AFTER:FOR: cut that host\'s link AFTER wall s after step 0 for '
                        'FOR s (repeatable; with --hosts)')
    p.add_argument('--kill', type=kills, default=[],
                   help='SIGKILL nodes at these simulated times, e.g. 60:agv2/ds,60:agv2/agv '
                        '(with --respawn they come back)')
    p.add_argument('--respawn', action='store_true',
                   help='restart a managed node whose process ends mid-run')
    p.add_argument('--ack-timeout', type=positive, default=0.0,
                   help="the simulator's lockstep_ack_timeout, wall s (default: its own, 10 s; "
                        'a cut longer than it drops the cut-off members)')
    p.add_argument('--timeout', type=positive, default=1800.0)
    p.add_argument('--summary', type=output_file, default='',
                   help='write the run summary (JSON) here')
    return p


def main(argv: Sequence[str] | None = None, prog: str = './apds fleet') -> int:
    from apds_ros2.system.processes import ProcessOptions, host_of
    from apds_ros2.system.supervisor import run_processes
    args = parser().parse_args(argv)
    vehicles = args.vehicles or DEFAULT_VEHICLES
    if args.cut and not args.hosts:
        raise CommandLineError('--cut: a link can be cut only between hosts (add --hosts)')
    hosts = {'sim', 'ss', *(f'{c.VEHICLE_NAMESPACE}{k}' for k in range(1, vehicles + 1))}
    for _, host, _ in args.cut:
        if host not in hosts:
            raise CommandLineError(f'--cut: no host {host!r} (hosts: {", ".join(sorted(hosts))})')
    try:
        options = ProcessOptions(
            mode=args.mode, real_time_factor=args.rtf, scenario=args.scenario,
            algorithm=args.algorithm, results_file=args.results, vehicles=vehicles,
            log_dir=args.log_dir, timeout=args.timeout, start_timeout=120.0,
            respawn=args.respawn, kills=args.kill, hosts=args.hosts, cuts=args.cut,
            sim_overrides={'lockstep_ack_timeout': args.ack_timeout} if args.ack_timeout
            else {})
    except ValueError as exc:
        raise CommandLineError(str(exc)) from exc
    run = run_processes(options)
    r = run.results
    summary = {
        'vehicles': vehicles, 'hosts': sorted({host_of(p.node) for p in run.processes})
        if args.hosts else [], 'mode': args.mode,
        **{k: r.get(k) for k in ('requested', 'delivered', 'max_lateness', 'makespan',
                                 'complete', 'time', 'safety_violations', 'stalls')},
        'end': r.get('end'), 'per_vehicle': {v['vehicle']: v['delivered']
                                            for v in r.get('vehicles', [])},
        'cuts': run.cuts, 'wall_s': round(run.wall, 2),
        'stepping_s': None if run.stepping is None else round(run.stepping, 2),
        'cpu_s': round(sum(p.cpu_s for p in run.processes), 2),
        'processes': {p.node: p.ended_by for p in run.processes}}
    if run.restarts or args.kill:
        summary['faults'] = run.figures()
    text = json.dumps(summary, indent=1)
    print(text)
    if args.summary:
        Path(args.summary).write_text(text + '\n')
    return 0 if r.get('complete') else 1


__all__ = ['cut', 'd', 'main', 'parser']
