"""What ``./apds demo`` and ``./apds report`` share around the report folder: the options the
optimum is computed with, and the summary printed once the folder is written (Table 1, the
latest drop-off, the optimum, the files), so that the two say the same things the same way."""

from __future__ import annotations

import json
import time
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from apds_ros2.system.offline import OfflineOptions


def _say(text: str) -> None:
    print(text, flush=True)


def optimum_model(requested: str, controller: str, direction_rule: str) -> str:
    """The optimum's model: 'table' only for the runs it was measured on (the spec's
    controller, the DS's default way-round rule), else the exact model."""
    from apds_ros2.agv.controllers import SPEC
    from apds_ros2.delivery.machine import DsParams
    if requested == 'table' and (controller != SPEC
                                 or direction_rule != DsParams.direction_rule):
        return 'exact'
    return requested


def offline_options(scenario: str, controller: str, turn_clock: str,
                    direction_rule: str) -> OfflineOptions:
    """The offline runs' options for the optimum, as the system runs were made."""
    from apds_ros2.agv.machine import AgvParams
    from apds_ros2.delivery.machine import DsParams
    from apds_ros2.system.offline import OfflineOptions
    return OfflineOptions(scenario=scenario, controller=controller,
                          agv=AgvParams(turn_clock=turn_clock),
                          ds=DsParams(direction_rule=direction_rule))


def print_summary(out: Path, by_alg: Mapping[str, Mapping[str, Any]],
                  algorithms: Sequence[str], optimum: str, written: Iterable[Path],
                  started: float) -> None:
    """Table 1, the latest drop-off, the optimum results.json holds, and every file of the
    folder written (with the sim-<ALG>.json records in it), after ``started`` (monotonic)."""
    from apds_ros2.report import table
    _say('')
    _say(table.text(by_alg, algorithms).rstrip())
    latest = [(r['latest_drop_off'], alg) for alg, r in by_alg.items()
              if r['latest_drop_off'] is not None]
    if latest:
        t, alg = max(latest)
        _say(f'latest drop-off: {t:.1f} s ({alg})')
    optimal = json.loads((out / 'results.json').read_text()).get('optimal', {})
    best = optimal.get('OPTIMAL')
    if isinstance(best, dict) and isinstance(best.get('simulated'), dict):
        note = (' (approximate: --optimum exact for the true optimum)'
                if optimum == 'table' else '')
        _say(f'optimum on the {optimal.get("model")} model{note}, replayed in the simulator: '
             f'order {best.get("order")}, max lateness '
             f'{best["simulated"].get("max_lateness")} s, makespan '
             f'{best["simulated"].get("makespan")} s')
    _say('')
    sims = [out / f'sim-{alg}.json' for alg in algorithms if (out / f'sim-{alg}.json').is_file()]
    _say(f'report: {out}/report.md; files written ({time.monotonic() - started:.1f} s wall):')
    for path in sorted(set([*written, *sims]), key=lambda q: q.name):
        _say(f'  {path}')
