"""Table 1 under each AGV controller and each of the DS's way-round rules, with the turn-arounds
of every run, and the same with instant turn-arounds: where a makespan difference between
FCFS and EDF comes from (docs/scheduling.md, "Which way round"; the report says it too).

Every run is the pure composition (``Composition(...).run()``, byte-identical to the lockstep
ROS graph: ``./apds demo --controller C --direction-rule R`` gives the same numbers). Instant
turn-arounds: the AGV turns at pi per control step (10 pi rad/s), so a turn-around takes one
tick, and the DS reckons it at that rate too.

    python -m apds_ros2.analysis.ways
"""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Sequence
from typing import Any

from apds_ros2 import constants as c
from apds_ros2.agv.controllers import NAMES as CONTROLLERS
from apds_ros2.agv.machine import AgvParams
from apds_ros2.delivery.machine import DIRECTION_RULES, DsParams
from apds_ros2.system.composition import Composition, OfflineOptions

INSTANT_RATE = math.pi / c.CONTROL_PERIOD_S    # rad/s: half a turn in one control step


def run(controller: str, rule: str, algorithm: str, instant: bool = False) -> dict[str, Any]:
    """One Table 1 run: its metrics and turn-arounds."""
    rate = INSTANT_RATE if instant else DsParams.turn_around_rate
    r = Composition(OfflineOptions(
        algorithm=algorithm, controller=controller, agv=AgvParams(turn_around_rate=rate),
        ds=DsParams(direction_rule=rule, turn_around_rate=rate))).run()
    return {'controller': controller, 'rule': rule, 'algorithm': algorithm,
            'instant': instant, 'end': r['end']['reason'], 'max_lateness': r['max_lateness'],
            'makespan': r['makespan'], 'turn_arounds': r['turn_arounds']}


def grid(algorithms: Sequence[str] = c.ALGORITHMS) -> list[dict[str, Any]]:
    """Every controller x rule x algorithm, then with instant turn-arounds."""
    return [run(ctl, rule, alg, instant) for instant in (False, True)
            for ctl in CONTROLLERS for rule in DIRECTION_RULES for alg in algorithms]


def command(row: dict[str, Any]) -> str:
    """The command that gives a cell (instant turn-arounds have none but this module)."""
    if row['instant']:
        return '`python -m apds_ros2.analysis.ways`'
    return (f'`./apds demo --controller {row["controller"]} --direction-rule '
            f'{row["rule"]}`')


def markdown(rows: Sequence[dict[str, Any]]) -> str:
    """The grid as a table: one row per controller, rule and turn-around speed."""
    algs = list(dict.fromkeys(r['algorithm'] for r in rows))
    head = ['controller', 'way-round rule', 'turn-arounds take']
    for a in algs:
        head += [f'{a} max lateness (s)', f'{a} makespan (s)', f'{a} turn-arounds']
    lines = ['| ' + ' | '.join([*head, 'command']) + ' |', '|' + '---|' * (len(head) + 1)]
    keys = list(dict.fromkeys((r['instant'], r['controller'], r['rule']) for r in rows))
    for instant, ctl, rule in keys:
        cells = [ctl, rule, '1 tick' if instant else '8 s']
        mine = {r['algorithm']: r for r in rows
                if (r['instant'], r['controller'], r['rule']) == (instant, ctl, rule)}
        for a in algs:
            r = mine[a]
            cells += [f'{r["max_lateness"]:.1f}', f'{r["makespan"]:.1f}', str(r['turn_arounds'])]
        lines.append('| ' + ' | '.join([*cells, command(mine[algs[0]])]) + ' |')
    return '\n'.join(lines) + '\n'


def main(argv: Sequence[str] | None = None) -> int:
    """Print the grid (docs/scheduling.md's table)."""
    argparse.ArgumentParser(prog='python -m apds_ros2.analysis.ways', description=(
        'Table 1 under each controller and way-round rule, with the turn-arounds of each run, '
        'and with instant turn-arounds (docs/scheduling.md).')).parse_args(argv)
    print(markdown(grid()), end='')
    return 0


if __name__ == '__main__':
    sys.exit(main())
