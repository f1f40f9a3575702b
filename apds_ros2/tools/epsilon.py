"""``./apds epsilon``: why two thresholds, measured (the measuring in
apds_ros2/analysis/epsilon.py, the tables in apds_ros2/report/epsilon.py).
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Sequence
from pathlib import Path

from apds_ros2.agv.machine import TURN_CLOCKS
from apds_ros2.analysis.epsilon import (
    DEFAULT_NOISE,
    DEFAULT_PAIRS,
    drive,
    table1,
)
from apds_ros2.report import epsilon as rendering
from apds_ros2.tools.options import command_parser, exit_guarded, output_folder, positive


def _pair(text: str) -> tuple[float, float]:
    try:
        a, b = (float(x) for x in text.split('/'))
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f'{text!r}: write a pair as EPS1/EPS2') from exc
    if not 0 < a <= b:
        raise argparse.ArgumentTypeError(f'{text!r}: need 0 < eps1 <= eps2')
    return a, b


def parse_pairs(text: str) -> list[tuple[float, float]]:
    pairs = [_pair(p) for p in text.split(',') if p.strip()]
    if not pairs:
        raise argparse.ArgumentTypeError(f'{text!r}: name at least one EPS1/EPS2 pair')
    return pairs


def parse_levels(text: str) -> list[float]:
    try:
        levels = [float(x) for x in text.split(',') if x.strip()]
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f'{text!r}: comma-separated feet') from exc
    if not levels or not all(0 <= x < math.inf for x in levels):
        raise argparse.ArgumentTypeError(f'{text!r}: need noise levels >= 0')
    return levels


def main(argv: Sequence[str] | None = None, prog: str = './apds epsilon') -> int:
    p = command_parser(prog, (
        'The report question "what is the purpose of having both thresholds eps1 and eps2?" '
        'measured: drive the AGV alone on the course track for --duration seconds with each '
        'threshold pair (the spec\'s 7/10 ft and eps1 = eps2) and each sensor-noise level, '
        'and count the switches between straight/left/right, the chatter (a mode held 0.2 s '
        'or less), the largest |e| and the lap time; with --table1 also run Table 1 through '
        'the whole composition with each pair. Prints a table; writes epsilon.json and '
        'epsilon.md to --out.'))
    p.add_argument('--pairs', type=parse_pairs, default=list(DEFAULT_PAIRS),
                   help='comma-separated EPS1/EPS2 pairs in ft (default 7/10,10/10,7/7)')
    p.add_argument('--noise', type=parse_levels, default=list(DEFAULT_NOISE),
                   help='comma-separated standard deviations (ft) of the noise on the e the '
                        'AGV reads (default 0,0.5,1)')
    p.add_argument('--seed', type=int, default=0, help='seed of the noise (default 0)')
    p.add_argument('--duration', type=positive, default=600.0,
                   help='seconds of driving (default 600)')
    p.add_argument('--turn-clock', choices=TURN_CLOCKS, default='state',
                   help="t of the turn speed 30/(1+e^-(t-5)): since entering the turn "
                        "('state', default) or since the start ('run')")
    p.add_argument('--table1', action='store_true',
                   help='also run Table 1 (FCFS) through the composition with each pair')
    p.add_argument('--out', default='out/epsilon', help='output folder (default out/epsilon)')
    args = p.parse_args(argv)
    output_folder(args.out)
    rows = [drive(a, b, args.duration, args.turn_clock, noise=sigma, seed=args.seed)
            for sigma in args.noise for a, b in args.pairs]
    extra = [table1(a, b, turn_clock=args.turn_clock) for a, b in args.pairs] \
        if args.table1 else []
    command = ' '.join([prog, *(argv or [])])
    print(rendering.text_table(rows, extra), end='')
    out = Path(args.out)
    rendering.write(out, {'command': command, 'drive': rows, 'table1': extra})
    print(f'wrote {out / "epsilon.json"} and {out / "epsilon.md"}')
    return 0


if __name__ == '__main__':
    exit_guarded(main, 'python -m apds_ros2.tools.epsilon')
