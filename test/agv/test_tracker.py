"""The tracking controller (apds_ros2/agv/tracker.py): every transition, the PD law, and a
lap of the course track within 1.15x the speed limit without leaving the road."""

import math

import pytest

from apds_ros2.agv.machine import AgvInputs, Mode
from apds_ros2.agv.tracker import TrackerParams, TrackerState, initial_state, react
from apds_ros2.ecs.world import World
from apds_ros2.track.geometry import default_track

pytestmark = pytest.mark.unit

P = TrackerParams()


def test_starts_stopped_and_stays_without_start():
    s, out = react(initial_state(), AgvInputs(t=0.0, e=5.0), P)
    assert s.mode is Mode.STOP and out.x_velocity == out.y_velocity == out.angular_velocity == 0


def test_start_tracks_at_full_speed_along_the_heading():
    s, out = react(initial_state(), AgvInputs(t=0.0, theta=0.3, start=True), P)
    assert s.mode is Mode.STRAIGHT
    assert math.hypot(out.x_velocity, out.y_velocity) == pytest.approx(P.speed)
    assert math.atan2(out.y_velocity, out.x_velocity) == pytest.approx(0.3)


@pytest.mark.parametrize('mode', [Mode.STRAIGHT, Mode.TURN_AROUND, Mode.STOP])
def test_stop_from_any_state(mode):
    s, out = react(TrackerState(mode=mode), AgvInputs(t=1.0, stop=True, start=True), P)
    assert s.mode is Mode.STOP and out.angular_velocity == 0 and out.x_velocity == 0


def test_pd_law_turns_towards_the_track():
    s, _ = react(initial_state(), AgvInputs(t=0.0, e=0.0, start=True), P)
    s, out = react(s, AgvInputs(t=0.1, e=0.5), P)
    # e > 0: the track lies to the right; a right turn increases theta (y down).
    assert out.angular_velocity == pytest.approx(P.kp * 0.5 + P.kd * 5.0)
    s, out = react(s, AgvInputs(t=0.2, e=-100.0), P)
    assert out.angular_velocity == -P.max_rate


def test_turn_around_then_tracks_again():
    s, _ = react(initial_state(), AgvInputs(t=0.0, start=True), P)
    s, out = react(s, AgvInputs(t=0.1, theta=0.0, turn_around=True), P)
    assert s.mode is Mode.TURN_AROUND and s.turn_target == pytest.approx(math.pi)
    assert out.x_velocity == out.y_velocity == 0 and out.angular_velocity == P.turn_around_rate
    s, out = react(s, AgvInputs(t=5.0, theta=math.pi - P.turn_around_tolerance / 2), P)
    assert s.mode is Mode.STRAIGHT and math.hypot(out.x_velocity, out.y_velocity) > 0


@pytest.mark.parametrize('bad', [{'speed': 0}, {'kp': -1}, {'kd': -0.1}, {'max_rate': math.nan}])
def test_params_validated(bad):
    with pytest.raises(ValueError):
        TrackerParams(**bad)


@pytest.mark.parametrize('reverse', [False, True])
def test_laps_the_course_track_fast_and_on_the_road(reverse):
    track = default_track()
    theta = track.start_heading + (math.pi if reverse else 0.0)
    world = World(track, pose=(track.pickup.x, track.pickup.y, theta))
    s, travelled, last, k = initial_state(), 0.0, None, 0
    while abs(travelled) < track.length and k < 2000:
        s, out = react(s, AgvInputs(t=k * 0.1, x=world.x, y=world.y, theta=world.theta,
                                    e=world.e, start=k == 0), P)
        world.set_velocity(out.x_velocity, out.y_velocity, out.angular_velocity)
        k += 1
        world.advance(0.1, now=k * 0.1)
        here = track.project(world.x, world.y).s
        if last is not None:
            travelled += (here - last + track.length / 2) % track.length - track.length / 2
        last = here
    limit = track.length / P.speed
    assert world.time <= 1.15 * limit, f'lap {world.time:.1f} s against a limit of {limit:.1f} s'
    assert world.max_abs_e < track.half_width, f'max |e| {world.max_abs_e:.2f} ft'
