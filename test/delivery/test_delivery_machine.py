"""The delivery service machine (apds_ros2.delivery.machine) without ROS, on a synthetic
rectangular track: availability, pickup and departure the quicker way (the turn-around
counted; the shorter way under the old rule), arrival radius,
stillness and delivery_time, /delivered re-sends and confirmation, return, kept selections."""

from __future__ import annotations

import math
from dataclasses import replace

import pytest

from apds_ros2.delivery import machine as m
from apds_ros2.delivery.machine import Action, DsInputs, DsParams, DsState, Phase
from apds_ros2.package import Package
from apds_ros2.track.geometry import CCW, CW, build_track

pytestmark = pytest.mark.unit

# A 600 x 300 ft rectangle (perimeter 1800 ft, exact in floating point). Arc length runs
# counter-clockwise on screen: down the left side, right along the bottom, up the right side.
# The pickup is mid left side; houses sit 27 ft off the road, so an AGV on the road 36 ft
# along from a house is exactly 45 ft (= 4.5 eps2) from it (27-36-45).
TRACK = build_track('rect', [(100, 100), (700, 100), (700, 400), (100, 400)], 17.0,
                    pickup=(100, 250), houses={1: (400, 427), 2: (400, 73), 3: (727, 250)})
PICKUP = (100.0, 250.0)
DOWN, UP, EAST, WEST = math.pi / 2, -math.pi / 2, 0.0, math.pi
P = DsParams()
R = P.arrival_radius
SHORTER = DsParams(direction_rule=m.DirectionRule.SHORTER_WAY)
TURN_FT = P.speed * P.turn_around_s      # 240 ft: what a turn-around (8 s) is worth at 30 ft/s


def package(pid: int, house: int, delivery_time: float = 3.0) -> Package:
    h = TRACK.houses[house]
    return Package(id=pid, house_number=house, location_x=h.x, location_y=h.y,
                   delivery_time=delivery_time, deadline=500.0, arrival_time=1.0)


def tick(state: DsState, t: float, x: float, y: float, theta: float,
         params: DsParams = P, **kw):
    return m.react(state, DsInputs(t=t, x=x, y=y, theta=theta, **kw), TRACK, params)


def test_track_is_what_the_tests_assume():
    assert TRACK.length == 1800.0
    assert TRACK.pickup.s == 1650.0
    assert {h: p.s for h, p in TRACK.houses.items()} == {1: 300.0, 2: 1200.0, 3: 750.0}
    assert R == 45.0
    assert math.hypot(36.0, 27.0) == R


# --- at_station -----------------------------------------------------------------------------
def test_at_station_announces_available_once():
    s = DsState()
    assert s.phase is Phase.AT_STATION
    s, out = tick(s, 0.0, *PICKUP, DOWN)
    assert out.available is True
    assert out.cmd is None and out.pickup is None and out.delivered is None
    assert s.announced
    for k in range(1, 20):
        s, out = tick(s, 0.1 * k, *PICKUP, DOWN)
        assert out == m.DsOutputs()
    assert s.phase is Phase.AT_STATION
    assert s.seq == 0


def at_station() -> DsState:
    s, out = tick(DsState(), 0.0, *PICKUP, DOWN)
    assert out.available is True
    return s


@pytest.mark.parametrize(('house', 'theta', 'action', 'direction'), [
    (1, DOWN, Action.START, CCW),          # 450 ft CCW vs 1350 CW; already heading CCW
    (1, UP, Action.TURN_AROUND, CCW),
    (2, UP, Action.START, CW),             # 450 ft CW vs 1350 CCW
    (2, DOWN, Action.TURN_AROUND, CW),
    (3, DOWN, Action.START, CCW),          # 900 ft either way: the tie goes the way it faces
    (3, UP, Action.START, CW),
])
def test_selection_picks_up_and_departs_the_quicker_way(house, theta, action, direction):
    s = at_station()
    p = package(7, house)
    s, out = tick(s, 1.0, *PICKUP, theta, selection=p)
    assert out.pickup == 7
    assert out.available is False
    assert out.cmd == m.Command(action=action, direction=direction, target_x=p.location_x,
                                target_y=p.location_y, package_id=7, seq=1)
    assert s.phase is Phase.TO_HOUSE
    assert s.package == p
    assert s.waiting is None
    assert not s.announced
    assert s.seq == 1


