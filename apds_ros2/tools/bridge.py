"""``./apds bridge``: the ros_shim bridge and the APDS nodes in one process, until Ctrl-C.

The APDS runs in realtime mode, paced by the simulator at the other end of the bridge (its
own real-time factor, 2x for the course's simulator): there is no --rtf here.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Sequence
from typing import Any

from apds_ros2 import constants as c
from apds_ros2.tools.options import (
    add_algorithm,
    add_node_options,
    agv_overrides,
    command_parser,
    ds_overrides,
    exit_guarded,
    non_negative,
    positive,
)


def parser(prog: str) -> argparse.ArgumentParser:
    p = command_parser(
        prog,
        'Drive a simulator that speaks the course\'s ros_shim HTTP protocol (the course\'s\n'
        'own simulator, or ./apds sim) with the project\'s APDS nodes (agv, ss_fcfs,\n'
        'ss_edf, ds, lifecycle manager) and the bridge node, in one process.\n\n'
        'The bridge polls the simulator\'s topics over HTTP and re-publishes them as ROS 2\n'
        'topics; it posts the APDS\'s velocities, pickups and deliveries back. It waits for\n'
        'the simulator if it is not up yet and reconnects when it comes back.\n'
        'Real time: the simulator sets the pace, so there is no --rtf.',
        'Keep the bridge in a ROS_DOMAIN_ID of its own: a project simulator (./apds sim)\n'
        'in the same domain would see the APDS\'s topics twice.\n'
        'docs/course-compatibility.md explains the mapping, the latency and the tests.')
    p.add_argument('--url', default=c.SHIM_URL,
                   help=f'the ros_shim simulator (default {c.SHIM_URL})')
    p.add_argument('--poll-period', type=non_negative, default=0.005,
                   help='wall seconds between GET /time polls (default 0.005)')
    p.add_argument('--timeout', type=positive, default=0.5,
                   help='wall seconds an HTTP request may take (default 0.5)')
    add_algorithm(p, "FCFS; the simulator's /algorithm switches it as it says")
    add_node_options(p)
    p.add_argument('--stats-period', type=non_negative, default=0.0,
                   help='print the bridge\'s counters every this many seconds (default: never)')
    return p


def main(argv: Sequence[str] | None = None, prog: str = 'apds bridge') -> int:
    """Bridge + APDS until Ctrl-C; 0 on a clean stop, 2 on a bad option."""
    p = parser(prog)
    args = p.parse_args(list(sys.argv[1:] if argv is None else argv))
    from apds_ros2.bridge.transport import parse_url
    try:
        parse_url(args.url)
    except ValueError as exc:
        p.error(f'argument --url: {exc}')

    import rclpy
    from rclpy.context import Context
    from rclpy.executors import ExternalShutdownException
    from rclpy.parameter import Parameter

    from apds_ros2.bridge.node import RosShimBridgeNode
    from apds_ros2.shim.runtime import spin_until, stop_on_signals
    from apds_ros2.system.bringup import ApdsSystem, RunOptions

    options = RunOptions(mode='realtime', with_sim=False, executor=args.executor,
                         timeout=float('inf'), algorithm=args.algorithm,
                         agv_overrides=agv_overrides(args), ds_overrides=ds_overrides(args))
    context = Context()
    rclpy.init(args=[prog, *options.ros_args()], context=context)
    system: Any = None
    bridge: Any = None
    try:
        system = ApdsSystem(options, context)
        bridge = RosShimBridgeNode(context=context, url=args.url, parameter_overrides=[
            Parameter('poll_period', value=float(args.poll_period)),
            Parameter('timeout', value=float(args.timeout))])
        system.executor.add_node(bridge)
        print(f'APDS <-> ros_shim bridge <-> {args.url}  (Ctrl-C stops)', flush=True)
        last = {'t': time.monotonic()}

        def report() -> None:
            if args.stats_period > 0 and time.monotonic() - last['t'] >= args.stats_period:
                last['t'] = time.monotonic()
                print(f'bridge: {bridge.stats()}', flush=True)
        with stop_on_signals() as stop:
            spin_until(system.executor, stop, every=report)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if bridge is not None:
            if system is not None:
                system.executor.remove_node(bridge)
            bridge.destroy_node()
        if system is not None:
            system.close()
        if context.ok():
            rclpy.shutdown(context=context)
    print('stopped.', flush=True)
    return 0


if __name__ == '__main__':
    exit_guarded(main, 'python -m apds_ros2.tools.bridge')
