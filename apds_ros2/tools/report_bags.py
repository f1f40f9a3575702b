"""``./apds report BAG...``: the demo's report folder rebuilt from bags of runs alone, one bag
per algorithm (the demo's bag-FCFS/ and bag-EDF/, a bag of ``./apds run --record``, of a
graded course program). Each bag's record is checked against its streams first
(apds_ros2/replay); the folder is written beside --out and renamed into place once complete,
so that a refusal leaves nothing (docs/report-from-bags.md).
"""

from __future__ import annotations

import argparse
import os
import shutil
import sys
import time
from collections.abc import Mapping, Sequence
from functools import partial
from pathlib import Path
from typing import TYPE_CHECKING

from apds_ros2.tools.options import CommandLineError, command_parser, exit_guarded

if TYPE_CHECKING:
    from apds_ros2.replay.runs import RecordedRun
    from apds_ros2.system.offline import OfflineOptions


def parser(prog: str) -> argparse.ArgumentParser:
    p = command_parser(
        prog, (
            'Rebuild the report of runs from their rosbag2 bags alone, one bag per algorithm\n'
            "(e.g. ./apds demo's out/demo/bag-FCFS out/demo/bag-EDF): results.json, table.md\n"
            'and table.csv, sim-<ALG>.json, the plots, graph.json and the composition diagram,\n'
            'report.md, and the optimum beside them as the demo computes it. Every number is\n'
            "the simulator's record on /ecs/results, checked against the bag's own streams\n"
            '(events, poses, the package queue) first: a bag that is not a whole bag of this\n'
            'system, or whose record disagrees with what it recorded, is refused.'),
        ('exit status: 0 every run delivered everything, 1 some did not, 2 a refused bag or\n'
         'command line (one line naming it; nothing is written).\n'
         'docs/report-from-bags.md has what is read and checked, and every refusal.'))
    p.add_argument('bags', nargs='+', metavar='BAG', help='a bag folder (metadata.yaml + MCAP)')
    p.add_argument('--out', default='out/report', help='report folder (default out/report)')
    p.add_argument('--optimum', choices=('table', 'exact', 'none'), default='table',
                   help="the optimal schedule beside the runs, as ./apds demo's --optimum "
                        '(none, saying why, for a scenario that is not a shipped one)')
    p.add_argument('--no-plots', action='store_true',
                   help='skip the pictures (plots and diagram)')
    p.add_argument('--force', action='store_true',
                   help='replace --out when it exists and is not empty (refused otherwise)')
    return p


def _say(text: str) -> None:
    print(text, flush=True)


def check_out(out: Path, force: bool, bags: Sequence[str]) -> None:
    """--out is refused, before anything is read, when it is a file, holds a bag given, or
    holds anything without --force."""
    resolved = out.resolve()
    for bag in bags:
        b = Path(bag).resolve()
        if b == resolved or resolved in b.parents:
            raise CommandLineError(f'--out: {out} holds the bag {bag}; write the report '
                                   'elsewhere')
    if out.exists() and not out.is_dir():
        raise CommandLineError(f'--out: {out} is not a folder')
    if out.is_dir() and any(out.iterdir()) and not force:
        raise CommandLineError(f'--out: {out} exists and is not empty; --force replaces it')


