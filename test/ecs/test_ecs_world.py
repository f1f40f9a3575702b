"""The simulator's pure core: kinematics, e(t), the rules, the judge (no ROS)."""

from __future__ import annotations

import cmath
import json
import math

import pytest
from kit.synthetic import HOUSES, PICKUP, course_like_track

from apds_ros2 import constants as c
from apds_ros2.ecs import judge as j
from apds_ros2.ecs import world as w
from apds_ros2.ecs.random_requests import RandomRequests
from apds_ros2.ecs.scenario import ScenarioRunner, parse_scenario

pytestmark = pytest.mark.unit

DT = 0.1
TRACK = course_like_track()


def make_world(**kwargs) -> w.World:
    return w.World(TRACK, **kwargs)


def run(world: w.World, steps: int, start_step: int = 0) -> None:
    for k in range(start_step + 1, start_step + steps + 1):
        world.advance(DT, now=k * DT)


def jump_to(world: w.World, x: float, y: float) -> None:
    """Drive straight to (x, y) in one control step, then stand still."""
    k = round(world.time / DT)
    world.set_velocity(vx=(x - world.x) / DT, vy=(y - world.y) / DT, omega=0.0)
    world.advance(DT, now=(k + 1) * DT)
    world.set_velocity(vx=0.0, vy=0.0, omega=0.0)


def kinds(world: w.World) -> list[str]:
    return [e.kind for e in world.events]


# --- kinematics -------------------------------------------------------------------------------
def test_straight_line_at_constant_velocity_matches_closed_form():
    world = make_world(pose=(100.0, 200.0, 0.3))
    world.set_velocity(vx=3.0, vy=-4.0, omega=0.0)
    run(world, 50)
    for k, (t, x, y, theta, _e) in enumerate(world.trace):
        assert t == k * DT
        assert x == pytest.approx(100.0 + 3.0 * t, abs=1e-9)
        assert y == pytest.approx(200.0 - 4.0 * t, abs=1e-9)
        assert theta == 0.3


def test_pure_rotation_turns_in_place():
    omega = math.pi / 16
    world = make_world(pose=(300.0, 300.0, 0.0))
    world.set_velocity(vx=0.0, vy=0.0, omega=omega)
    run(world, 320)                              # 32 s at pi/16 rad/s: one full turn
    assert (world.x, world.y) == (300.0, 300.0)
    assert world.theta == pytest.approx(2 * math.pi, abs=1e-9)
    for t, _x, _y, theta, _e in world.trace:
        assert theta == pytest.approx(omega * t, abs=1e-9)


def test_circle_when_heading_is_resent_every_step():
    """v = r*omega with (vx, vy) re-sent each step from the current heading: the vertices of
    a regular polygon, p_k = p_0 + v*dt * sum_{j<k} e^{i(theta_0 + j*phi)}, phi = omega*dt."""
    v, omega, theta0 = 30.0, math.pi / 16, 0.4
    p0 = complex(300.0, 250.0)
    world = make_world(pose=(p0.real, p0.imag, theta0))
    phi = omega * DT
    steps = round(2 * math.pi / phi)             # one revolution: 320 steps
    for k in range(1, steps + 1):
        world.set_velocity(vx=v * math.cos(world.theta), vy=v * math.sin(world.theta),
                           omega=omega)
        world.advance(DT, now=k * DT)
    r = v / omega
    centre = p0 + r * cmath.exp(1j * (theta0 + math.pi / 2))   # the continuous circle's
    for k, (_t, x, y, theta, _e) in enumerate(world.trace):
        expected = p0 + v * DT * cmath.exp(1j * theta0) * (cmath.exp(1j * k * phi) - 1) / (
            cmath.exp(1j * phi) - 1) if k else p0
        assert complex(x, y) == pytest.approx(expected, abs=1e-6)
        assert theta == pytest.approx(theta0 + k * phi, abs=1e-9)
        assert abs(abs(complex(x, y) - centre) - r) < v * DT
    assert complex(world.x, world.y) == pytest.approx(p0, abs=1e-6)   # closed after one turn


def test_substeps_do_not_change_where_a_step_ends():
    a, b = make_world(substeps=1), make_world(substeps=10)
    for world in (a, b):
        world.set_velocity(vx=12.0, vy=7.0, omega=0.2)
        run(world, 30)
    assert (a.x, a.y, a.theta) == pytest.approx((b.x, b.y, b.theta), abs=1e-9)


