"""Issue 16's first rule: the fleet changes nothing of the one-vehicle system. The results of
every shipped scenario under both algorithms, run by the pure composition, are the same bytes
as before the fleet existed (sha256 recorded at b19103e in test/data/one_vehicle_golden.json;
the lockstep simulator's files equal the composition's, test/system/test_composition.py, and
the demo's own files are checked by test/replay/test_demo_bags.py)."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import pytest

from apds_ros2.ecs.results import results_json
from apds_ros2.system.composition import OfflineOptions
from apds_ros2.system.offline import run_offline

pytestmark = pytest.mark.unit

GOLDEN = json.loads((Path(__file__).parents[1] / 'data' / 'one_vehicle_golden.json').read_text())


@pytest.mark.parametrize('key', sorted(GOLDEN['offline']))
def test_results_are_the_bytes_of_before(key: str) -> None:
    scenario, algorithm = key.split('/')
    results = run_offline(OfflineOptions(scenario=scenario, algorithm=algorithm))
    digest = hashlib.sha256(results_json(results).encode()).hexdigest()
    assert digest == GOLDEN['offline'][key], f'{key}: the one-vehicle results changed'