TIE_TURN, TIE_START = (Action.TURN_AROUND, CCW), (Action.START, CW)


@pytest.mark.parametrize(('x', 'y', 'theta', 'target', 'shorter', 'quicker'), [
    (100, 250, DOWN, (400, 427), (Action.START, CCW), (Action.START, CCW)),
    (100, 250, UP, (400, 427), (Action.TURN_AROUND, CCW), (Action.TURN_AROUND, CCW)),
    (100, 250, DOWN, (400, 73), (Action.TURN_AROUND, CW), (Action.TURN_AROUND, CW)),
    (100, 250, UP, (400, 73), (Action.START, CW), (Action.START, CW)),
    (100, 250, DOWN, (727, 250), (Action.START, CCW), (Action.START, CCW)),   # tie
    (100, 250, UP, (727, 250), TIE_TURN, TIE_START),     # tie: CCW, or the way it faces
    (364, 400, EAST, PICKUP, (Action.TURN_AROUND, CW), (Action.TURN_AROUND, CW)),  # bottom
    (364, 400, WEST, PICKUP, (Action.START, CW), (Action.START, CW)),
    (400, 100, WEST, PICKUP, (Action.START, CCW), (Action.START, CCW)),       # top, CCW
    (400, 100, EAST, PICKUP, (Action.TURN_AROUND, CCW), (Action.TURN_AROUND, CCW)),
    (700, 250, UP, PICKUP, (Action.START, CCW), (Action.START, CCW)),  # tie, far side
    (700, 250, DOWN, PICKUP, TIE_TURN, TIE_START),
    (103, 251, DOWN + 0.4, (400, 427), (Action.START, CCW), (Action.START, CCW)),  # skewed
])
def test_plan(x, y, theta, target, shorter, quicker):
    assert m.plan(TRACK, x, y, theta, *target, SHORTER) == shorter
    assert m.plan(TRACK, x, y, theta, *target, P) == quicker


def test_plan_follows_the_shorter_direction_round_the_whole_track():
    # Targets every 50 ft round the track from the pickup: CCW while the CCW way is <= half.
    for k in range(1, 36):
        s_to = (TRACK.pickup.s + 50.0 * k) % TRACK.length
        tx, ty = TRACK.point_at(s_to)
        action, direction = m.plan(TRACK, *PICKUP, DOWN, tx, ty, SHORTER)
        expected = CCW if 50.0 * k <= TRACK.length / 2 else CW
        assert direction == expected, k
        assert action is (Action.START if expected == CCW else Action.TURN_AROUND), k


def test_plan_turns_around_only_when_that_saves_more_than_the_turn_around_costs():
    # Facing CCW: the CW way costs its distance plus 8 s (240 ft at 30 ft/s), so the AGV
    # turns around only for targets more than (length + 240) / 2 = 1020 ft ahead.
    assert round(TURN_FT, 9) == 240.0
    for k in range(1, 36):
        ahead = 50.0 * k
        tx, ty = TRACK.point_at((TRACK.pickup.s + ahead) % TRACK.length)
        expected = CW if ahead > (TRACK.length + TURN_FT) / 2 else CCW
        action, direction = m.plan(TRACK, *PICKUP, DOWN, tx, ty, P)
        assert direction == expected, ahead
        assert action is (Action.START if expected == CCW else Action.TURN_AROUND), ahead
    # A turn-around dearer than the whole lap (80 s: 2400 ft) is never worth it.
    slow = DsParams(turn_around_rate=math.pi / 80)
    for k in range(1, 36):
        tx, ty = TRACK.point_at((TRACK.pickup.s + 50.0 * k) % TRACK.length)
        assert m.plan(TRACK, *PICKUP, DOWN, tx, ty, slow) == (Action.START, CCW), k