@pytest.mark.parametrize(('dx', 'theta', 'sign'), [
    (+5.0, math.pi / 2, +1),     # inside the left straight, going down: track on the right
    (-5.0, math.pi / 2, -1),     # outside, going down: track on the left
    (+5.0, -math.pi / 2, -1),    # inside, going up
    (-5.0, -math.pi / 2, +1),    # outside, going up
])
def test_displacement_sign_both_sides_both_directions(dx, theta, sign):
    world = make_world(pose=(PICKUP[0] + dx, PICKUP[1], theta))
    assert world.e == pytest.approx(sign * 5.0, abs=1e-9)


# --- /addRequest ------------------------------------------------------------------------------
def test_add_request_assigns_ids_in_arrival_order_and_fills_location():
    world = make_world()
    run(world, 20)
    assert world.add_request(3, 3.0, 140.0).package_id == 1
    d = world.add_request(1, 1.0, 500.0, 570.0, 266.0, topic=c.SUBMIT_REQUEST)
    assert d == w.Decision(True, package_id=2)
    p1, p2 = world.packages[1], world.packages[2]
    assert (p1.location_x, p1.location_y) == HOUSES[3]
    assert (p2.location_x, p2.location_y) == (570.0, 266.0)
    assert p1.arrival == p2.arrival == 20 * DT
    assert [p.id for p in world.queue] == [1, 2]
    assert kinds(world) == [w.ARRIVED, w.ARRIVED]
    assert world.events[1].topic == c.SUBMIT_REQUEST


@pytest.mark.parametrize(('args', 'reason'), [
    ((1, math.nan, 100.0), 'delivery_time must be a finite'),
    ((1, -1.0, 100.0), 'delivery_time must be a finite number of seconds >= 0'),
    ((1, 1.0, math.inf), 'deadline must be a finite'),
    ((1, 1.0, math.nan), 'deadline must be a finite'),
    ((4, 1.0, 100.0), 'unknown house_number 4 (houses: 1, 2, 3)'),
    ((1, 1.0, 100.0, 575.0, 330.0), 'is 65.0 ft from house 1'),
    ((1, 1.0, 100.0, 605.0, 265.0), 'off the track: 30.0 ft from its centreline'),
    ((1, 1.0, 100.0, math.nan, 265.0), 'location must be finite'),
])
def test_add_request_refusals(args, reason):
    world = make_world()
    d = world.add_request(*args)
    assert not d.accepted
    assert reason in d.reason
    assert world.packages == {}
    assert world.events[-1] == w.Event(time=0.0, kind=w.REFUSED, topic=c.ADD_REQUEST,
                                       reason=d.reason)


# --- /pickup ----------------------------------------------------------------------------------
def test_pickup_refused_when_too_far_from_the_station():
    world = make_world()
    world.add_request(1, 1.0, 100.0)
    jump_to(world, PICKUP[0], PICKUP[1] + 46.0)
    d = world.pickup(1)
    assert not d.accepted
    assert 'the AGV is 46.0 ft from the pickup station' in d.reason
    assert world.carried is None


def test_pickup_refused_for_a_package_not_in_the_queue():
    world = make_world()
    world.add_request(1, 1.0, 100.0)
    d = world.pickup(2)
    assert (d.accepted, d.reason) == (False, 'package 2 is not in the queue')


def test_pickup_refused_for_a_delivered_package():
    world = make_world()
    world.add_request(1, 0.0, 100.0)
    world.pickup(1)
    jump_to(world, *HOUSES[1])
    assert world.deliver(1).accepted
    jump_to(world, *PICKUP)
    assert world.pickup(1).reason == 'package 1 is not in the queue'


def test_reset_empties_the_queue_and_puts_the_vehicle_back_standing_still():
    world = make_world()
    world.add_request(1, 0.0, 100.0)                 # delivered before the reset: kept
    world.pickup(1)
    jump_to(world, *HOUSES[1])
    assert world.deliver(1).accepted
    jump_to(world, *PICKUP)
    world.add_request(2, 1.0, 500.0)                 # carried at the reset
    world.add_request(3, 1.0, 500.0)                 # waiting at the reset
    assert world.pickup(2).accepted
    jump_to(world, *HOUSES[3])
    world.set_velocity(vx=5.0, vy=0.0, omega=0.1)
    run(world, 3, start_step=round(world.time / DT))
    before_time, version = world.time, world.queue_version
    start = (PICKUP[0], PICKUP[1] + 10.0, 1.0)

    assert world.reset(start) == [2, 3]
    assert world.queue == [] and world.carried is None
    assert sorted(world.packages) == [1] and world.packages[1].dropped_off is not None
    assert world.queue_version > version
    assert (world.x, world.y, world.theta) == start
    assert (world.vx, world.vy, world.omega) == (0.0, 0.0, 0.0) and not world.moving
    assert world.time == before_time                 # the clock runs on
    assert world.e == pytest.approx(w.World(TRACK, pose=start).e, abs=1e-12)
    assert world.stood_still() == 0.0                # standing still starts again here
    run(world, 10, start_step=round(world.time / DT))
    assert world.stood_still() == pytest.approx(1.0)
    assert world.time == pytest.approx(before_time + 1.0)
    assert world.results()['delivered'] == 1 and world.results()['requested'] == 1

    # the next package gets a fresh id; the default pose is the start's (the pickup)
    assert world.add_request(2, 1.0, 900.0).package_id == 4
    assert world.reset() == [4]
    fresh = make_world()
    assert (world.x, world.y, world.theta) == (fresh.x, fresh.y, fresh.theta)
    with pytest.raises(ValueError, match='finite'):
        world.reset((math.nan, 0.0, 0.0))


