"""``./apds experiment --vehicles 1..5``: FCFS, EDF and the fleet model's optimum against the
number of vehicles (the computing in apds_ros2/analysis/fleet_experiment.py, the drawing in
apds_ros2/report/fleet_plots.py; docs/fleet.md, "Experiments")."""

from __future__ import annotations

import argparse
import json
import time
from collections.abc import Sequence
from typing import Any

from apds_ros2.analysis import fleet_experiment as fx
from apds_ros2.ecs.world import MAX_VEHICLES
from apds_ros2.report import fleet_plots
from apds_ros2.system.composition import Composition, OfflineOptions
from apds_ros2.tools.options import at_least, command_parser, exit_guarded, output_folder

QUICK = {'workloads': 2, 'packages': 10, 'vehicles': (1, 2)}
PATHS_VEHICLES = 3           # the track picture: Table 1 with this many


def vehicle_range(text: str) -> tuple[int, ...]:
    """--vehicles: A..B or a comma list, each 1..MAX_VEHICLES, ascending, no repeats."""
    try:
        if '..' in text:
            lo, hi = (int(x) for x in text.split('..', 1))
            values = tuple(range(lo, hi + 1))
        else:
            values = tuple(int(x) for x in text.split(',') if x.strip())
    except ValueError:
        values = ()
    if not values or any(not 1 <= v <= MAX_VEHICLES for v in values) or list(values) != sorted(
            set(values)):
        raise argparse.ArgumentTypeError(
            f'{text!r}: write A..B or A,B,C (ascending, each 1..{MAX_VEHICLES}), e.g. 1..5')
    return values


def main(argv: Sequence[str] | None = None, prog: str = './apds experiment') -> int:
    p = command_parser(prog, (
        'The fleet: seeded random workloads run by the composition under FCFS and EDF for '
        'each number of vehicles, and the fleet model\'s optimum (branch and bound with a node '
        'limit). Writes fleet_experiment.json, fleet_experiment.md, fleet_vs_n.png, '
        'fleet_paths.png and timing.json (docs/fleet.md, "Experiments").'))
    p.add_argument('--vehicles', type=vehicle_range, required=True,
                   help='fleet sizes: A..B or A,B,C (e.g. 1..5)')
    p.add_argument('--workloads', type=at_least(1), default=None, help='workloads (default 4)')
    p.add_argument('--packages', type=at_least(1), default=None,
                   help='packages per workload (default 100)')
    p.add_argument('--seed', type=int, default=1, help='experiment seed (default 1)')
    p.add_argument('--window', type=at_least(0), default=0,
                   help=f'arrivals uniform in [0, WINDOW] s (default {fx.WINDOW_PER_PACKAGE} '
                        's per package)')
    p.add_argument('--node-limit', type=at_least(1), default=fx.NODE_LIMIT,
                   help=f'branch and bound prefixes (default {fx.NODE_LIMIT})')
    p.add_argument('--out', default='out/fleet_experiment',
                   help='output folder (default out/fleet_experiment)')
    p.add_argument('--jobs', type=at_least(1, 64), default=2, help='processes (default 2)')
    p.add_argument('--quick', action='store_true',
                   help='2 workloads of 10 packages, N = 1..2 (a smoke test)')
    p.add_argument('--no-plots', action='store_true', help='skip the PNGs')
    args = p.parse_args(argv)
    quick = QUICK if args.quick else {}
    settings = fx.FleetSettings(
        vehicles=quick.get('vehicles', args.vehicles),
        workloads=args.workloads or quick.get('workloads', 4),
        packages=args.packages or quick.get('packages', 100), seed=args.seed,
        window=args.window, node_limit=args.node_limit)
    out = output_folder(args.out)
    command = ' '.join([prog, *(argv or [])])
    started = time.monotonic()

    def show(r: dict[str, Any]) -> None:
        runs = r['policies']
        if not all(b['complete'] for b in runs.values()):
            print(f"N={r['vehicles']} workload {r['index']}: not completed: "
                  + ', '.join(f"{a} {b['end']}" for a, b in runs.items()), flush=True)
            return
        print(f"N={r['vehicles']} workload {r['index']}: makespan FCFS "
              f"{runs['FCFS']['makespan']:.1f} EDF {runs['EDF']['makespan']:.1f}, max lateness "
              f"FCFS {runs['FCFS']['max_lateness']:.1f} EDF {runs['EDF']['max_lateness']:.1f}",
              flush=True)

    doc = fx.run(settings, jobs=args.jobs, progress=show)
    summary = fx.summarize(doc)
    if not doc['records'] or not summary:
        print(f'{prog}: the fleet experiment recorded nothing', flush=True)
        return 1
    paths_of = None
    if not args.no_plots:
        paths_of = Composition(OfflineOptions(scenario='table1',
                                              vehicles=PATHS_VEHICLES)).run()
    fleet_plots.write(out, doc, summary, command, paths_of=paths_of, plots=not args.no_plots)
    (out / 'timing.json').write_text(json.dumps(
        {'wall_s': round(time.monotonic() - started, 1), 'jobs': args.jobs}) + '\n')
    print()
    print((out / 'fleet_experiment.md').read_text())
    print(f'wrote {out}/fleet_experiment.json, fleet_experiment.md'
          + ('' if args.no_plots else ', fleet_vs_n.png, fleet_paths.png')
          + f', timing.json in {time.monotonic() - started:.0f} s wall')
    expected = len(settings.vehicles) * settings.workloads
    return 0 if len(doc['records']) == expected and len(summary) == len(settings.vehicles) else 1


if __name__ == '__main__':
    exit_guarded(main, 'python -m apds_ros2.tools.fleet_experiment')