@pytest.mark.parametrize(('field', 'value'), [
    ('direction_rule', 'shortest'), ('speed', 0.0), ('turn_around_rate', -1.0),
    ('turn_around_rate', math.inf)])
def test_params_refuse_a_bad_rule_speed_or_rate(field, value):
    with pytest.raises(ValueError, match=field):
        DsParams(**{field: value})


# --- to_house ------------------------------------------------------------------------------
def to_house(house: int = 1, delivery_time: float = 3.0, pid: int = 7) -> DsState:
    s, _ = tick(at_station(), 1.0, *PICKUP, DOWN, selection=package(pid, house, delivery_time))
    assert s.phase is Phase.TO_HOUSE
    return s


def test_to_house_keeps_going_until_within_the_arrival_radius():
    s = to_house(1)
    for x in (100.0, 200.0, 300.0, 363.9):      # 363.9: just over 45 ft from the house
        s, out = tick(s, 2.0 + x / 100, x, 400.0, EAST)
        assert out == m.DsOutputs(), x
        assert s.phase is Phase.TO_HOUSE
    assert math.hypot(400 - 363.9, 27) > R


def test_to_house_stops_exactly_at_the_arrival_radius():
    s = to_house(1)
    s, out = tick(s, 9.0, 364.0, 400.0, EAST)      # exactly 45 ft: counts as there
    assert out.cmd == m.Command(Action.STOP, 0, 400.0, 427.0, 7, 2)
    assert out.pickup is None and out.delivered is None and out.available is None
    assert s.phase is Phase.DELIVERING
    assert s.still_since is None
    assert s.reported_at is None


def test_to_house_just_outside_the_radius_does_not_stop():
    s = to_house(1)
    x = math.nextafter(364.0, 0.0)
    assert math.hypot(400 - x, 27) > R
    s, out = tick(s, 9.0, x, 400.0, EAST)
    assert out.cmd is None
    assert s.phase is Phase.TO_HOUSE


def test_to_house_radius_is_a_parameter():
    params = DsParams(arrival_radius=27.0)
    s, _ = tick(at_station(), 1.0, *PICKUP, DOWN, selection=package(7, 1))
    s, out = tick(s, 9.0, 364.0, 400.0, EAST, params)
    assert out.cmd is None
    s, out = tick(s, 9.1, 400.0, 400.0, EAST, params)
    assert out.cmd.action is Action.STOP


def test_to_house_does_not_stop_at_another_house():
    s = to_house(3)
    s, out = tick(s, 5.0, 400.0, 400.0, EAST)      # passing house 1
    assert out.cmd is None
    s, out = tick(s, 12.0, 700.0, 250.0, UP)       # at house 3
    assert out.cmd.action is Action.STOP
    assert (out.cmd.target_x, out.cmd.target_y) == (727.0, 250.0)


# --- delivering ----------------------------------------------------------------------------
HOUSE1_STOP = (364.0, 400.0)


def delivering(delivery_time: float = 3.0, pid: int = 7) -> DsState:
    """Stopped at house 1 at t=10.0; the AGV comes to rest at (366, 400) at t=10.1."""
    s = to_house(1, delivery_time, pid)
    s, out = tick(s, 10.0, *HOUSE1_STOP, EAST)
    assert out.cmd.action is Action.STOP
    s, out = tick(s, 10.1, 366.0, 400.0, EAST)          # still rolling
    assert s.still_since is None
    return s


def test_stillness_is_judged_from_the_unchanged_pose():
    s = delivering()
    s, out = tick(s, 10.2, 366.0, 400.0, EAST)          # unchanged: still since 10.1
    assert s.still_since == 10.1
    assert out.delivered is None
    s, _ = tick(s, 10.3, 366.0, 400.0, EAST)
    assert s.still_since == 10.1                        # kept, not re-stamped
    s, _ = tick(s, 10.4, 366.0, 400.0, EAST + 1e-3)     # a turn in place is motion
    assert s.still_since is None
    s, _ = tick(s, 10.5, 366.0, 400.0, EAST + 1e-3)
    assert s.still_since == 10.4
    s, _ = tick(s, 10.6, 366.0 + 1e-7, 400.0, EAST + 1e-3)   # within still_tolerance
    assert s.still_since == 10.4
    s, _ = tick(s, 10.7, 366.0, 400.0 + 1e-3, EAST + 1e-3)
    assert s.still_since is None


