"""Exactly once: soaks of random packages audited at every step (apds_ros2/tools/soak.py),
offline on the pure composition and over the real ROS graph, the algorithm switched 100
times in a run and each switch counted where it was carried out, and the command's result
files. The long soak is a command of its own: ``./apds soak --packages 1000``. That the audit
fails on a broken world is test/system/test_soak_books.py."""

from __future__ import annotations

import json
import random
from pathlib import Path

import pytest

from apds_ros2 import constants as c
from apds_ros2.ecs import world as w
from apds_ros2.system.offline import OfflineOptions, results_equal, run_offline
from apds_ros2.tools import soak

ROOT = Path(__file__).resolve().parents[2]

# The bounded form of the long soak (./apds soak --packages 1000, docs/reliability.md).
OFFLINE_PACKAGES = 80


@pytest.mark.system
def test_offline_soak_every_package_delivered_exactly_once():
    f = soak.soak_offline(OFFLINE_PACKAGES, seed=11, mean_gap=60.0, switch_every=45.0)
    assert f['requested'] == f['delivered'] == OFFLINE_PACKAGES
    assert f['lost'] == f['duplicates'] == 0
    assert f['steps_audited'] == f['steps']
    assert f['switches_performed'] == f['switches_planned'] > 10
    assert f['refusals'] == 0


def hundred_switches(packages: int = 12, seed: int = 5) -> dict:
    """Random packages, and FCFS/EDF switched every 10 s: 100 switches in the run."""
    rng = random.Random(seed)
    t, requests = 1.0, []
    for _ in range(packages):
        t += rng.expovariate(1 / 20)
        requests.append({'at': round(t, 1), 'house': rng.choice([1, 2, 3]),
                         'delivery_time': rng.randint(0, 4),
                         'deadline': round(t + rng.randint(50, 1500), 1)})
    switches = [{'at': 5.0 + 10.0 * i, 'algorithm': c.EDF if i % 2 == 0 else c.FCFS}
                for i in range(100)]
    return {'name': 'hundred_switches', 'algorithm': c.FCFS, 'requests': requests,
            'switches': switches, 'end': {'all_delivered': True, 'max_time': 5000}}


@pytest.mark.system
def test_offline_hundred_switches_lose_nothing():
    scenario = hundred_switches()
    r = run_offline(OfflineOptions(scenario=scenario))
    assert r['complete'] and r['delivered'] == 12
    assert r['time'] > 1000.0, 'every switch falls inside the run'
    assert sum(e['kind'] == w.ALGORITHM for e in r['events']) == 100


@pytest.mark.system
def test_ros_soak_hundred_switches_audited_every_step_equals_offline(context):
    """The real graph, lockstep: 12 random packages, the algorithm switched 100 times, the
    books audited at every step by a lockstep participant, the carried package included;
    every package delivered exactly once, every switch carried out at the step the offline
    composition carries it out, and the run is the offline composition's, number for number
    (what ``./apds soak --ros`` compares, and the whole results file too)."""
    scenario = hundred_switches()
    f = soak.ros_against_offline(scenario, timeout=240.0, context=context)
    assert f['requested'] == f['delivered'] == 12
    assert f['lost'] == f['duplicates'] == 0
    assert f['steps_audited'] == f['steps'] == f['offline']['steps_audited']
    assert f['switches_performed'] == f['switches_planned'] == 100
    assert f['switches_done'] == 100, 'and the lifecycle manager counted each'
    assert f['switch_steps'] == f['offline']['switch_steps']
    assert f['recoveries'] == 0 and f['lockstep_dropped'] == []
    assert f['equal_to_offline'] and f['first_difference'] is None
    assert results_equal(f['results'], run_offline(OfflineOptions(scenario=scenario)))


@pytest.mark.unit
def test_the_command_writes_its_figures_through_the_bench_frame(tmp_path, capsys):
    argv = ['--packages', '4', '--gap', '50', '--switch-every', '30', '--out', str(tmp_path)]
    assert soak.main(argv, prog='./apds soak') == 0
    result = json.loads((tmp_path / 'soak_offline.json').read_text())
    assert result['command'] == './apds soak ' + ' '.join(argv)
    figures = {f['figure']: f for f in result['figures']}
    assert all(f['readme'] == 'reliability' for f in figures.values())
    audited = figures['soak offline: steps audited']
    assert audited['value'] == figures['soak offline: steps']['value'] > 0 and audited['met']
    run, = result['runs']
    assert run['steps_audited'] == run['steps'] and run['delivered'] == 4
    assert figures['soak offline: switches performed']['value'] == run['switches_planned'] > 0
    assert (tmp_path / 'soak_offline.md').read_text() in capsys.readouterr().out
