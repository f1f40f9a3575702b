"""The command-line options the commands share, written once, and the one way every command
refuses bad input: ``./apds run``/``demo`` (tools/cli.py), ``./apds sim`` (tools/sim.py),
``./apds bridge`` (tools/bridge.py) and the others all take them with the same names, choices
and defaults, find scenarios by the same lookup (``ecs.config.scenario_path``), and answer a
bad value with one line on stderr naming the option and the problem, and exit status 2
(``guarded``), before anything starts.

Nothing here imports rclpy: a parser is built (and ``--help`` answered) before ROS starts.
"""

from __future__ import annotations

import argparse
import os
import socket
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, NoReturn

from apds_ros2 import constants as c
from apds_ros2.agv.controllers import NAMES as CONTROLLERS
from apds_ros2.agv.machine import TURN_CLOCKS
from apds_ros2.delivery.machine import DIRECTION_RULES
from apds_ros2.ecs.config import ConfigError, scenario_path, shipped_scenarios
from apds_ros2.ecs.scenario import ScenarioError
from apds_ros2.ecs.world import MAX_VEHICLES

USAGE_ERROR = 2                # a command's exit status for a refused command line


class CommandLineError(ValueError):
    """A command-line value a command cannot run with; the text names the option."""


# What a command may raise for bad input: answered by ``guarded`` with one line. A
# ConfigError or ScenarioError names the parameter or the file and field.
REFUSALS = (CommandLineError, ConfigError, ScenarioError)


class CommandParser(argparse.ArgumentParser):
    """argparse, but a refusal is a ``CommandLineError`` (one line, from ``guarded``), not a
    usage block and a SystemExit from inside the parser."""

    def error(self, message: str) -> NoReturn:
        raise CommandLineError(message)


def command_parser(prog: str, description: str = '', epilog: str = '') -> CommandParser:
    """A command's parser whose description and epilog keep their line breaks."""
    return CommandParser(prog=prog, description=description or None, epilog=epilog or None,
                         formatter_class=argparse.RawDescriptionHelpFormatter)


def refuse(prog: str, exc: BaseException) -> int:
    """The one refusal: ``prog: problem`` on one line of stderr; the exit status."""
    text = ' '.join(str(exc).split()) or type(exc).__name__
    print(f'{prog}: {text}', file=sys.stderr, flush=True)
    return USAGE_ERROR


def guarded(main: Callable[[Sequence[str]], int | None], prog: str,
            argv: Sequence[str]) -> int:
    """Run a command's ``main``; a refusal it raises becomes ``refuse``'s line and status 2."""
    try:
        return int(main(list(argv)) or 0)
    except REFUSALS as exc:
        return refuse(prog, exc)


def exit_guarded(main: Callable[..., int | None], prog: str) -> NoReturn:
    """``python -m apds_ros2.tools.X``: ``main`` on sys.argv, refusals as ``guarded``'s."""
    sys.exit(guarded(lambda argv: main(argv, prog=prog), prog, sys.argv[1:]))


# --- option types: each refuses with the problem; argparse adds 'argument --x:' -------------
def scenario_argument(text: str) -> str:
    """--scenario: a shipped scenario's name or a YAML file, as a path (the one lookup)."""
    try:
        return str(scenario_path(text))
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from exc


def _number(text: str, kind: Callable[[str], float], test: Callable[[float], bool],
            wanted: str) -> float:
    try:
        value = kind(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f'{text!r} is not {wanted}') from None
    if not test(value):
        raise argparse.ArgumentTypeError(f'must be {wanted}, got {text}')
    return value


def positive(text: str) -> float:
    """A finite number > 0."""
    return _number(text, float, lambda x: 0 < x < float('inf'), 'a finite number > 0')


def non_negative(text: str) -> float:
    """A finite number >= 0."""
    return _number(text, float, lambda x: 0 <= x < float('inf'), 'a finite number >= 0')


def at_least(low: int, high: int | None = None) -> Callable[[str], int]:
    """An integer ``low`` or more (and at most ``high``)."""
    wanted = f'an integer >= {low}' if high is None else f'an integer {low}..{high}'

    def check(text: str) -> int:
        return int(_number(text, int, lambda x: x >= low and (high is None or x <= high),
                           wanted))
    return check


