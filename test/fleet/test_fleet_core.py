"""The fleet's rules (issue 16): the World's per-vehicle pickup and drop-off, the judge's
safety distance and stall, the traffic rule's holds and start poses, the scenario's
`vehicles`/`starts`, the fleet SS machine's dispatch, recovery and hand-over, and whole
fleets of 2 and 3 vehicles on every shipped scenario: nobody too close, nothing stalled."""

from __future__ import annotations

import itertools
import math

import pytest

from apds_ros2 import constants as c
from apds_ros2.delivery.machine import Phase
from apds_ros2.ecs.config import shipped_scenarios
from apds_ros2.ecs.results import results_json
from apds_ros2.ecs.scenario import (
    ScenarioError,
    ScenarioRunner,
    parse_scenario,
    vehicle_poses,
)
from apds_ros2.ecs.world import STALLED, World
from apds_ros2.fleet import traffic
from apds_ros2.fleet.traffic import TrafficParams
from apds_ros2.package import Package
from apds_ros2.scheduler.fleet import FleetSchedulerMachine
from apds_ros2.scheduler.machine import DsView, SsInputs, SsSnapshot
from apds_ros2.system.composition import Composition, OfflineOptions
from apds_ros2.track.geometry import default_track

pytestmark = pytest.mark.unit

TRACK = default_track()
PARAMS = TrafficParams()


def two() -> World:
    return World(TRACK, poses=traffic.start_poses(TRACK, 2, None, PARAMS))


def put(w: World, vehicle: int, x: float, y: float) -> None:
    v = w.vehicle(vehicle)
    v.x, v.y, v.hint = x, y, None


def place(s: float) -> tuple[float, float, float, float]:
    """A pose on the centreline at arc length s, facing the flow, as the ECS publishes it."""
    x, y = TRACK.point_at(s)
    return (x, y, TRACK.heading_at(s, traffic.flow(TRACK)), s % TRACK.length)


# --- the World: pickup and drop-off per vehicle ----------------------------------------------
def test_pickup_and_deliver_per_vehicle():
    w = two()
    a = w.add_request(2, 1.0, 500.0).package_id
    b = w.add_request(3, 0.0, 500.0).package_id
    assert w.pickup(a, vehicle=1).accepted
    assert w.packages[a].vehicle == 1 and w.vehicle(1).carried == a
    # vehicle 1 carries at most one
    refused = w.pickup(b, vehicle=1)
    assert not refused.accepted and f'already carries package {a}' in refused.reason
    # vehicle 2 starts behind the station: too far, then brought there by hand
    assert 'ft from the pickup station' in w.pickup(b, vehicle=2).reason
    put(w, 2, TRACK.pickup.x, TRACK.pickup.y)
    # a package picked by vehicle 1 cannot be picked by vehicle 2
    taken = w.pickup(a, vehicle=2)
    assert not taken.accepted and 'already picked up' in taken.reason
    assert w.packages[a].vehicle == 1 and w.vehicle(2).carried is None
    assert w.pickup(b, vehicle=2).accepted and w.packages[b].vehicle == 2
    # drop-off: only the vehicle that carries it, at the house, after the delivery time
    house = TRACK.houses[2]
    put(w, 1, house.x, house.y)
    not_on = w.deliver(a, vehicle=2)
    assert not not_on.accepted and f'not on vehicle 2 (it carries package {b})' in not_on.reason
    w.advance(1.0)                        # standing still: no velocity was ever commanded
    assert w.deliver(a, vehicle=1).accepted
    assert w.packages[a].dropped_off == 1.0 and w.vehicle(1).carried is None
    assert w.results()['vehicles'][0]['delivered'] == 1


@pytest.mark.parametrize('number', [0, 3, -1, True, 'one'])
def test_an_unknown_vehicle_is_refused_and_nothing_changes(number):
    w = two()
    pid = w.add_request(1, 1.0, 500.0).package_id
    version, events = w.queue_version, len(w.events)
    for decision in (w.pickup(pid, vehicle=number), w.deliver(pid, vehicle=number),
                     w.set_velocity(1.0, 0.0, 0.0, vehicle=number)):
        assert not decision.accepted
        assert 'unknown vehicle' in decision.reason and '(vehicles: 1..2)' in decision.reason
    assert w.queue_version == version
    assert w.packages[pid].picked_up is None and w.packages[pid].vehicle is None
    assert all(v.carried is None and not v.moving for v in w.vehicles)
    assert [e.kind for e in w.events[events:]] == ['refused'] * 3


