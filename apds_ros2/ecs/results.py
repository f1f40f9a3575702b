"""The judge's figures of a run as stable text: the course's two metrics, and the results JSON
whose bytes the lockstep runs are compared by (the same run gives the same bytes).

Pure; apart from ``world`` so that the rules and the way their record is written down can be
read (and changed) on their own.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable
from typing import TYPE_CHECKING, Any

from apds_ros2.ecs.records import REFUSED

if TYPE_CHECKING:
    from apds_ros2.ecs.world import PackageRecord, World

RESULTS_DECIMALS = 6


def metrics(packages: Iterable[PackageRecord]) -> dict[str, Any]:
    """The course's two metrics over a set of records.

    ``max_lateness`` = max over delivered packages of (drop-off - deadline);
    ``makespan`` = latest drop-off - earliest arrival (over every package requested), the
    spec's total completion time. Both None while nothing is delivered.
    """
    packages = list(packages)
    delivered = [p for p in packages if p.dropped_off is not None]
    earliest = min((p.arrival for p in packages), default=None)
    latest = max((p.dropped_off for p in delivered), default=None)
    return {
        'requested': len(packages),
        'delivered': len(delivered),
        'max_lateness': max((p.lateness for p in delivered), default=None),
        'earliest_arrival': earliest,
        'latest_drop_off': latest,
        'makespan': None if latest is None else latest - earliest,
    }


def rounded(value: Any, decimals: int = RESULTS_DECIMALS) -> Any:
    """Floats rounded (non-finite -> None, -0.0 -> 0.0) throughout a JSON-able structure."""
    if isinstance(value, float):
        if not math.isfinite(value):
            return None
        return round(value, decimals) + 0.0
    if isinstance(value, dict):
        return {k: rounded(v, decimals) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [rounded(v, decimals) for v in value]
    return value


def results_json(results: dict[str, Any]) -> str:
    """The results as stable text: the same run gives the same bytes."""
    return json.dumps(rounded(results), sort_keys=True, indent=1) + '\n'

def world_record(world: World) -> dict[str, Any]:
    """Everything a World's judge recorded, as the results file holds it (docs/simulator.md;
    a fleet's additions: docs/fleet.md)."""
    packages = list(world.packages.values())
    out = {
        **metrics(packages),
        'complete': world.complete,
        'time': world.time,
        'algorithm': world.algorithm,
        'packages': [p.as_dict() for p in packages],
        'displacement': world.v1.judge.as_dict(),
        'lost': world.lost,
        'turn_arounds': sum(v.judge.turn_arounds for v in world.vehicles),
        'refusals': sum(e.kind == REFUSED for e in world.events),
        'events': [e.as_dict() for e in world.events],
        'trace_columns': ['t', 'x', 'y', 'theta', 'e'],
        'trace': [list(row) for row in world.v1.trace],
    }
    if world.fleet is not None:
        out.update(world.fleet.as_dict())
        out['vehicles'] = [{
            'vehicle': v.number, 'start': list(start), 'displacement': v.judge.as_dict(),
            'lost': v.judge.lost, 'turn_arounds': v.judge.turn_arounds,
            'delivered': sum(p.vehicle == v.number and p.dropped_off is not None
                             for p in packages),
            'trace': [list(row) for row in v.trace]}
            for v, start in zip(world.vehicles, world.starts, strict=True)]
    return out