def kills(text: str) -> list[tuple[float, str]]:
    """--kill: comma-separated TIME:NODE, e.g. 30:ds,75:agv (simulated s)."""
    out = []
    for item in (i.strip() for i in text.split(',') if i.strip()):
        at, sep, name = item.partition(':')
        try:
            t = float(at)
        except ValueError:
            t = -1.0
        if not sep or not name or not 0 <= t < float('inf'):
            raise argparse.ArgumentTypeError(f'{item!r}: write TIME:NODE, e.g. 30:ds')
        out.append((t, name))
    return out


def output_folder(path: str, option: str = '--out') -> Path:
    """The folder a command writes to, made now (a CommandLineError naming ``option`` if it
    cannot be), before the command's work starts."""
    folder = Path(path)
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise CommandLineError(f'{option}: cannot make the folder {path}: '
                               f'{exc.strerror or exc}') from exc
    return folder


def output_file(text: str) -> str:
    """A file a command will write at its end (--json): refused now if it cannot be, so that
    a long run does not end in a traceback."""
    if not text:
        return text
    path = Path(text)
    parent = path.resolve().parent
    if path.is_dir():
        raise argparse.ArgumentTypeError(f'{text} is a folder')
    if not parent.is_dir() or not os.access(parent, os.W_OK | os.X_OK):
        raise argparse.ArgumentTypeError(f'cannot write in {parent}')
    return text


def add_scenario(p: argparse.ArgumentParser, default: str = '',
                 default_is: str = 'Table 1') -> None:
    """--scenario, the same for every command."""
    p.add_argument('--scenario', type=scenario_argument, default=default,
                   help=f'a shipped scenario ({", ".join(shipped_scenarios())}) or a scenario '
                        f'YAML file (docs/simulator.md); default: {default_is}')


def add_vehicles(p: argparse.ArgumentParser) -> None:
    """--vehicles, the same for every command that runs the system (docs/fleet.md)."""
    p.add_argument('--vehicles', type=at_least(1, MAX_VEHICLES), default=0,
                   help='AGVs on the road (default: the scenario\'s, 1 unless it says: the '
                        'course\'s one AGV); 2 or more: a fleet, docs/fleet.md')


def add_executor(p: argparse.ArgumentParser) -> None:
    p.add_argument('--executor', choices=c.EXECUTORS, default=c.EVENTS_EXECUTOR,
                   help="rclpy executor spinning the nodes: 'events' (default: "
                        "rclpy.experimental.EventsExecutor, ~4x faster here) or 'single'")


def add_algorithm(p: argparse.ArgumentParser, default_is: str) -> None:
    """``--algorithm``, empty by default; ``default_is`` says what empty means."""
    p.add_argument('--algorithm', choices=c.ALGORITHMS, default='',
                   help=f'initial scheduling algorithm (default: {default_is})')


def add_agv_options(p: argparse.ArgumentParser) -> None:
    """The AGV's controller and turn clock (``agv_overrides`` turns them into parameters)."""
    p.add_argument('--turn-clock', choices=TURN_CLOCKS, default=TURN_CLOCKS[0],
                   help="t in the AGV's turn speed 30/(1+e^-(t-5)): since entering the turn "
                        f"('{TURN_CLOCKS[0]}', default) or since the run started "
                        f"('{TURN_CLOCKS[1]}')")
    p.add_argument('--controller', choices=CONTROLLERS, default=None,
                   help="the AGV's controller: the spec's Fig. 2 machine (default for one "
                        "AGV) or the PD tracking controller (docs/agv.md; a fleet's default, "
                        'docs/fleet.md)')


def add_node_options(p: argparse.ArgumentParser) -> None:
    """What a process running the APDS nodes is told: the executor, the AGV's options and
    the DS's way-round rule."""
    add_executor(p)
    add_agv_options(p)
    p.add_argument('--direction-rule', choices=DIRECTION_RULES, default=DIRECTION_RULES[0],
                   help="the DS's way round: by the expected time, the turn-around included "
                        f"('{DIRECTION_RULES[0]}', default), or the shorter distance "
                        f"('{DIRECTION_RULES[1]}', the rule before; docs/scheduling.md)")


