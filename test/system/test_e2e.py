"""The spec's five test cases, end to end: the ECS simulator and the APDS nodes over real DDS
in lockstep time, judged from the simulator's own records (its results)."""

from __future__ import annotations

import math
from pathlib import Path

import pytest
import yaml
from rclpy.node import Node
from rclpy.parameter import Parameter

from apds_interfaces.msg import AgvCommand
from apds_ros2 import constants as c
from apds_ros2.agv.node import AgvNode
from apds_ros2.ecs.node import EcsSimNode
from apds_ros2.lockstep.participant import LockstepParticipant
from apds_ros2.qos import qos_for
from apds_ros2.system.bringup import ApdsSystem, RunOptions
from apds_ros2.system.offline import OfflineOptions, results_equal, run_offline
from apds_ros2.track.geometry import default_track

pytestmark = pytest.mark.system

TRACK = default_track()
HOUSES = {n: (p.x, p.y) for n, p in TRACK.houses.items()}
PICKUP = (TRACK.pickup.x, TRACK.pickup.y)


def scenario(tmp_path: Path, requests: list[dict], max_time: float = 1500.0,
             all_delivered: bool = True, name: str = 'test') -> str:
    path = tmp_path / f'{name}.yaml'
    path.write_text(yaml.safe_dump({
        'name': name, 'algorithm': 'FCFS',
        'end': {'all_delivered': all_delivered, 'max_time': max_time},
        'requests': requests}))
    return str(path)


def run_system(context, scenario_file: str, algorithm: str) -> dict:
    system = ApdsSystem(RunOptions(scenario=scenario_file, algorithm=algorithm,
                                   executor='events', timeout=240.0), context)
    try:
        return system.run()
    finally:
        system.close()


def at(results: dict, t: float) -> list[float]:
    """The trace row (t, x, y, theta, e) at time t."""
    rows = results['trace']
    return min(rows, key=lambda r: abs(r[0] - t))


def dist(a, b) -> float:
    return math.hypot(a[0] - b[0], a[1] - b[1])


def delivered_events(results: dict) -> list[int]:
    return [e['package_id'] for e in results['events'] if e['kind'] == 'delivered']


def check_delivery(results: dict, package: dict) -> None:
    """Stopped within 45 ft of the right house, for delivery_time, before the drop-off."""
    house = HOUSES[package['house']]
    drop = package['dropped_off']
    assert drop is not None, f'package {package["id"]} not delivered'
    row = at(results, drop)
    assert dist(row[1:3], house) <= c.ARRIVAL_RADIUS_FT
    still = [r for r in results['trace'] if drop - package['delivery_time'] <= r[0] <= drop]
    assert still and all(dist(r[1:3], row[1:3]) < 1e-6 for r in still), 'moved while delivering'


# --- 1. the AGV drives around the track ------------------------------------------------------
class Driver(Node):
    """A lockstep participant that tells the AGV to start once, like the DS would."""

    def __init__(self, context) -> None:
        super().__init__('driver', context=context)
        self.pub = self.create_publisher(AgvCommand, c.CMD, qos_for(c.CMD))
        self.gate = LockstepParticipant(self, lockstep=True, on_step=self.step)
        self.gate.join()

    def step(self, k: int, t: float) -> None:
        if k == 0:
            self.gate.publish(self.pub, AgvCommand(action=AgvCommand.ACTION_START, seq=1))


def test_case_1_agv_drives_around_the_track(context, spinning, tmp_path):
    sim = EcsSimNode(context=context, parameter_overrides=[
        Parameter('scenario_file', value=scenario(tmp_path, [], max_time=150.0,
                                                  all_delivered=False)),
        Parameter('lockstep_participants', value=['agv', 'driver'])])
    agv = AgvNode(context=context, parameter_overrides=[Parameter('lockstep', value=True)])
    spinning.add(sim, agv)
    agv.trigger_configure()
    agv.trigger_activate()
    spinning.add(Driver(context))
    assert sim.wait_finished(timeout=120), 'the lockstep run did not finish'
    results = sim.results()
    travelled, last, backwards = 0.0, None, 0.0
    for _, x, y, _, _ in results['trace']:
        s = TRACK.project(x, y).s
        if last is not None:
            ds = (s - last + TRACK.length / 2) % TRACK.length - TRACK.length / 2
            travelled += ds
            backwards = max(backwards, -ds)
        last = s
    assert travelled > TRACK.length, f'only {travelled:.0f} ft of {TRACK.length:.0f} ft in 150 s'
    assert backwards < 1.0, 'the AGV went backwards along the track'
    # The spec's controller corrects only beyond eps2 = 10 ft, more than the track's half-width
    # (8.6 ft), and overshoots at the sharpest bend (docs/agv.md measures it): it follows the
    # track if it never strays as far as 4.5 eps2, the radius the spec calls "at" a point.
    assert results['displacement']['max_abs'] < c.ARRIVAL_RADIUS_FT