def test_not_still_when_stopped_but_pose_keeps_changing():
    s = delivering(delivery_time=1.0)
    for k in range(2, 60):
        s, out = tick(s, 10.0 + 0.1 * k, 366.0 + 0.01 * k, 400.0, EAST)
        assert out.delivered is None
    assert s.phase is Phase.DELIVERING


@pytest.mark.parametrize('delivery_time', [1.0, 3.0, 6.0, 2.5])
def test_delivered_exactly_after_delivery_time(delivery_time):
    s = delivering(delivery_time)
    s, out = tick(s, 10.2, 366.0, 400.0, EAST)
    assert s.still_since == 10.1
    due = 10.1 + delivery_time
    t = 10.3
    while t < due - 0.05:
        s, out = tick(s, t, 366.0, 400.0, EAST)
        assert out.delivered is None, t
        t += 0.1
    s, out = tick(s, due - 1e-6, 366.0, 400.0, EAST)     # delivery_time - eps: not yet
    assert out.delivered is None
    s, out = tick(s, due, 366.0, 400.0, EAST)             # exactly delivery_time: yes
    assert out.delivered == (7, due)
    assert out.cmd is None
    assert s.phase is Phase.DELIVERING
    assert s.reported_at == due
    assert s.reports == 1


def delivered(pid: int = 7) -> tuple[DsState, float]:
    s = delivering(delivery_time=1.0, pid=pid)
    s, _ = tick(s, 10.2, 366.0, 400.0, EAST)
    s, out = tick(s, 11.1, 366.0, 400.0, EAST)
    assert out.delivered == (pid, 11.1)
    return s, 11.1


def test_delivered_is_resent_while_the_id_is_still_queued():
    s, tr = delivered()
    s, out = tick(s, tr + 0.5, 366.0, 400.0, EAST, queue_ids=frozenset({7, 8}))
    assert out == m.DsOutputs()
    s, out = tick(s, tr + 1.0 - 1e-6, 366.0, 400.0, EAST)
    assert out.delivered is None
    s, out = tick(s, tr + 1.0, 366.0, 400.0, EAST, queue_ids=frozenset({7}))
    assert out.delivered == (7, tr + 1.0)
    assert s.reports == 2
    s, out = tick(s, tr + 1.5, 366.0, 400.0, EAST)
    assert out.delivered is None
    s, out = tick(s, tr + 2.0, 366.0, 400.0, EAST)
    assert out.delivered == (7, tr + 2.0)
    assert s.reports == 3
    assert s.phase is Phase.DELIVERING


def test_resend_interval_is_a_parameter():
    params = DsParams(resend_after=0.3)
    s, tr = delivered()
    s, out = tick(s, tr + 0.2, 366.0, 400.0, EAST, params)
    assert out.delivered is None
    s, out = tick(s, tr + 0.3, 366.0, 400.0, EAST, params)
    assert out.delivered == (7, tr + 0.3)


def test_confirmed_when_the_id_leaves_the_queue_then_returns_the_shorter_way():
    s, tr = delivered()
    s, out = tick(s, tr + 0.1, 366.0, 400.0, EAST)              # no queue this tick
    assert s.phase is Phase.DELIVERING
    s, out = tick(s, tr + 0.2, 366.0, 400.0, EAST, queue_ids=frozenset({8}))
    assert s.phase is Phase.RETURNING
    # at the bottom heading east (CCW): the station is 450 ft CW, 1350 ft CCW
    assert out.cmd == m.Command(Action.TURN_AROUND, CW, *PICKUP, m.NO_PACKAGE, 3)
    assert out.problem is None
    assert out.delivered is None
    assert s.package is None
    assert s.delivered_count == 1
    assert s.last_delivered_id == 7