def test_pickup_refused_when_already_carrying():
    world = make_world()
    world.add_request(1, 1.0, 100.0)
    world.add_request(2, 1.0, 100.0)
    assert world.pickup(1).accepted
    assert world.pickup(2).reason == 'the AGV already carries package 1'
    assert world.pickup(1).reason == 'package 1 is already on the AGV'


def test_pickup_accepted_records_time_and_algorithm():
    world = make_world(algorithm=c.EDF)
    world.add_request(2, 1.0, 100.0)
    jump_to(world, PICKUP[0], PICKUP[1] + 44.0)            # within 45 ft
    d = world.pickup(1)
    assert d == w.Decision(True, package_id=1)
    p = world.packages[1]
    assert (p.picked_up, p.algorithm, world.carried) == (0.1, c.EDF, 1)
    assert [q.id for q in world.queue] == [1]               # the carried one stays listed
    assert world.events[-1].kind == w.PICKED_UP


# --- /delivered -------------------------------------------------------------------------------
def loaded_world(house: int = 3, delivery_time: float = 2.0) -> w.World:
    world = make_world()
    world.add_request(house, delivery_time, 50.0)
    world.add_request(1, 1.0, 60.0)
    assert world.pickup(1).accepted
    return world


def test_delivered_refused_for_a_package_not_on_the_agv():
    world = loaded_world()
    jump_to(world, *HOUSES[3])
    run(world, 30, start_step=1)
    assert world.deliver(2).reason == 'package 2 is not on the AGV (it carries package 1)'
    empty = make_world()
    empty.add_request(1, 1.0, 1.0)
    assert empty.deliver(1).reason == 'package 1 is not on the AGV (it carries nothing)'


def test_delivered_refused_when_too_far_from_the_house():
    world = loaded_world()
    jump_to(world, HOUSES[3][0] + 50.0, HOUSES[3][1])
    run(world, 30, start_step=1)
    d = world.deliver(1)
    assert not d.accepted
    assert 'the AGV is 50.0 ft from house 3' in d.reason
    assert world.carried == 1


def test_delivered_refused_before_delivery_time_then_accepted():
    world = loaded_world(delivery_time=2.0)
    jump_to(world, *HOUSES[3])                 # still from t = 0.1 on
    run(world, 19, start_step=1)               # t = 2.0: stood 1.9 s
    d = world.deliver(1)
    assert not d.accepted
    assert 'stood still at house 3 for 1.90 s of the package\'s delivery_time 2 s' in d.reason
    run(world, 1, start_step=20)               # t = 2.1: stood 2.0 s (to 1e-6)
    assert world.deliver(1).accepted
    p = world.packages[1]
    assert p.dropped_off == pytest.approx(2.1)
    assert p.lateness == pytest.approx(2.1 - 50.0)
    assert [q.id for q in world.queue] == [2]
    assert world.carried is None


def test_delivered_refused_while_moving():
    world = loaded_world(delivery_time=0.5)
    jump_to(world, *HOUSES[3])
    world.set_velocity(vx=1.0)                 # creeping: never stands still
    run(world, 30, start_step=1)
    assert 'stood still at house 3 for 0.00 s' in world.deliver(1).reason


def test_standing_still_counts_from_the_pickup():
    """Standing still before the package was on board does not count toward its time."""
    world = make_world()
    run(world, 50)                               # stands at the station for 5 s
    world.add_request(1, 3.0, 100.0)
    world.pickup(1)
    assert world.stood_still() == 0.0
    run(world, 10, start_step=50)
    assert world.stood_still() == pytest.approx(1.0)