# --- the judge --------------------------------------------------------------------------------
def test_a_safety_violation_counts_once_per_approach():
    w = World(TRACK, poses=[(0.0, 0.0, 0.0), (100.0, 0.0, 0.0)], safety_distance=20.0)
    w.advance(0.1)
    assert w.results()['safety_violations'] == 0
    put(w, 2, 10.0, 0.0)                  # close
    for _ in range(3):
        w.advance(0.1)
    assert w.results()['safety_violations'] == 1
    assert w.results()['min_separation'] == pytest.approx(10.0)
    put(w, 2, 50.0, 0.0)                  # apart again
    w.advance(0.1)
    put(w, 2, 5.0, 0.0)                   # a second approach
    w.advance(0.1)
    r = w.results()
    assert r['safety_violations'] == 2 and r['min_separation'] == pytest.approx(5.0)
    assert [e.vehicle for e in w.events if e.kind == 'safety_violation'] == [1, 1]


def test_a_stall_is_declared_after_stall_after_and_ends_the_run():
    scenario = parse_scenario({'vehicles': 2, 'end': {'max_time': 1000},
                               'requests': [{'at': 0, 'house': 1, 'delivery_time': 1,
                                             'deadline': 900}]})
    w = World(TRACK, poses=vehicle_poses(scenario, TRACK), stall_after=5.0)
    runner = ScenarioRunner(scenario, w)
    runner.apply_due(0.0)
    for k in range(1, 50):               # 4.9 s: packages wait, nobody moves
        w.advance(0.1, now=k * 0.1)
    assert w.stalled is None and runner.ended(w.time) is None
    w.advance(0.1, now=5.0)
    assert w.stalled == {'time': 5.0, 'since': 0.0} and w.results()['stalls'] == 1
    assert runner.ended(w.time) == STALLED
    w.advance(0.1, now=5.1)
    assert w.results()['stalls'] == 1     # declared once


def test_no_stall_without_waiting_packages():
    w = World(TRACK, poses=traffic.start_poses(TRACK, 2, None, PARAMS), stall_after=1.0)
    for k in range(1, 30):
        w.advance(0.1, now=k * 0.1)
    assert w.stalled is None


# --- the traffic rule ---------------------------------------------------------------------------
def test_the_follower_is_held_within_the_headway_and_the_leader_never():
    going = traffic.flow(TRACK)
    s0 = TRACK.project(TRACK.pickup.x, TRACK.pickup.y).s + 300.0 * going
    for gap in (5.0, 20.0, 39.0):
        leader, follower = place(s0), place(s0 - going * gap)
        assert traffic.holds(TRACK, [leader, follower], PARAMS) == [False, True]
        assert traffic.holds(TRACK, [follower, leader], PARAMS) == [True, False]
    far = [place(s0), place(s0 - going * 200.0), place(s0 - going * 400.0)]
    assert traffic.holds(TRACK, far, PARAMS) == [False, False, False]


def test_start_poses_are_spaced_along_the_road():
    poses = traffic.start_poses(TRACK, 4, None, PARAMS)
    assert poses[0] == (TRACK.pickup.x, TRACK.pickup.y, TRACK.start_heading)
    going = traffic.flow(TRACK)
    s = [TRACK.project(x, y).s for x, y, _ in poses]
    for a, b in itertools.pairwise(s):
        assert ((a - b) * going) % TRACK.length == pytest.approx(PARAMS.start_spacing, abs=1.0)
    assert traffic.start_problem(TRACK, poses, PARAMS, 20.0) is None