def test_confirmation_from_the_reporting_tick_itself_is_not_taken():
    s = delivering(delivery_time=1.0)
    s, _ = tick(s, 10.2, 366.0, 400.0, EAST)
    # The queue read in the very tick of the report predates it.
    s, out = tick(s, 11.1, 366.0, 400.0, EAST, queue_ids=frozenset())
    assert out.delivered == (7, 11.1)
    assert s.phase is Phase.DELIVERING


def test_empty_queue_confirms():
    s, tr = delivered()
    s, out = tick(s, tr + 0.1, 366.0, 400.0, EAST, queue_ids=frozenset())
    assert s.phase is Phase.RETURNING
    assert out.cmd is not None and out.cmd.package_id == m.NO_PACKAGE


def test_heading_west_after_delivery_starts_without_turning():
    s, tr = delivered()
    # the AGV reports a westward heading (it had turned round): already going CW
    s, _ = tick(s, tr + 0.1, 366.0, 400.0, WEST)
    s, out = tick(s, tr + 0.2, 366.0, 400.0, WEST, queue_ids=frozenset())
    assert (out.cmd.action, out.cmd.direction) == (Action.START, CW)


@pytest.mark.parametrize('max_reports', [1, 2, 5])
def test_gives_up_after_max_reports(max_reports):
    params = DsParams(max_reports=max_reports)
    s = delivering(delivery_time=1.0)
    sends, problems, t = [], [], 10.2
    for _ in range(200):
        s, out = tick(s, round(t, 1), 366.0, 400.0, EAST, params, queue_ids=frozenset({7}))
        if out.delivered:
            sends.append(out.delivered)
        if out.problem:
            problems.append((round(t, 1), out))
        if s.phase is not Phase.DELIVERING:
            break
        t += 0.1
    assert len(sends) == max_reports
    assert [when for _, when in sends] == pytest.approx([11.1 + k for k in range(max_reports)])
    assert len(problems) == 1
    when, out = problems[0]
    assert when == pytest.approx(11.1 + max_reports)
    assert '7' in out.problem and 'confirmation' in out.problem
    assert out.cmd.action is Action.TURN_AROUND and out.cmd.direction == CW
    assert s.phase is Phase.RETURNING
    assert s.delivered_count == 0
    assert s.last_delivered_id == 7


def test_default_max_reports_is_five():
    assert P.max_reports == 5
    assert P.resend_after == 1.0


# --- returning -----------------------------------------------------------------------------
def returning() -> DsState:
    s, tr = delivered()
    s, _ = tick(s, tr + 0.1, 366.0, 400.0, EAST, queue_ids=frozenset())
    assert s.phase is Phase.RETURNING
    return s


def test_returning_stops_within_the_radius_of_the_pickup_and_announces():
    s = returning()
    for x, y in ((300.0, 400.0), (100.0, 400.0), (100.0, 340.0)):
        s, out = tick(s, 20.0 + y / 100, x, y, WEST if y == 400 else UP)
        assert out == m.DsOutputs()
    just_outside = math.nextafter(286.0, 1000.0)
    assert math.hypot(27.0, just_outside - 250.0) > R
    s, out = tick(s, 24.0, 127.0, just_outside, UP)
    assert out.cmd is None
    assert s.phase is Phase.RETURNING
    s, out = tick(s, 24.1, 127.0, 286.0, UP)        # exactly 45 ft from the pickup
    assert out.cmd == m.Command(Action.STOP, 0, *PICKUP, m.NO_PACKAGE, 4)
    assert out.available is True
    assert s.phase is Phase.AT_STATION
    assert s.announced
    for k in range(5):                              # announced once
        s, out = tick(s, 24.2 + k, 100.0, 270.0, UP)
        assert out == m.DsOutputs()


def test_next_delivery_after_returning():
    s = returning()
    s, _ = tick(s, 30.0, 100.0, 270.0, UP)
    assert s.phase is Phase.AT_STATION
    s, out = tick(s, 31.0, 100.0, 270.0, UP, selection=package(8, 2))
    assert out.pickup == 8
    assert out.cmd.action is Action.START and out.cmd.direction == CW    # heading up: CW
    assert s.phase is Phase.TO_HOUSE
    assert s.reports == 0 and s.reported_at is None


