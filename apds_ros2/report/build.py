"""The demo's report folder: results.json, the table as Markdown and CSV, and the plots."""

from __future__ import annotations

import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from apds_ros2.ecs.world import rounded
from apds_ros2.report import table

PACKAGE_FIELDS = ('id', 'house', 'arrival', 'deadline', 'delivery_time', 'picked_up',
                  'dropped_off', 'lateness')


def summary(results: Mapping[str, Any]) -> dict[str, Any]:
    """The per-algorithm part of results.json."""
    return {
        'packages': [{k: p[k] for k in PACKAGE_FIELDS} for p in
                     sorted(results['packages'], key=lambda p: (p['arrival'], p['id']))],
        'max_lateness': results['max_lateness'],
        'makespan': results['makespan'],
        'latest_drop_off': results['latest_drop_off'],
        'earliest_arrival': results['earliest_arrival'],
        'complete': results['complete'],
        'sim_time': results['time'],
        'max_abs_displacement': results['displacement']['max_abs'],
    }


def write_report(out: Path, by_algorithm: Mapping[str, Mapping[str, Any]],
                 plots: bool = True) -> list[Path]:
    """Write the report files; returns their paths."""
    out.mkdir(parents=True, exist_ok=True)
    written = []
    doc = {alg: summary(r) for alg, r in by_algorithm.items()}
    (out / 'results.json').write_text(json.dumps(rounded(doc), indent=1, sort_keys=True) + '\n')
    (out / 'table.md').write_text(table.markdown(by_algorithm))
    (out / 'table.csv').write_text(table.csv_text(by_algorithm))
    written += [out / 'results.json', out / 'table.md', out / 'table.csv']
    return written