def test_start_problems_are_refused_through_the_scenario():
    x, y = TRACK.pickup.x, TRACK.pickup.y
    overlapping = parse_scenario({'vehicles': 2, 'end': {'max_time': 10}, 'starts': [
        {'x': x, 'y': y, 'theta': 0.0}, {'x': x + 10, 'y': y, 'theta': 0.0}]}, source='f.yaml')
    with pytest.raises(ScenarioError, match=r'f\.yaml: vehicles: vehicles 1 and 2 start'):
        vehicle_poses(overlapping, TRACK)
    capacity = traffic.road_capacity(TRACK, PARAMS)
    too_many = parse_scenario({'vehicles': capacity + 1, 'end': {'max_time': 10}},
                              source='g.yaml')
    with pytest.raises(ScenarioError, match=r'g\.yaml: vehicles: .*more than the road holds'):
        vehicle_poses(too_many, TRACK)
    assert len(vehicle_poses(parse_scenario({'vehicles': capacity, 'end': {'max_time': 10}}),
                             TRACK)) == capacity
    assert vehicle_poses(parse_scenario({'end': {'max_time': 10}}), TRACK) is None


# --- the scenario ---------------------------------------------------------------------------------
def test_scenario_vehicles_and_starts():
    s = parse_scenario({'vehicles': 3, 'end': {'max_time': 10}})
    assert s.vehicles == 3 and s.starts == ()
    assert parse_scenario({'end': {'max_time': 10}}).vehicles == 1
    starts = [{'x': 1, 'y': 2, 'theta': 0}, {'x': 3, 'y': 4, 'theta': 1}]
    s = parse_scenario({'vehicles': 2, 'starts': starts, 'end': {'max_time': 10}})
    assert s.starts == ((1.0, 2.0, 0.0), (3.0, 4.0, 1.0))


@pytest.mark.parametrize('extra, field', [
    ({'vehicles': 0}, 'vehicles: must be >= 1'),
    ({'vehicles': 33}, 'vehicles: must be at most 32'),
    ({'vehicles': True}, 'vehicles: must be an integer'),
    ({'vehicles': 2.5}, 'vehicles: must be an integer'),
    ({'vehicles': 3, 'starts': [{'x': 1, 'y': 2, 'theta': 0}]},
     'starts: must give one pose per vehicle: 1 for 3'),
    ({'vehicles': 1, 'starts': [{'x': 1, 'y': 2, 'theta': 0}],
      'start': {'x': 1, 'y': 2, 'theta': 0}}, 'start: give `start` or `starts`'),
    ({'vehicles': 1, 'starts': [{'x': 1, 'y': 2}]}, r'starts\[0\]\.theta: is required'),
    ({'vehicles': 1, 'starts': [{'x': 1, 'y': 2, 'theta': 0, 'z': 1}]},
     r'starts\[0\]: unknown field'),
    ({'vehicles': 2, 'starts': 'here'}, 'starts: must be a list'),
])
def test_scenario_refusals_name_the_field(extra, field):
    with pytest.raises(ScenarioError, match=rf'^s\.yaml: {field}'):
        parse_scenario({'end': {'max_time': 10}, **extra}, source='s.yaml')


# --- the fleet SS machine -----------------------------------------------------------------------
def pkg(pid: int, arrival: float, deadline: float) -> Package:
    return Package(id=pid, house_number=1, location_x=0.0, location_y=0.0, delivery_time=1.0,
                   deadline=deadline, arrival_time=arrival)


QUEUE = (pkg(1, 0.0, 900.0), pkg(2, 1.0, 300.0), pkg(3, 2.0, 100.0))


@pytest.mark.parametrize('algorithm, first', [(c.FCFS, (1, 2)), (c.EDF, (3, 2))])
def test_two_free_vehicles_get_two_packages_in_one_reaction(algorithm, first):
    ss = FleetSchedulerMachine(algorithm, vehicles=3)
    out = ss.react(SsInputs(t=0.0, queue=QUEUE, fleet_available=((2, True), (1, True))))
    assert [(v, p.id) for v, p in out.selections] == [(1, first[0]), (2, first[1])]
    assert out.selected.id == first[0] and out.pending == 1
    out = ss.react(SsInputs(t=0.1, queue=QUEUE))
    assert out.selections == ()               # the third waits for a free vehicle
    out = ss.react(SsInputs(t=0.2, queue=QUEUE, fleet_available=((3, True),)))
    assert [v for v, _ in out.selections] == [3] and out.pending == 0


