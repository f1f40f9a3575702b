"""The command-line options every command that runs APDS or simulator nodes shares, written
once: ``./apds run``/``demo`` (tools/cli.py), ``./apds sim`` (tools/sim.py) and
``./apds bridge`` (tools/bridge.py) all take them with the same names, choices and defaults.

Nothing here imports rclpy: a parser is built (and ``--help`` answered) before ROS starts.
"""

from __future__ import annotations

import argparse
from typing import Any

from apds_ros2 import constants as c
from apds_ros2.agv.controllers import NAMES as CONTROLLERS
from apds_ros2.agv.controllers import SPEC
from apds_ros2.agv.machine import TURN_CLOCKS
from apds_ros2.delivery.machine import DIRECTION_RULES


def command_parser(prog: str, description: str, epilog: str = '') -> argparse.ArgumentParser:
    """A command's parser whose description and epilog keep their line breaks."""
    return argparse.ArgumentParser(prog=prog, description=description, epilog=epilog or None,
                                   formatter_class=argparse.RawDescriptionHelpFormatter)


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
    p.add_argument('--controller', choices=CONTROLLERS, default=SPEC,
                   help="the AGV's controller: the spec's Fig. 2 machine (default) or the PD "
                        'tracking controller (docs/agv.md)')


def add_node_options(p: argparse.ArgumentParser) -> None:
    """What a process running the APDS nodes is told: the executor, the AGV's options and
    the DS's way-round rule."""
    add_executor(p)
    add_agv_options(p)
    p.add_argument('--direction-rule', choices=DIRECTION_RULES, default=DIRECTION_RULES[0],
                   help="the DS's way round: by the expected time, the turn-around included "
                        f"('{DIRECTION_RULES[0]}', default), or the shorter distance "
                        f"('{DIRECTION_RULES[1]}', the rule before; docs/scheduling.md)")


def ds_overrides(args: argparse.Namespace) -> dict[str, Any]:
    """The DS node's parameters from ``add_node_options``' options."""
    return {'direction_rule': args.direction_rule}


def agv_overrides(args: argparse.Namespace) -> dict[str, Any]:
    """The AGV node's parameters from ``add_agv_options``' options."""
    return {'turn_clock': args.turn_clock, 'controller': args.controller}