def test_algorithm_rule():
    world = make_world()
    assert world.set_algorithm(c.EDF).accepted
    assert world.algorithm == c.EDF
    d = world.set_algorithm('FIFO', topic=c.SET_FCFS)
    assert (d.accepted, d.reason) == (False, "unknown algorithm 'FIFO' (one of FCFS, EDF)")
    assert world.algorithm == c.EDF
    assert kinds(world) == [w.ALGORITHM, w.REFUSED]


# --- the judge --------------------------------------------------------------------------------
def test_off_track_events_and_time_beyond():
    world = make_world(pose=(PICKUP[0], PICKUP[1], math.pi / 2), off_track_limit=20.0)
    world.set_velocity(vx=100.0)                 # straight off the left side, 10 ft per step
    run(world, 3)                                # e = 10, 20, 30 (track on the AGV's right)
    world.set_velocity(vx=-100.0)
    run(world, 3, start_step=3)                  # back: 20, 10, 0
    assert kinds(world) == [w.OFF_TRACK, w.BACK_ON_TRACK]
    off, back = world.events
    assert off.time == pytest.approx(0.21)       # first substep beyond 20 ft
    assert back.time == pytest.approx(0.4)       # first substep back within 20 ft
    assert world.max_abs_e == pytest.approx(30.0)
    assert world.time_beyond_limit == pytest.approx(0.19)
    # samples beyond the 8.5 ft half-width: t = 0.09 ... 0.51, 43 substeps of 0.01 s
    assert world.time_beyond_half_width == pytest.approx(0.43, abs=1e-9)
    assert [round(row[4], 9) for row in world.trace] == [0, 10, 20, 30, 20, 10, 0]


def test_lost_beyond_the_reach_of_every_place_ends_the_run():
    # The synthetic track's places sit on its centreline: the reach is the arrival radius.
    assert j.reach_limit(TRACK, c.ARRIVAL_RADIUS_FT) == pytest.approx(45.0)
    world = make_world(pose=(PICKUP[0], PICKUP[1], math.pi / 2))
    assert world.judge.lost_limit == pytest.approx(45.0)
    runner = ScenarioRunner(parse_scenario({'end': {'max_time': 100},
                                            'requests': [{'at': 0, 'delivery_time': 1,
                                                          'house': 1, 'deadline': 50}]}), world)
    runner.apply_due(0.0)
    world.set_velocity(vx=-100.0)                # straight off the outer side, 10 ft per step
    run(world, 4)                                # |e| = 40 ft: off the track, not lost
    assert world.lost is None and runner.ended(0.4) is None
    run(world, 1, start_step=4)                  # 50 ft: beyond the 45 ft reach
    assert world.lost == {'time': pytest.approx(0.46), 'e': pytest.approx(-46.0)}
    assert kinds(world)[-2:] == [w.OFF_TRACK, w.LOST]
    assert 'lost limit 45.0 ft' in world.events[-1].reason
    assert runner.ended(0.5) == w.LOST
    world.set_velocity(vx=100.0)                 # back on the road: lost is the run's verdict
    run(world, 5, start_step=5)
    r = world.results()
    assert r['lost']['time'] == pytest.approx(0.46) and not r['complete']
    assert r['displacement']['lost_limit'] == pytest.approx(45.0)
    assert [e.kind for e in world.events].count(w.LOST) == 1
    assert runner.ended(1.0) == w.LOST


def test_lost_limit_given_or_refused():
    assert make_world(lost_limit=100.0).judge.lost_limit == 100.0
    with pytest.raises(ValueError, match='lost_limit'):
        make_world(lost_limit=0.0)


def test_turn_arounds_are_counted_once_per_half_turn_in_place():
    world = make_world()
    world.set_velocity(omega=math.pi / 8)        # the AGV's turn-around: pi in 8 s
    run(world, 80)
    assert world.judge.turn_arounds == 1
    world.set_velocity(vx=30.0, omega=0.0)       # drive on: the next spin is another
    run(world, 1, start_step=80)
    world.set_velocity(vx=0.0, omega=-math.pi / 8)
    run(world, 160, start_step=81)               # a whole turn in place: still one interval
    assert world.judge.turn_arounds == 2
    world.set_velocity(vx=1.0, omega=0.0)
    run(world, 1, start_step=241)
    world.set_velocity(vx=0.0, omega=1.0)        # 1 rad: under a quarter turn, not counted
    run(world, 10, start_step=242)
    world.set_velocity(omega=0.0)
    run(world, 1, start_step=252)
    assert world.results()['turn_arounds'] == 2
    world.set_velocity(omega=1.0)                # a sliver, stopped, then more: new interval
    run(world, 10, start_step=253)
    assert world.judge.turn_arounds == 2


