"""The case judge on the simulator's pure World: the project's own APDS (the offline
composition, the same machines as the ROS graph) passes all five cases, and each way of
failing gets the verdict and the reason docs/grading.md states. No ROS, no sandbox."""

from __future__ import annotations

import math

import pytest

from apds_ros2.ecs.world import World
from apds_ros2.grade import cases as gc
from apds_ros2.grade.judging import FLOOD_REFUSALS, CaseJudge, Program, Verdict
from apds_ros2.system.composition import Composition, OfflineOptions
from apds_ros2.track.geometry import default_track

pytestmark = pytest.mark.unit

RUNNING = Program(running=True, requests=10, wall_s=1.0)


def judged_offline(case: gc.Case) -> Verdict:
    comp = Composition(OfflineOptions(scenario=gc.scenario(case)))
    judge = CaseJudge(case)
    verdict = None
    while verdict is None and comp.step():
        if comp.k % 5 == 0:
            verdict = judge.observe(comp.world, RUNNING)
    assert verdict is not None, 'the scenario ended before the judge decided'
    return verdict


@pytest.mark.parametrize('number', [1, 2, 3, 4, 5])
def test_the_projects_own_apds_passes_every_case(number: int) -> None:
    case = gc.case(number)
    v = judged_offline(case)
    assert v.passed, v.reason
    if number == 1:
        assert v.reason.startswith('a full lap') and 'back within 45 ft of the start' in v.reason
    else:
        n = len(gc.scenario(case)['requests'])
        assert v.reason.startswith(f'{n} of {n} delivered')
    if case.order:
        assert f'in {case.order} order' in v.reason
    assert v.time < case.limit_s


def test_case_5_starts_fcfs_and_the_button_switches_to_edf() -> None:
    s = gc.scenario(gc.case(5))
    assert s['algorithm'] == 'FCFS'
    assert s['switches'] == [{'at': gc.EDF_BUTTON_AT_S, 'algorithm': 'EDF'}]
    assert min(r['at'] for r in s['requests']) > gc.EDF_BUTTON_AT_S
    assert len(s['requests']) == 8      # Table 1, described once (scenarios/table1.yaml)
    assert gc.scenario(gc.case(4))['requests'] == s['requests']


def world_with(case: gc.Case) -> World:
    """A World holding the case's packages (all arrived at their times), nobody driving."""
    w = World(default_track())
    for r in sorted(gc.scenario(case)['requests'], key=lambda r: r['at']):
        while w.time < r['at'] - 1e-9:
            w.advance(0.1)
        w.add_request(r['house'], r['delivery_time'], r['deadline'], topic='')
    return w


def run_until(w: World, t: float) -> None:
    while w.time < t - 1e-9:
        w.advance(0.1)


def test_a_program_that_never_moves_fails_at_the_limit_and_says_so() -> None:
    for number in (1, 2):
        case = gc.case(number)
        w, judge = world_with(case), CaseJudge(case)
        run_until(w, case.limit_s)
        v = judge.observe(w, RUNNING)
        assert v is not None and not v.passed
        assert v.reason.startswith(f'time limit {case.limit_s:g} s reached')
        if number == 1:
            assert 'covered 0 of' in v.reason and 'never moved' in v.reason
        else:
            assert ('package 1 was never picked up: no /pickup was posted for it (the AGV never '
                    'moved)') in v.reason


def test_delivering_without_standing_still_is_refused_and_the_reason_quoted() -> None:
    case = gc.case(2)
    w, judge = world_with(case), CaseJudge(case)
    assert w.pickup(1).accepted          # the AGV starts at the pickup station
    house = w.track.houses[w.packages[1].house]
    w.set_velocity(vx=30.0)
    w.advance(0.1)
    w.x, w.y = house.x, house.y          # at the house, driving (placed: the rule reads x, y)
    assert not w.deliver(1).accepted
    w.set_velocity(vx=0.0)
    run_until(w, case.limit_s)
    v = judge.observe(w, RUNNING)
    assert v is not None and not v.passed
    assert 'package 1 (house 1), picked up at' in v.reason and 'was never delivered' in v.reason
    assert '/delivered at 0.1 s refused: the AGV has stood still at house 1 for 0.00 s' in v.reason


def test_a_pick_up_out_of_fcfs_order_fails_case_4_at_once() -> None:
    case = gc.case(4)
    w, judge = world_with(case), CaseJudge(case)
    assert w.pickup(2).accepted          # package 1 arrived first and is waiting
    v = judge.observe(w, RUNNING)
    assert v is not None and not v.passed
    assert v.reason.startswith('package 2 picked up at 22.0 s under FCFS, but FCFS picks '
                               'package 1 first (arrived at 2 s against 3 s')


