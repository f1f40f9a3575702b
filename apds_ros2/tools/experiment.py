"""``./apds experiment``: FCFS, EDF and the offline optimum over seeded random workloads
(the computing in apds_ros2/analysis/experiment.py, the drawing in apds_ros2/report/experiment.py).
"""

from __future__ import annotations

import sys
import time
from collections.abc import Sequence
from pathlib import Path

from apds_ros2.analysis.experiment import Settings, run, summarize
from apds_ros2.report import experiment as rendering
from apds_ros2.tools.options import at_least, command_parser, exit_guarded, output_folder


def main(argv: Sequence[str] | None = None, prog: str = './apds experiment') -> int:
    given = sys.argv[1:] if argv is None else list(argv)
    if any(a == '--vehicles' or a.startswith('--vehicles=') for a in given):
        from apds_ros2.tools import fleet_experiment  # the fleet's (docs/fleet.md)
        return fleet_experiment.main(given, prog)
    p = command_parser(prog, (
        'Compare FCFS, EDF and the offline optimum over seeded random workloads: FCFS and '
        'EDF simulated with run_offline, the optimum by branch and bound on the service '
        'model and replayed in the composition. Writes experiment.json, summary.md and '
        'experiment.png (docs/scheduling.md). With --vehicles A..B: the fleet\'s experiment '
        '(./apds experiment --vehicles 1..5 --help).'))
    p.add_argument('--workloads', type=at_least(1), default=40, help='workloads (default 40)')
    p.add_argument('--packages', type=at_least(1), default=8,
                   help='packages per workload (default 8)')
    p.add_argument('--seed', type=int, default=1, help='experiment seed (default 1)')
    p.add_argument('--window', type=at_least(0), default=150,
                   help='arrivals uniform in [0, WINDOW] s (default 150)')
    p.add_argument('--slack-min', type=at_least(0), default=100,
                   help='least deadline - arrival, s (default 100)')
    p.add_argument('--slack-max', type=int, default=700,
                   help='largest deadline - arrival, s (default 700)')
    p.add_argument('--model', choices=('pose', 'table'), default='pose',
                   help="service model of the optimum: 'pose' (exact: legs run through the "
                        "machines, default) or 'table' (per-house constants, fast, approximate)")
    p.add_argument('--out', default='out/experiment',
                   help='output folder (default out/experiment)')
    p.add_argument('--jobs', type=at_least(1, 64), default=2, help='processes (default 2)')
    p.add_argument('--no-plots', action='store_true', help='skip experiment.png')
    args = p.parse_args(argv)
    if args.slack_max < args.slack_min:
        p.error(f'argument --slack-max: must be >= --slack-min ({args.slack_min}), got '
                f'{args.slack_max}')
    output_folder(args.out)
    settings = Settings(workloads=args.workloads, packages=args.packages, seed=args.seed,
                        window=args.window, slack_min=args.slack_min,
                        slack_max=args.slack_max, model=args.model)
    command = ' '.join([prog, *(argv or [])])
    started = time.monotonic()
    doc = run(settings, jobs=args.jobs, progress=True)
    summary = summarize(doc)
    rendering.write(Path(args.out), doc, summary, command, plots=not args.no_plots)
    print()
    print((Path(args.out) / 'summary.md').read_text())
    print(f'wrote {args.out}/experiment.json, summary.md'
          + ('' if args.no_plots else ', experiment.png')
          + f' in {time.monotonic() - started:.0f} s wall')
    return 0 if summary['workloads'] == len(doc['workloads']) else 1


if __name__ == '__main__':
    exit_guarded(main, 'python -m apds_ros2.tools.experiment')