def test_metrics_on_a_hand_made_record():
    def pkg(i, arrival, deadline, dropped):
        return w.PackageRecord(id=i, house=1, location_x=0, location_y=0, delivery_time=1,
                         deadline=deadline, arrival=arrival, dropped_off=dropped)
    packages = [pkg(1, 2, 140, 100.0), pkg(2, 3, 50, 180.5), pkg(3, 6, 250, 240.0),
                pkg(4, 11, 700, None)]
    assert [p.lateness for p in packages] == [-40.0, 130.5, -10.0, None]
    m = w.metrics(packages)
    assert m == {'requested': 4, 'delivered': 3, 'max_lateness': 130.5,
                 'earliest_arrival': 2, 'latest_drop_off': 240.0, 'makespan': 238.0}
    assert w.metrics([])['makespan'] is None


def test_results_are_stable_text():
    def one_run() -> str:
        world = make_world()
        world.add_request(1, 0.0, 10.0)
        world.pickup(1)
        world.set_velocity(vx=10.0 / 3, vy=1 / 7, omega=0.01)
        run(world, 30)
        return w.results_json(world.results())
    text = one_run()
    assert text == one_run()
    data = json.loads(text)
    assert data['trace'][1][1] == round(PICKUP[0] + 1 / 3, 6)
    assert data['packages'][0]['dropped_off'] is None
    assert w.results_json({'a': math.nan, 'b': -1e-9, 'c': [1 / 3]}) == (
        '{\n "a": null,\n "b": 0.0,\n "c": [\n  0.333333\n ]\n}\n')


def test_random_generator_is_seeded_and_in_range():
    a = RandomRequests(TRACK.houses, seed=5)
    b = RandomRequests(TRACK.houses, seed=5)
    draws = [a.draw() for _ in range(300)]
    assert draws == [b.draw() for _ in range(300)]
    assert {h for h, _, _ in draws} == {1, 2, 3}
    assert {d for _, d, _ in draws} == {1.0, 2.0, 3.0, 4.0, 5.0, 6.0}
    assert all(100 <= s <= 1500 and s == int(s) for _, _, s in draws)
    world = make_world()
    run(world, 10)
    d = world.add_random(RandomRequests(TRACK.houses, seed=5))
    house, delivery_time, slack = RandomRequests(TRACK.houses, seed=5).draw()
    p = world.packages[d.package_id]
    assert (p.house, p.delivery_time, p.deadline, p.source) == (
        house, delivery_time, 1.0 + slack, w.FROM_BUTTON)


def test_scenario_runner_issues_requests_switches_and_ends():
    scenario = parse_scenario({
        'algorithm': 'FCFS', 'end': {'max_time': 50},
        'requests': [{'at': 0.3, 'delivery_time': 0, 'house': 2, 'deadline': 5},
                     {'at': 0, 'delivery_time': 0, 'house': 1, 'deadline': 9}],
        'switches': [{'at': 0.2, 'algorithm': 'EDF'}],
        'random': {'count': 1, 'seed': 3, 'start': 0.1, 'period': 1}})
    world = make_world()
    runner = ScenarioRunner(scenario, world)
    arrivals = []
    for k in range(0, 5):
        if k:
            world.advance(DT, now=k * DT)
        runner.apply_due(k * DT)
        arrivals.append([p.arrival for p in world.packages.values()])
        assert runner.ended(k * DT) is None
    assert arrivals[-1] == [0.0, 0.1, 0.30000000000000004]
    assert [p.house for p in world.packages.values()][::2] == [1, 2]
    assert world.algorithm == c.EDF
    t = 0.0
    for pid in (1, 2, 3):                       # deliver everything by hopping around
        jump_to(world, *PICKUP)
        assert world.pickup(pid).accepted
        jump_to(world, *HOUSES[world.packages[pid].house])
        run(world, round(world.packages[pid].delivery_time / DT),
            start_step=round(world.time / DT))
        assert world.deliver(pid).accepted
        t = world.time
    assert runner.ended(t) == 'all delivered'
    assert world.results()['complete']
    assert runner.ended(50.0) == 'all delivered'
    idle = ScenarioRunner(parse_scenario({'end': {'max_time': 1, 'all_delivered': False}}),
                          make_world())
    assert idle.ended(0.9) is None
    assert idle.ended(10 * DT) == 'max_time 1 s reached'