def test_a_lost_selection_is_resent_to_the_same_vehicle():
    ss = FleetSchedulerMachine(c.FCFS, vehicles=2)
    out = ss.react(SsInputs(t=0.0, queue=QUEUE, seen=QUEUE,
                            fleet_available=((1, True), (2, True))))
    assert [(v, p.id) for v, p in out.selections] == [(1, 1), (2, 2)]
    idle = DsView(phase=Phase.AT_STATION.value)
    busy = DsView(phase=Phase.TO_HOUSE.value, package_id=2)
    ds = ((1, idle), (2, busy))
    out = ss.react(SsInputs(t=0.5, queue=QUEUE, seen=QUEUE, fleet_ds=ds))
    assert out.resent is None                  # not yet: the DS's word may still come
    out = ss.react(SsInputs(t=1.5, queue=QUEUE, seen=QUEUE, fleet_ds=ds))
    assert out.resent.id == 1 and out.resent_to == 1 and out.selections == ()


def test_snapshot_and_load_round_trip_and_refusals():
    ss = FleetSchedulerMachine(c.FCFS, vehicles=3)
    ss.react(SsInputs(t=0.0, queue=QUEUE, fleet_available=((2, True),)))
    ss.react(SsInputs(t=0.1, queue=QUEUE, fleet_available=((3, True),)))
    snap = ss.snapshot()
    assert snap.dispatched_ids == (1, 2) and snap.dispatched_vehicles == (2, 3)
    other = FleetSchedulerMachine(c.EDF, vehicles=3)
    other.load(snap)
    assert other.snapshot() == SsSnapshot(pending=snap.pending, dispatched_ids=(1, 2),
                                          agv_available=False, free=(),
                                          dispatched_vehicles=(2, 3))
    assert other.dispatched_to == {1: 2, 2: 3}
    for bad, match in ((SsSnapshot(free=(4,)), 'not a line of vehicles 1..3'),
                       (SsSnapshot(free=(1, 1)), 'not a line of vehicles'),
                       (SsSnapshot(dispatched_ids=(1, 2), dispatched_vehicles=(1,)),
                        'one vehicle per dispatched id')):
        with pytest.raises(ValueError, match=match):
            other.load(bad)
    assert other.dispatched_to == {1: 2, 2: 3}     # a refused load changes nothing
    with pytest.raises(ValueError, match='vehicles must be an integer >= 1'):
        FleetSchedulerMachine(c.FCFS, vehicles=0)


# --- whole fleets -----------------------------------------------------------------------------
@pytest.fixture(scope='module')
def table1_fleets() -> dict[int, dict]:
    return {n: Composition(OfflineOptions(scenario='table1', vehicles=n)).run() for n in (2, 3)}


@pytest.mark.parametrize('n', [2, 3])
def test_table1_fleet_delivers_everything_once_safely(table1_fleets, n):
    r = table1_fleets[n]
    assert r['end']['reason'] == 'all delivered' and r['complete']
    assert sorted(p['id'] for p in r['packages']) == list(range(1, 9))
    assert all(p['dropped_off'] is not None and p['vehicle'] in range(1, n + 1)
               for p in r['packages'])
    assert sum(e['kind'] == 'delivered' for e in r['events']) == 8
    assert sum(v['delivered'] for v in r['vehicles']) == 8 and len(r['vehicles']) == n
    assert r['safety_violations'] == 0 and r['stalls'] == 0 and r['stalled'] is None
    assert r['min_separation'] > r['safety_distance']
    assert len({p['vehicle'] for p in r['packages']}) == n     # every vehicle worked


def test_a_fleet_run_is_deterministic(table1_fleets):
    again = Composition(OfflineOptions(scenario='table1', vehicles=2)).run()
    assert results_json(again) == results_json(table1_fleets[2])


UNENDING = {'interactive'}          # no requests and no end: stepped for 60 s


@pytest.mark.parametrize('name', sorted(set(shipped_scenarios()) - {'table1'}))
def test_every_shipped_scenario_with_three_vehicles(name):
    comp = Composition(OfflineOptions(scenario=name, vehicles=3))
    r = comp.run(max_steps=600 if name in UNENDING else None)
    assert r['safety_violations'] == 0 and r['stalls'] == 0
    assert r['lost'] is None and math.isfinite(r['min_separation'])
    if r['requested']:
        assert r['complete'] and r['delivered'] == r['requested']
        assert all(p['vehicle'] in (1, 2, 3) for p in r['packages'])