def test_a_pick_up_out_of_edf_order_fails_case_5() -> None:
    case = gc.case(5)
    w, judge = world_with(case), CaseJudge(case)
    w.set_algorithm('EDF')
    assert w.pickup(4).accepted          # deadline 700 s; package 1 (140 s) waits
    v = judge.observe(w, RUNNING)
    assert v is not None and not v.passed
    assert 'EDF picks package 1 first (deadline 140 s against 700 s' in v.reason


def test_a_package_that_has_only_just_arrived_does_not_count_against_the_order() -> None:
    """The program sees /request by polling: a package younger than VISIBLE_AFTER_S is not
    held against a pick-up (package 1 picked up 0.5 s after package 2... here 1 then 2)."""
    case = gc.case(5)
    w = World(default_track())
    w.set_algorithm('EDF')
    w.add_request(1, 1, 900, topic='')
    run_until(w, 5.0)
    w.add_request(2, 1, 100, topic='')     # earlier deadline, arrived 0.5 s before the pick-up
    run_until(w, 5.5)
    assert w.pickup(1).accepted
    assert CaseJudge(case).observe(w, RUNNING) is None


def test_lost_ends_any_case_with_when_and_how_far() -> None:
    case = gc.case(3)
    w, judge = world_with(case), CaseJudge(case)
    w.set_velocity(vx=0.0, vy=-40.0)     # straight off the road
    v = None
    while v is None:
        w.advance(0.1)
        v = judge.observe(w, RUNNING)
    assert not v.passed and v.reason.startswith('the AGV was lost at')
    assert 'beyond 49.4 ft' in v.reason and v.time < 10.0


def test_the_program_ending_flooding_hanging_or_never_connecting_fails_with_its_reason() -> None:
    case = gc.case(2)
    w = world_with(case)
    v = CaseJudge(case).observe(w, Program(running=False, exit='exited with status 1',
                                           requests=5, wall_s=3.0))
    assert v is not None and not v.passed
    assert v.reason.startswith('the program ended at 0.0 s (exited with status 1) before the '
                               'case was done: package 1 was never picked up')
    v = CaseJudge(case, rate_limit=2000).observe(w, Program(
        running=True, requests=9000, rate_limited=FLOOD_REFUSALS, wall_s=3.0))
    assert v is not None and v.reason.startswith(
        f'the program flooded the endpoint: {FLOOD_REFUSALS:,} requests refused by its rate '
        'limit (2,000 requests/s)')
    v = CaseJudge(case, silent_within_s=20.0).observe(w, Program(
        running=True, requests=300, wall_s=40.0, silent_s=20.0))
    assert v is not None and v.reason.startswith(
        'the program hangs: it is running but has sent no request for 20 s (by 0.0 s')
    assert CaseJudge(case).observe(w, Program(running=True, requests=300, wall_s=40.0,
                                              silent_s=19.0)) is None
    judge = CaseJudge(case, connect_within_s=20.0)
    assert judge.observe(w, Program(running=True, requests=0, wall_s=19.0)) is None
    v = judge.observe(w, Program(running=True, requests=0, wall_s=20.0))
    assert v is not None and v.reason == ('the program never connected to '
                                          'http://localhost:3000: no request in 20 s')


def test_a_lap_needs_going_round_not_back_and_forth() -> None:
    """Out half a lap and back the same way covers a lap's distance and is no lap."""
    case = gc.case(1)
    w, judge = World(default_track()), CaseJudge(case)
    track = w.track
    half = track.length / 2
    for s in [i * 10.0 for i in range(int(half // 10))] + \
             [half - i * 10.0 for i in range(int(half // 10) + 1)]:
        x, y = track.point_at(s % track.length)
        w.trace.append((w.time, x, y, 0.0, 0.0))
        w.time += 0.1
    assert judge.observe(w, RUNNING) is None
    assert abs(judge.progress) < 20.0
    for s in [i * 10.0 for i in range(int(track.length // 10) + 1)]:
        x, y = track.point_at(s % track.length)
        w.trace.append((w.time, x, y, 0.0, 0.0))
        w.time += 0.1
    v = judge.observe(w, RUNNING)
    assert v is not None and v.passed and math.isclose(judge.lap_time or 0, v.time)


def test_cases_parse_and_refuse() -> None:
    assert [c.number for c in gc.parse_cases('5,1,1')] == [1, 5]
    for bad in ('', '0', '6', 'one', '1,,2', '1;2'):
        with pytest.raises(ValueError, match='case'):
            gc.parse_cases(bad)
    assert sum(c.points for c in gc.CASES) == gc.MAX_POINTS == 55