def optimum_for(requested: str, runs: Mapping[str, RecordedRun]
                ) -> tuple[str, OfflineOptions | None, str]:
    """The optimum's model and options, from the first run's apds.run as the demo has them;
    'none' and why when the scenario is not a shipped one."""
    from apds_ros2.agv.controllers import NAMES as CONTROLLERS
    from apds_ros2.agv.machine import TURN_CLOCKS
    from apds_ros2.delivery.machine import DIRECTION_RULES
    from apds_ros2.ecs.config import SCENARIO_DIR
    from apds_ros2.replay.runs import shipped_scenario
    from apds_ros2.tools.report_summary import offline_options, optimum_model
    first = next(iter(runs.values()))
    run = first.run
    for key, choices in (('controller', CONTROLLERS), ('turn_clock', TURN_CLOCKS),
                         ('direction_rule', DIRECTION_RULES)):
        if run[key] not in choices:
            raise CommandLineError(f'{first.bag}: custom_data apds.run: {key} {run[key]!r} is '
                                   f'not one of {", ".join(choices)}')
    if requested == 'none':
        return 'none', None, ''
    name = shipped_scenario(str(run['scenario']))
    if name is None:
        return 'none', None, (f'the scenario {run["scenario"]!r} is not a shipped one, and a '
                              "report reads nothing but its bags")
    options = offline_options(str(SCENARIO_DIR / f'{name}.yaml'), run['controller'],
                              run['turn_clock'], run['direction_rule'])
    return optimum_model(requested, run['controller'], run['direction_rule']), options, ''


def beside(out: Path, what: str) -> Path:
    """A new folder of our own next to ``out`` (made with the umask's mode, as --out is)."""
    for n in range(1000):
        path = out.parent / f'.{out.name}.{what}-{os.getpid()}-{n}'
        try:
            path.mkdir()
            return path
        except FileExistsError:
            continue
    raise FileExistsError(f'no free name beside {out}')


def place(folder: Path, out: Path) -> None:
    """The finished ``folder`` renamed to ``out``; an ``out`` already there (empty, or
    replaced with --force) is moved aside first and removed once the new one is in place."""
    old = None
    if out.exists():
        old = beside(out, 'old')
        out.rename(old / out.name)
    folder.rename(out)
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)


def _optimal(by_alg: Mapping[str, Mapping], optimum: str,
             offline: OfflineOptions | None) -> dict | None:
    from apds_ros2.analysis.comparison import optimal_comparison
    try:
        return optimal_comparison(by_alg, optimum, offline)
    except ValueError as exc:          # compare's: the runs are not of one workload
        raise CommandLineError(f'the bags\' runs cannot be compared: {exc}') from exc


def main(argv: Sequence[str] | None = None, prog: str = './apds report') -> int:
    args = parser(prog).parse_args(list(sys.argv[1:] if argv is None else argv))
    started = time.monotonic()
    out = Path(args.out)
    check_out(out, args.force, args.bags)
    from apds_ros2.replay.bag import BagError
    from apds_ros2.replay.runs import load_runs
    try:
        runs = load_runs(args.bags)
    except BagError as exc:
        raise CommandLineError(str(exc)) from exc
    optimum, offline, why = optimum_for(args.optimum, runs)
    by_alg = {alg: run.record for alg, run in runs.items()}
    graph = next((run.graph for run in runs.values() if run.graph is not None), None)
    for alg, run in runs.items():
        _say(f'[{alg}] {run.bag}: {run.record.get("delivered")}/{run.record.get("requested")} '
             f'delivered, sim {run.record["time"]:.1f} s, {run.record["mode"]} mode; the '
             'record agrees with the bag')
    if why:
        _say(f'optimum: none ({why})')
    if graph is None:
        _say('graph: none in the bags (custom_data apds.graph empty); no diagram')
    from apds_ros2.report.build import write_report
    from apds_ros2.tools.report_summary import print_summary
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        folder = beside(out, 'new')
    except OSError as exc:
        raise CommandLineError(f'--out: cannot write beside {out}: '
                               f'{exc.strerror or exc}') from exc
    try:
        for alg, run in runs.items():
            (folder / f'sim-{alg}.json').write_text(run.record_text)
        written = write_report(folder, by_alg, plots=not args.no_plots, graph=graph,
                               optimal=partial(_optimal, by_alg, optimum, offline))
        place(folder, out)
    except BaseException:
        shutil.rmtree(folder, ignore_errors=True)
        raise
    print_summary(out, by_alg, list(runs), optimum, [out / p.name for p in written], started)
    return 0 if all(r.get('complete') for r in by_alg.values()) else 1


if __name__ == '__main__':
    exit_guarded(main, './apds report')