# --- selections while busy -----------------------------------------------------------------
def test_selection_while_busy_is_kept_and_served_after_returning():
    s = to_house(1)
    s, out = tick(s, 2.0, 100.0, 300.0, DOWN, selection=package(9, 2))
    assert 'kept' in out.problem
    assert out.cmd is None and out.pickup is None
    assert s.waiting == package(9, 2)
    assert s.package.id == 7
    assert s.phase is Phase.TO_HOUSE
    s, out = tick(s, 2.1, 100.0, 303.0, DOWN, selection=package(10, 3))
    assert 'dropped' in out.problem
    assert s.waiting.id == 9
    # finish 7
    s, out = tick(s, 10.0, *HOUSE1_STOP, EAST)
    assert out.cmd.action is Action.STOP and out.cmd.package_id == 7
    s, _ = tick(s, 10.1, *HOUSE1_STOP, EAST)
    s, out = tick(s, 13.1, *HOUSE1_STOP, EAST)
    assert out.delivered == (7, 13.1)
    s, out = tick(s, 13.2, *HOUSE1_STOP, EAST, queue_ids=frozenset({9}))
    assert s.phase is Phase.RETURNING
    assert s.waiting.id == 9
    # back at the station: stop, but no availability while a selection is kept
    s, out = tick(s, 30.0, *PICKUP, UP)
    assert out.cmd.action is Action.STOP
    assert out.available is None
    assert s.phase is Phase.AT_STATION
    # the kept selection goes out on the next tick
    s, out = tick(s, 30.1, *PICKUP, UP)
    assert out.pickup == 9
    assert out.available is False
    assert out.cmd.action is Action.START and out.cmd.direction == CW
    assert out.cmd.package_id == 9
    assert s.waiting is None
    assert s.package.id == 9
    assert s.phase is Phase.TO_HOUSE


def test_bug_a_selection_while_busy_swallows_the_ticks_other_inputs():
    """BUG (delivery.machine.react): a selection that arrives while busy returns early with
    only the 'kept' problem, so the phase step is skipped for that tick and the tick's other
    inputs are lost. Here the ECS queue of that tick no longer lists the delivered package,
    but the confirmation is dropped (the DS node clears queue_ids after every reaction), so
    the DS stays in delivering and re-sends /delivered for a package the ECS has removed."""
    s, tr = delivered()
    s, _ = tick(s, tr + 0.2, 366.0, 400.0, EAST, selection=package(9, 2),
                  queue_ids=frozenset({9}))
    assert s.waiting is not None and s.waiting.id == 9
    assert s.phase is Phase.RETURNING, 'confirmation in the same tick as the selection lost'


# --- seq -------------------------------------------------------------------------------------
def test_seq_increments_on_every_command():
    cmds = []
    s = at_station()

    def run(*args, **kw):
        nonlocal s
        s, out = tick(s, *args, **kw)
        if out.cmd is not None:
            cmds.append(out.cmd)
            assert out.cmd.seq == s.seq
        return out

    for n, house in enumerate((1, 2, 3, 1)):
        pid = 20 + n
        t0 = 100.0 * n
        run(t0, *PICKUP, DOWN, selection=package(pid, house, 1.0))
        h = TRACK.houses[house]
        run(t0 + 10, h.stop_x, h.stop_y, DOWN)
        run(t0 + 10.1, h.stop_x, h.stop_y, DOWN)
        assert run(t0 + 11.1, h.stop_x, h.stop_y, DOWN).delivered == (pid, t0 + 11.1)
        run(t0 + 11.2, h.stop_x, h.stop_y, DOWN, queue_ids=frozenset())
        assert s.phase is Phase.RETURNING
        run(t0 + 40, *PICKUP, DOWN)
        assert s.phase is Phase.AT_STATION
    assert [k.seq for k in cmds] == list(range(1, 17))   # 4 commands per delivery
    assert [k.action for k in cmds[:3]] == [Action.START, Action.STOP, Action.TURN_AROUND]
    assert s.delivered_count == 4
    assert s.last_delivered_id == 23


