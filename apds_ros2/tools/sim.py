"""``./apds sim``: the ECS simulator, its ros_shim HTTP endpoint and the web page, in one process.

The course's own programs (either ros_shim version) connect to the endpoint unchanged; the
project's APDS connects over ROS 2 (``./apds run --no-sim --mode realtime`` in the same
ROS_DOMAIN_ID). Realtime mode only: an HTTP client cannot take part in lockstep.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
from collections.abc import Sequence
from typing import Any

from apds_ros2 import constants as c
from apds_ros2.record.target import add_record
from apds_ros2.tools.options import (
    CommandLineError,
    add_algorithm,
    add_executor,
    add_foxglove,
    add_scenario,
    add_vehicles,
    at_least,
    check_foxglove,
    check_simulator,
    command_parser,
    exit_guarded,
    positive,
)


def parser(prog: str) -> argparse.ArgumentParser:
    p = command_parser(
        prog, (
            'Run the ECS simulator with the course\'s ros_shim HTTP endpoint and a web page\n'
            'like the course simulator\'s window, in one process, until Ctrl-C.\n\n'
            'Course programs (ros_shim.py, either version) find it at http://localhost:3000\n'
            '(GET / is their start-up probe). The project\'s APDS drives it over ROS 2 from\n'
            'another shell in the same ROS_DOMAIN_ID:  ./apds run --no-sim --mode realtime'),
        (
            'endpoints:\n'
            '  GET  /                      the topic table (topic -> type name)\n'
            '  GET  /<topic>               latest value under every alias of its type\n'
            '  POST /<topic>?<type>=<v>    publish (raw 3.5 / FCFS, or JSON {"id": 3})\n'
            '  GET  /<k>/<topic>, POST ... vehicle k\'s topics (--vehicles N; /<topic>: 1\'s)\n'
            '  GET  /ui/                   the web page (track, AGV, queue, buttons)\n'
            '\ndocs/course-compatibility.md has the protocol, the aliases and the limits.'))
    p.add_argument('--host', default=c.SHIM_HOST,
                   help=f'address to bind (default {c.SHIM_HOST}: this machine only; '
                        '0.0.0.0 opens it to the network)')
    p.add_argument('--port', type=at_least(0, 65535), default=c.SHIM_PORT,
                   help=f'TCP port (default {c.SHIM_PORT}, where course programs look)')
    p.add_argument('--rtf', type=positive, default=c.COURSE_REAL_TIME_FACTOR,
                   help='simulated seconds per wall second (default 2.0, as the course)')
    add_scenario(p, 'interactive', "'interactive' (an empty queue, no end: the course "
                                   'simulator)')
    add_algorithm(p, "the scenario's")
    add_vehicles(p)
    p.add_argument('--seed', type=int, default=0, help='seed of the Add to Q generator')
    p.add_argument('--results', default='',
                   help='write the judge\'s results JSON here when the scenario ends')
    add_executor(p)
    p.add_argument('--duration', type=positive, default=math.inf,
                   help='stop by itself after this many wall seconds (default: run until '
                        'Ctrl-C)')
    add_foxglove(p)
    add_record(p, "the simulator's run (every topic of the graph, the APDS's too)")
    return p


def main(argv: Sequence[str] | None = None, prog: str = 'apds sim') -> int:
    """Run the simulator + endpoint + page; 0 on a clean stop, 2 on a bad option."""
    args = parser(prog).parse_args(list(sys.argv[1:] if argv is None else argv))
    sim_params = {'mode': 'realtime', 'real_time_factor': float(args.rtf),
                  'scenario_file': args.scenario, 'algorithm': args.algorithm,
                  'results_file': args.results, 'seed': args.seed, 'stop_at_end': False,
                  'vehicles': int(args.vehicles)}
    check_simulator(sim_params)
    check_foxglove(args)

    import rclpy
    from rclpy.context import Context
    from rclpy.executors import ExternalShutdownException

    from apds_ros2.ecs.node import EcsSimNode
    from apds_ros2.node_support import make_executor
    from apds_ros2.tools.sim_endpoint import endpoint_nodes, simulator_args

    context = Context()
    rclpy.init(args=simulator_args(prog), context=context)
    nodes: list[Any] = []
    executor = None
    recorder = None
    try:
        if args.record:     # first: it hears the run from its start
            recorder = _recorder(args, context)
            nodes.append(recorder)
        try:     # the endpoint serves the simulator's vehicles (vehicles: /k/<topic>)
            nodes.extend(endpoint_nodes(context, sim_params, port=args.port, host=args.host))
        except OSError as exc:
            raise CommandLineError(f'--port: cannot serve on {args.host}:{args.port}: '
                          f'{exc.strerror or exc} (another simulator running?)') from exc
        sim, shim = nodes[-2:]
        live = _live_view(context, args) if args.foxglove else None
        if live is not None:
            nodes.append(live)
        executor = make_executor(args.executor, context)
        for node in nodes:
            executor.add_node(node)
        _announce(args, shim, sim, live.url if live is not None else '')
        _spin(executor, shim, args.duration)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if recorder is not None and executor is not None:
            from apds_ros2.system.bringup import close_recording
            sims = [n for n in nodes if isinstance(n, EcsSimNode)]
            close_recording(recorder, executor, sims[0] if sims else None)
        if executor is not None:
            executor.shutdown(timeout_sec=1.0)
        for node in reversed(nodes):
            node.destroy_node()
        if context.ok():
            rclpy.shutdown(context=context)
    print('stopped.', flush=True)
    return 0


def _recorder(args: argparse.Namespace, context: Any) -> Any:
    """The recorder of ``--record``, with the description's parameters for this run."""
    from rclpy.parameter import Parameter

    from apds_ros2.system import description as d
    options = d.SystemOptions(mode=c.REALTIME, scenario=args.scenario,
                              algorithm=args.algorithm, real_time_factor=float(args.rtf),
                              record=args.record, vehicles=int(args.vehicles))
    return d.RECORDER.node_class()(context=context, parameter_overrides=[
        Parameter(k, value=v) for k, v in d.parameters(d.RECORDER, options).items()])