# --- 2. one package, stopping at the house ---------------------------------------------------
def test_case_2_delivers_one_package(context, tmp_path):
    results = run_system(context, scenario(tmp_path, [
        {'at': 1, 'delivery_time': 3, 'house': 1, 'deadline': 300}]), 'FCFS')
    assert results['complete'] and results['delivered'] == 1
    check_delivery(results, results['packages'][0])
    assert results['refusals'] == 0


# --- 3. one delivered, back to the station for another ---------------------------------------
def test_case_3_returns_to_pickup_for_another(context, tmp_path):
    results = run_system(context, scenario(tmp_path, [
        {'at': 1, 'delivery_time': 2, 'house': 2, 'deadline': 300},
        {'at': 5, 'delivery_time': 2, 'house': 3, 'deadline': 600}]), 'FCFS')
    assert results['complete'] and results['delivered'] == 2
    first, second = sorted(results['packages'], key=lambda p: p['picked_up'])
    assert first['dropped_off'] < second['picked_up']
    assert dist(at(results, second['picked_up'])[1:3], PICKUP) <= c.ARRIVAL_RADIUS_FT
    for p in (first, second):
        check_delivery(results, p)


# --- 4 and 5. several packages under FCFS and under EDF -------------------------------------
MANY = [  # all waiting by the time the first delivery ends; deadlines against arrival order
    {'at': 1, 'delivery_time': 1, 'house': 1, 'deadline': 900},
    {'at': 2, 'delivery_time': 2, 'house': 3, 'deadline': 700},
    {'at': 3, 'delivery_time': 1, 'house': 2, 'deadline': 300},
    {'at': 4, 'delivery_time': 2, 'house': 1, 'deadline': 500},
]


def expected_order(packages: list[dict], algorithm: str) -> list[int]:
    """Non-preemptive FCFS/EDF replayed on the simulator's own pickup times."""
    waiting = sorted(packages, key=lambda p: p['arrival'])
    order, done = [], set()
    for picked in sorted(p['picked_up'] for p in packages):
        ready = [p for p in waiting if p['arrival'] <= picked and p['id'] not in done]
        key = ((lambda p: (p['arrival'], p['id'])) if algorithm == 'FCFS'
               else (lambda p: (p['deadline'], p['arrival'], p['id'])))
        chosen = min(ready, key=key)
        order.append(chosen['id'])
        done.add(chosen['id'])
    return order


@pytest.mark.parametrize('algorithm', ['FCFS', 'EDF'])
def test_cases_4_5_several_packages_in_policy_order(context, tmp_path, algorithm):
    results = run_system(context, scenario(tmp_path, MANY), algorithm)
    assert results['complete'] and results['delivered'] == len(MANY)
    packages = results['packages']
    actual = [p['id'] for p in sorted(packages, key=lambda p: p['picked_up'])]
    assert actual == expected_order(packages, algorithm)
    by_arrival = [p['id'] for p in sorted(packages, key=lambda p: p['arrival'])]
    if algorithm == 'FCFS':
        assert actual == by_arrival
    else:
        assert actual != by_arrival, 'this workload must tell EDF from FCFS'
    for p in packages:
        assert p['algorithm'] == algorithm
        check_delivery(results, p)


# --- Table 1 under both algorithms -----------------------------------------------------------
@pytest.mark.parametrize('algorithm', ['FCFS', 'EDF'])
def test_table1_every_package_delivered_exactly_once(context, algorithm):
    results = run_system(context, '', algorithm)
    assert results['complete'] and results['requested'] == 8 and results['delivered'] == 8
    ids = sorted(p['id'] for p in results['packages'])
    assert sorted(delivered_events(results)) == ids, 'a package delivered twice or never'
    packages = results['packages']
    assert [p['id'] for p in sorted(packages, key=lambda p: p['picked_up'])] == \
        expected_order(packages, algorithm)
    for p in packages:
        check_delivery(results, p)
    # The pure composition (no ROS) gives the same results, number for number.
    assert results_equal(results, run_offline(OfflineOptions(algorithm=algorithm)))