def add_foxglove(p: argparse.ArgumentParser) -> None:
    """--foxglove and where it serves (docs/foxglove.md); ``check_foxglove`` refuses."""
    p.add_argument('--foxglove', action='store_true',
                   help='serve the live view in Foxglove (realtime mode only): Open connection '
                        f'-> Foxglove WebSocket -> ws://{c.LIVE_VIEW_HOST}:{c.LIVE_VIEW_PORT}')
    p.add_argument('--foxglove-host', default=c.LIVE_VIEW_HOST,
                   help=f'address the live view binds (default {c.LIVE_VIEW_HOST}: this machine '
                        'only; 0.0.0.0 opens it to the network)')
    p.add_argument('--foxglove-port', type=at_least(0, 65535), default=c.LIVE_VIEW_PORT,
                   help=f'TCP port of the live view (default {c.LIVE_VIEW_PORT}; 0: any free)')


def check_foxglove(args: argparse.Namespace, mode: str = c.REALTIME) -> None:
    """--foxglove refused before anything starts: in lockstep (a run over in seconds of wall
    time is no live view), or on a port another server holds."""
    if not args.foxglove:
        return
    if mode == c.LOCKSTEP:
        raise CommandLineError(
            '--foxglove: the live view needs --mode realtime; a lockstep run is over in '
            'seconds of wall time (Table 1 in ~10 s), too fast to watch: watch a realtime run, '
            'or record the run and open the bag in Foxglove')
    if args.foxglove_port == 0:
        return
    with socket.socket(socket.AF_INET6 if ':' in args.foxglove_host else socket.AF_INET) as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)   # as the server binds
        try:
            s.bind((args.foxglove_host, args.foxglove_port))
        except OSError as exc:
            raise CommandLineError(
                f'--foxglove-port: cannot serve the live view on {args.foxglove_host}:'
                f'{args.foxglove_port}: {exc.strerror or exc} (another live view running? '
                'choose another --foxglove-port)') from exc


def foxglove_options(args: argparse.Namespace) -> dict[str, Any]:
    """SystemOptions' live-view fields from ``add_foxglove``'s options."""
    return {'foxglove': args.foxglove, 'foxglove_host': args.foxglove_host,
            'foxglove_port': args.foxglove_port}


def ds_overrides(args: argparse.Namespace) -> dict[str, Any]:
    """The DS node's parameters from ``add_node_options``' options."""
    return {'direction_rule': args.direction_rule}


def agv_overrides(args: argparse.Namespace) -> dict[str, Any]:
    """The AGV node's parameters from ``add_agv_options``' options."""
    return {'turn_clock': args.turn_clock,
            **({'controller': args.controller} if args.controller else {})}


# The simulator's parameters the commands set from an option (ecs/config.py PARAMETERS).
PARAMETER_OPTIONS = {'real_time_factor': '--rtf', 'scenario_file': '--scenario',
                     'results_file': '--results', 'algorithm': '--algorithm', 'mode': '--mode',
                     'seed': '--seed', 'vehicles': '--vehicles'}


def check_simulator(overrides: dict[str, Any], options: dict[str, str] | None = None) -> None:
    """What the simulator node would refuse at its start (its parameters, the track, the
    scenario and a fleet's start poses), refused now, before anything starts, naming the
    option that set it (``options``: parameter -> option, over PARAMETER_OPTIONS)."""
    from apds_ros2.ecs.config import PARAMETERS, checked_config
    from apds_ros2.ecs.scenario import load_inputs, vehicle_poses, with_vehicles
    names = {**PARAMETER_OPTIONS, **(options or {})}
    values = {name: default for name, default, _ in PARAMETERS}
    values.update(overrides)
    try:
        cfg = checked_config(values)
        track, scenario = load_inputs(cfg)
    except ScenarioError as exc:
        raise CommandLineError(f'{names["scenario_file"]}: {exc}') from exc
    except ConfigError as exc:
        text = str(exc)
        for name, option in names.items():
            if text.startswith(f"parameter '{name}': "):
                raise CommandLineError(f'{option}: {text.split(": ", 1)[1]}') from exc
        raise
    try:
        vehicle_poses(with_vehicles(scenario, cfg.vehicles), track,
                      safety_distance=cfg.safety_distance)
    except ScenarioError as exc:
        option = names['vehicles'] if cfg.vehicles else names['scenario_file']
        raise CommandLineError(f'{option}: {exc}') from exc