# --- selections as they arrive: offer ----------------------------------------------------------
def test_an_offered_selection_is_held_and_fed_one_per_reaction():
    s = at_station()
    s, v1 = m.offer(s, package(8, 1), P)
    s, v2 = m.offer(s, package(9, 2), P)
    assert (v1, v2) == (m.Verdict.TAKEN, m.Verdict.TAKEN)
    assert [p.id for p in s.held] == [8, 9]
    s, out = tick(s, 1.0, *PICKUP, DOWN)
    assert out.pickup == 8 and out.problem is None
    assert [p.id for p in s.held] == [9] and s.waiting is None
    assert s.phase is Phase.TO_HOUSE
    s, out = tick(s, 1.1, 100.0, 260.0, DOWN)
    assert 'kept' in out.problem                                  # for after 8
    assert s.held == () and s.waiting.id == 9


def test_an_offered_selection_waits_while_one_is_kept():
    s = to_house(1)
    s, _ = m.offer(s, package(9, 2), P)
    s, out = tick(s, 2.0, 100.0, 300.0, DOWN)
    assert 'kept' in out.problem and s.waiting.id == 9
    s, _ = m.offer(s, package(10, 3), P)
    s, out = tick(s, 2.1, 100.0, 303.0, DOWN)
    assert out.problem is None, 'held, not dropped'
    assert s.waiting.id == 9 and [p.id for p in s.held] == [10]


@pytest.mark.parametrize('where', ['on board', 'kept', 'held'])
def test_a_repeated_selection_is_ignored(where):
    s = to_house(1, pid=7)
    if where == 'kept':
        s = replace(s, waiting=package(9, 2))
    if where == 'held':
        s = replace(s, held=(package(9, 2),))
    pid = 7 if where == 'on board' else 9
    after, verdict = m.offer(s, package(pid, 2), P)
    assert verdict is m.Verdict.REPEAT and after == s
    assert m.refusal(verdict, pid, P) == f'selection of package {pid} repeated: already taken'


def test_a_selection_of_a_package_that_left_the_queue_is_refused_and_availability_said():
    s = m.see_queue(m.see_queue(at_station(), frozenset({3, 4})), frozenset({4}))
    assert s.gone == {3} and s.known_queue == {4}
    s, verdict = m.offer(s, package(3, 1), P)
    assert verdict is m.Verdict.GONE and not s.held and s.reannounce
    assert 'left the ECS queue' in m.refusal(verdict, 3, P)
    s, out = tick(s, 1.0, *PICKUP, DOWN)
    assert out.available is True and not s.reannounce       # the SS thinks the AGV busy
    s, out = tick(s, 1.1, *PICKUP, DOWN)
    assert out.available is None


def test_the_package_delivered_last_is_gone_too():
    s = replace(at_station(), last_delivered_id=7)
    assert m.offer(s, package(7, 1), P)[1] is m.Verdict.GONE


def test_a_package_queued_again_is_no_longer_gone():
    s = m.see_queue(m.see_queue(DsState(), frozenset({3})), frozenset())
    assert s.gone == {3}
    again = m.see_queue(s, frozenset({3}))
    assert again.gone == frozenset() and m.see_queue(again, frozenset({3})) == again
    assert m.offer(again, package(3, 1), P)[1] is m.Verdict.TAKEN


def test_selections_beyond_max_held_are_refused():
    params = DsParams(max_held=2)
    s = to_house(1)
    verdicts = []
    for pid in (20, 21, 22):
        s, verdict = m.offer(s, package(pid, 2), params)
        verdicts.append(verdict)
    assert verdicts == [m.Verdict.TAKEN, m.Verdict.TAKEN, m.Verdict.FULL]
    assert [p.id for p in s.held] == [20, 21] and s.reannounce
    assert m.refusal(m.Verdict.FULL, 22, params).endswith('2 selections already wait')
    s, out = tick(s, 2.0, 100.0, 300.0, DOWN, params=params)
    assert out.available is None and not s.reannounce     # away: nothing to say


