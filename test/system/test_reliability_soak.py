"""Exactly once: soaks of random packages audited at every step (apds_ros2/tools/soak.py),
offline on the pure composition and over the real ROS graph, and the algorithm switched 100
times in a run. The long soak is a command of its own: ``./apds soak --packages 1000``."""

from __future__ import annotations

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
    assert f['steps_audited'] >= f['steps'] - 1 and f['switches'] > 10
    assert f['refusals'] == 0


@pytest.mark.unit
def test_the_audit_catches_a_lost_and_a_doubled_package():
    """The audit itself: a package that leaves the queue undelivered, a second delivery."""
    a = soak.Audit()
    for kind, pid in ((w.ARRIVED, 1), (w.ARRIVED, 2), (w.PICKED_UP, 1)):
        a.take(kind, pid)
    a.check([1, 2], 1)
    with pytest.raises(soak.AuditError, match=r'lost \[2\]'):
        a.check([1], 1)
    with pytest.raises(soak.AuditError, match='carries 2'):
        a.check([1, 2], 2)
    a.take(w.DELIVERED, 1)
    with pytest.raises(soak.AuditError, match='delivered twice'):
        a.take(w.DELIVERED, 1)
    with pytest.raises(soak.AuditError, match='never picked up'):
        a.take(w.DELIVERED, 2)
    with pytest.raises(soak.AuditError, match=r'lost \[2\]'):
        a.final(2)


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
    books audited at every step by a lockstep participant; every package delivered exactly
    once, and the run is the offline composition's, number for number."""
    scenario = hundred_switches()
    f = soak.run_ros(scenario, context=context, timeout=240.0)
    assert f['requested'] == f['delivered'] == 12
    assert f['lost'] == f['duplicates'] == 0
    assert f['steps_audited'] >= f['steps'] - 1
    assert f['switches_done'] == 100, 'every switch carried out by the lifecycle manager'
    assert f['recoveries'] == 0 and f['lockstep_dropped'] == []
    assert results_equal(f['results'], run_offline(OfflineOptions(scenario=scenario)))