def _live_view(context: Any, args: argparse.Namespace) -> Any:
    """The live view node in the simulator's process (--foxglove), or a refusal naming the
    port."""
    from rclpy.parameter import Parameter

    from apds_ros2.live.node import LiveViewNode
    from apds_ros2.system import description as d
    from apds_ros2.system.description import SystemOptions
    values = d.parameters(d.LIVE_VIEW, SystemOptions(
        mode=c.REALTIME, foxglove=True, foxglove_host=args.foxglove_host,
        foxglove_port=args.foxglove_port))
    try:
        return LiveViewNode(context=context, parameter_overrides=[
            Parameter(k, value=v) for k, v in values.items()])
    except OSError as exc:
        raise CommandLineError(f'--foxglove-port: {exc}') from exc


def _announce(args: argparse.Namespace, shim: Any, sim: Any, live_url: str) -> None:
    domain = os.environ.get('ROS_DOMAIN_ID', '0')
    fleet = f', {shim.vehicles} vehicles' if shim.vehicles > 1 else ''
    print(f'ECS simulator, realtime x{args.rtf:g}, scenario {sim.runner.scenario.name!r}, '
          f'{sim.world.algorithm}{fleet}', flush=True)
    print(f'  ros_shim endpoint: {shim.url}   (course programs: ros_shim.py, either version)',
          flush=True)
    if shim.vehicles > 1:
        print(f'  vehicles:          {shim.url}1/<topic> .. {shim.url}{shim.vehicles}/<topic> '
              f'(/<topic>: vehicle 1)', flush=True)
    print(f'  web page:          {shim.url}ui/', flush=True)
    if live_url:
        print(f'  Foxglove:          {live_url}   (Open '
              'connection -> Foxglove WebSocket; docs/foxglove.md)', flush=True)
    print(f'  ROS 2:             ROS_DOMAIN_ID={domain}; the project\'s APDS: '
          f'./apds run --no-sim --mode realtime', flush=True)
    print('waiting for an APDS to drive the AGV... (Ctrl-C stops)', flush=True)


def _spin(executor: Any, shim: Any, duration: float) -> None:
    """Spin until Ctrl-C or ``duration``; say once when an APDS starts driving."""
    from apds_ros2.shim.runtime import spin_until, stop_on_signals
    announced = {'driving': False}

    def watch() -> None:
        if not announced['driving']:
            v = shim.snapshot.ui_state()
            if any(a['vx'] or a['vy'] or a['omega'] for a in v['vehicles']):
                announced['driving'] = True
                print(f'an APDS is driving (t = {v["time"]:.1f} s)', flush=True)
    with stop_on_signals() as stop:
        spin_until(executor, stop, duration, every=watch)


if __name__ == '__main__':
    exit_guarded(main, 'python -m apds_ros2.tools.sim')