def test_resumed_keeps_what_was_heard_of_the_queue_and_drops_the_held():
    old = replace(m.see_queue(m.see_queue(DsState(), frozenset({3})), frozenset()),
                  held=(package(9, 2),), reannounce=True)
    new = m.resumed(old, replace(DsState(), seq=12))
    assert new.gone == {3} and new.reannounce and new.held == () and new.seq == 12


# --- the stall watchdog ------------------------------------------------------------------------
def ticks(s: DsState, t0: float, t1: float, pose, params: DsParams = P):
    """Ticks every 0.1 s from t0 to t1 at ``pose`` (a function of t, or a fixed pose); the
    (t, outputs) with a command."""
    cmds = []
    for k in range(round((t1 - t0) / 0.1) + 1):
        t = round(t0 + 0.1 * k, 6)
        s, out = tick(s, t, *(pose(t) if callable(pose) else pose), params=params)
        if out.cmd is not None:
            cmds.append((t, out))
    return s, cmds


def test_an_agv_standing_on_a_leg_gets_the_legs_command_again():
    s = to_house(1)                                       # START sent at t=1.0, seq 1
    s, cmds = ticks(s, 1.1, 3.0, (*PICKUP, DOWN))
    assert cmds == [] and s.unsettled_since == 1.1
    s, out = tick(s, 3.1, *PICKUP, DOWN)                  # 2 s standing since 1.1
    assert out.cmd == m.Command(Action.START, CCW, 400.0, 427.0, 7, 2)
    assert s.seq == 2 and s.reissued_at == 3.1
    assert out.reissued == ('the AGV stands in phase to_house since t=1.1 s: start issued '
                            'again at t=3.1 s')
    s, cmds = ticks(s, 3.2, 5.0, (*PICKUP, DOWN))
    assert cmds == [], 'not again within stall_after'
    s, cmds = ticks(s, 5.1, 5.3, (*PICKUP, DOWN))
    assert len(cmds) == 1 and cmds[0][1].cmd.seq == 3


def test_the_reissued_leg_is_planned_from_where_the_agv_is():
    s = to_house(1)
    s, cmds = ticks(s, 1.1, 3.3, (*PICKUP, UP))           # turned away from house 1
    assert [out.cmd.action for _, out in cmds] == [Action.TURN_AROUND]
    assert cmds[0][1].cmd.direction == CCW


def test_an_agv_moving_at_a_house_gets_the_stop_again():
    s = delivering(pid=7)                                 # STOP at t=10.0, seq 2
    s, cmds = ticks(s, 10.2, 12.3, lambda t: (366.0 + t, 400.0, EAST))
    assert [t for t, _ in cmds] == [12.1]
    out = cmds[0][1]
    assert out.cmd == m.Command(Action.STOP, 0, 400.0, 427.0, 7, 3)
    assert out.reissued.startswith('the AGV keeps moving at the house in phase delivering')


def test_progress_resets_the_watchdog_and_it_never_fires_at_the_station():
    s = to_house(1)
    s, _ = ticks(s, 1.1, 2.5, (*PICKUP, DOWN))
    s, _ = tick(s, 2.6, 100.0, 260.0, DOWN)               # moves
    assert s.unsettled_since is None
    s, cmds = ticks(s, 2.7, 4.6, (100.0, 260.0, DOWN))
    assert cmds == [], 'the clock started again'
    s, cmds = ticks(at_station(), 0.1, 10.0, (*PICKUP, DOWN))
    assert cmds == []


def test_activation_restarts_the_watchdog():
    s = to_house(1)
    s, _ = ticks(s, 1.1, 2.9, (*PICKUP, DOWN))
    s = m.activated(s)
    assert s.unsettled_since is None and s.reissued_at is None
    s, cmds = ticks(s, 3.0, 4.0, (*PICKUP, DOWN))
    assert cmds == []
