"""The AGV state machine (apds_ros2.agv.machine) without ROS: every transition, every guard at
its boundary, the outputs of every state, turn_around, parameter validation, and a closed loop
round a synthetic circular track."""

from __future__ import annotations

import itertools
import math

import pytest

from apds_ros2.agv import machine as m
from apds_ros2.agv.machine import AgvInputs, AgvParams, AgvState, Mode
from apds_ros2.track.geometry import build_track

pytestmark = pytest.mark.unit

P = AgvParams()
EPS1, EPS2 = P.epsilon_1, P.epsilon_2
RATE = math.pi / 16
ALL_MODES = list(Mode)


def in_mode(mode: Mode, entered_at: float = 0.0, run_started_at: float | None = 0.0,
            turn_target: float = 0.0) -> AgvState:
    """A machine state in ``mode`` (STOP before any start has no run clock)."""
    if mode is Mode.STOP:
        run_started_at = None
    return AgvState(mode=mode, entered_at=entered_at, run_started_at=run_started_at,
                    turn_target=turn_target)


def step(state: AgvState, params: AgvParams = P, **kw):
    kw.setdefault('t', 1.0)
    return m.react(state, AgvInputs(**kw), params)


# --- the spec's numbers ---------------------------------------------------------------------
def test_defaults_are_the_specs_numbers():
    assert P.epsilon_1 == 7.0
    assert P.epsilon_2 == 10.0
    assert P.straight_speed == 30.0
    assert P.turn_rate == pytest.approx(math.pi / 16)
    assert P.turn_clock == 'state'
    assert m.initial_state().mode is Mode.STOP
    assert m.initial_state().run_started_at is None


# --- stop ----------------------------------------------------------------------------------
def test_stop_to_straight_on_start():
    new, out = step(m.initial_state(), t=3.0, theta=0.4, start=True)
    assert new.mode is Mode.STRAIGHT
    assert new.entered_at == 3.0
    assert new.run_started_at == 3.0
    assert out.x_velocity == pytest.approx(30 * math.cos(0.4))
    assert out.y_velocity == pytest.approx(30 * math.sin(0.4))
    assert out.angular_velocity == 0.0


@pytest.mark.parametrize('e', [0.0, EPS2 + 5, -(EPS2 + 5), 1e6])
def test_stop_stays_without_start(e):
    state = m.initial_state()
    for k in range(5):
        state, out = step(state, t=0.1 * k, e=e, theta=1.0)
        assert state.mode is Mode.STOP
        assert (out.x_velocity, out.y_velocity, out.angular_velocity) == (0.0, 0.0, 0.0)
    assert state.run_started_at is None


@pytest.mark.parametrize('mode', ALL_MODES)
def test_stop_from_every_state(mode):
    new, out = step(in_mode(mode), t=4.0, e=0.0, stop=True)
    assert new.mode is Mode.STOP
    assert (out.x_velocity, out.y_velocity, out.angular_velocity) == (0.0, 0.0, 0.0)


@pytest.mark.parametrize('mode', ALL_MODES)
@pytest.mark.parametrize('e', [0.0, EPS2 + 1, -(EPS2 + 1)])
def test_stop_wins_over_every_other_input(mode, e):
    new, out = step(in_mode(mode), t=4.0, e=e, theta=0.5,
                    stop=True, start=True, turn_around=True)
    assert new.mode is Mode.STOP
    assert (out.x_velocity, out.y_velocity, out.angular_velocity) == (0.0, 0.0, 0.0)


def test_restart_after_stop_keeps_the_first_start_as_run_clock():
    state, _ = step(m.initial_state(), t=2.0, start=True)
    state, _ = step(state, t=3.0, stop=True)
    state, _ = step(state, t=9.0, start=True)
    assert state.mode is Mode.STRAIGHT
    assert state.entered_at == 9.0
    assert state.run_started_at == 2.0


# --- straight ------------------------------------------------------------------------------
@pytest.mark.parametrize(('e', 'expected'), [
    (EPS2 + 1e-9, Mode.RIGHT),
    (EPS2 + 3, Mode.RIGHT),
    (EPS2, Mode.STRAIGHT),           # boundary: the guard is strict
    (EPS2 - 1e-9, Mode.STRAIGHT),
    (0.0, Mode.STRAIGHT),
    (-EPS2, Mode.STRAIGHT),          # boundary
    (-EPS2 + 1e-9, Mode.STRAIGHT),
    (-EPS2 - 1e-9, Mode.LEFT),
    (-EPS2 - 3, Mode.LEFT),
])
def test_straight_guards(e, expected):
    new, _ = step(in_mode(Mode.STRAIGHT), t=2.0, e=e)
    assert new.mode is expected


def test_start_while_straight_changes_nothing():
    state = in_mode(Mode.STRAIGHT, entered_at=1.0)
    new, _ = step(state, t=2.0, e=0.0, start=True)
    assert new == state
    new, _ = step(state, t=2.0, e=EPS2 + 1, start=True)
    assert new.mode is Mode.RIGHT


# --- right ---------------------------------------------------------------------------------
@pytest.mark.parametrize(('e', 'expected'), [
    (EPS1 - 1e-9, Mode.STRAIGHT),
    (0.0, Mode.STRAIGHT),
    (-(EPS1 - 1e-9), Mode.STRAIGHT),
    (EPS1, Mode.RIGHT),              # boundary: |e| == eps1 is not < eps1
    (-EPS1, Mode.RIGHT),             # boundary on the other side
    (EPS2, Mode.RIGHT),
    (EPS2 + 5, Mode.RIGHT),
    (-EPS2, Mode.RIGHT),             # boundary: e == -eps2 is not < -eps2
    (-EPS2 - 1e-9, Mode.LEFT),
    (-EPS2 - 5, Mode.LEFT),
])
def test_right_guards(e, expected):
    new, _ = step(in_mode(Mode.RIGHT), t=2.0, e=e)
    assert new.mode is expected


# --- left ----------------------------------------------------------------------------------
@pytest.mark.parametrize(('e', 'expected'), [
    (EPS1 - 1e-9, Mode.STRAIGHT),
    (0.0, Mode.STRAIGHT),
    (-(EPS1 - 1e-9), Mode.STRAIGHT),
    (EPS1, Mode.LEFT),               # boundary
    (-EPS1, Mode.LEFT),              # boundary
    (-EPS2, Mode.LEFT),
    (-EPS2 - 5, Mode.LEFT),
    (EPS2, Mode.LEFT),               # boundary: e == eps2 is not > eps2
    (EPS2 + 1e-9, Mode.RIGHT),
    (EPS2 + 5, Mode.RIGHT),
])
def test_left_guards(e, expected):
    new, _ = step(in_mode(Mode.LEFT), t=2.0, e=e)
    assert new.mode is expected


@pytest.mark.parametrize(('mode', 'e', 'expected'), [
    (Mode.STRAIGHT, EPS2 + 1, Mode.RIGHT),
    (Mode.STRAIGHT, -EPS2 - 1, Mode.LEFT),
    (Mode.RIGHT, 0.0, Mode.STRAIGHT),
    (Mode.RIGHT, -EPS2 - 1, Mode.LEFT),
    (Mode.LEFT, 0.0, Mode.STRAIGHT),
    (Mode.LEFT, EPS2 + 1, Mode.RIGHT),
])
def test_a_transition_restarts_the_state_clock(mode, e, expected):
    new, _ = step(in_mode(mode, entered_at=1.0), t=8.5, e=e)
    assert new.mode is expected
    assert new.entered_at == 8.5


@pytest.mark.parametrize(('mode', 'e'), [
    (Mode.STRAIGHT, 0.0), (Mode.RIGHT, EPS2), (Mode.LEFT, -EPS2), (Mode.TURN_AROUND, 0.0)])
def test_staying_keeps_the_state_clock(mode, e):
    state = in_mode(mode, entered_at=1.0, turn_target=2.0)
    new, _ = step(state, t=8.5, e=e, theta=0.0)
    assert new.mode is mode
    assert new.entered_at == 1.0


# --- outputs -------------------------------------------------------------------------------
@pytest.mark.parametrize('theta', [0.0, 0.3, math.pi / 2, 2.5, -2.0, math.pi])
def test_straight_outputs(theta):
    _, out = step(in_mode(Mode.STRAIGHT), t=2.0, theta=theta, e=0.0)
    assert out.x_velocity == pytest.approx(30 * math.cos(theta))
    assert out.y_velocity == pytest.approx(30 * math.sin(theta))
    assert out.angular_velocity == 0.0
    assert math.hypot(out.x_velocity, out.y_velocity) == pytest.approx(30.0)


def sigmoid_speed(t: float) -> float:
    return 30.0 / (1.0 + math.exp(-(t - 5.0)))


@pytest.mark.parametrize(('mode', 'e', 'rate'), [
    (Mode.RIGHT, EPS2 + 1, +RATE),      # y-down screen: a right turn increases theta
    (Mode.LEFT, -EPS2 - 1, -RATE),
])
@pytest.mark.parametrize('dt', [0.0, 2.5, 5.0, 10.0, 30.0])
def test_turn_outputs_state_clock(mode, e, rate, dt):
    theta = 0.9
    state = in_mode(mode, entered_at=100.0, run_started_at=0.0)
    new, out = step(state, t=100.0 + dt, theta=theta, e=e)
    assert new.mode is mode
    speed = sigmoid_speed(dt)
    assert out.x_velocity == pytest.approx(speed * math.cos(theta), rel=1e-12)
    assert out.y_velocity == pytest.approx(speed * math.sin(theta), rel=1e-12)
    assert out.angular_velocity == pytest.approx(rate)


def test_turn_speed_values():
    assert m.turn_speed(5.0, P) == pytest.approx(15.0)
    assert m.turn_speed(0.0, P) == pytest.approx(30 / (1 + math.e ** 5))
    assert m.turn_speed(0.0, P) == pytest.approx(0.2008, abs=1e-4)
    assert m.turn_speed(10.0, P) == pytest.approx(29.7992, abs=1e-4)
    assert m.turn_speed(1000.0, P) == pytest.approx(30.0)
    assert m.turn_speed(2.0, AgvParams(straight_speed=60.0)) == pytest.approx(
        2 * m.turn_speed(2.0, P))


@pytest.mark.parametrize('t', [-700.0, -705.0, -1e4, -1e308, -math.inf])
def test_turn_speed_overflow_safe(t):
    v = m.turn_speed(t, P)
    assert v >= 0.0
    assert v < 1e-290


def test_turn_speed_is_monotonic():
    values = [m.turn_speed(t / 4, P) for t in range(-80, 120)]
    assert all(a <= b for a, b in itertools.pairwise(values))


def test_entering_a_turn_state_clock_starts_at_zero():
    # At the tick of the transition the speed is the sigmoid at t = 0 (a crawl).
    state, _ = step(m.initial_state(), t=0.0, start=True)
    state, out = step(state, t=20.0, e=EPS2 + 1, theta=0.0)
    assert state.mode is Mode.RIGHT
    assert out.x_velocity == pytest.approx(sigmoid_speed(0.0))
    state, out = step(state, t=25.0, e=EPS2 + 1, theta=0.0)
    assert out.x_velocity == pytest.approx(15.0)


@pytest.mark.parametrize(('t', 'expected'), [(7.0, 15.0), (2.0, sigmoid_speed(0.0)),
                                             (12.0, sigmoid_speed(10.0))])
def test_run_clock_counts_from_the_first_start(t, expected):
    params = AgvParams(turn_clock='run')
    state, _ = step(m.initial_state(), params, t=2.0, start=True)
    if t > 2.0:
        state, _ = step(state, params, t=t - 0.5, e=0.0)
    state, out = step(state, params, t=t, e=EPS2 + 1, theta=0.0)
    assert state.mode is Mode.RIGHT
    assert out.x_velocity == pytest.approx(expected)
    assert out.angular_velocity == pytest.approx(RATE)


def test_run_clock_ignores_when_the_turn_was_entered():
    params = AgvParams(turn_clock='run')
    state = in_mode(Mode.LEFT, entered_at=50.0, run_started_at=0.0)
    _, out = step(state, params, t=50.0, e=-EPS2 - 1, theta=0.0)
    assert out.x_velocity == pytest.approx(sigmoid_speed(50.0))
    assert out.angular_velocity == pytest.approx(-RATE)


def test_run_clock_overflow_safe_for_very_negative_t():
    params = AgvParams(turn_clock='run')
    state = in_mode(Mode.RIGHT, entered_at=0.0, run_started_at=1e308)
    _, out = step(state, params, t=0.0, e=EPS2 + 1, theta=0.0)
    assert out.x_velocity == 0.0
    assert out.angular_velocity == pytest.approx(RATE)


def test_stop_outputs_are_zero():
    _, out = step(m.initial_state(), t=1.0, theta=1.0, e=3.0)
    assert (out.x_velocity, out.y_velocity, out.angular_velocity) == (0.0, 0.0, 0.0)


# --- turn_around ---------------------------------------------------------------------------
@pytest.mark.parametrize('mode', ALL_MODES)
@pytest.mark.parametrize('theta', [0.0, 1.0, -2.5, math.pi])
def test_turn_around_from_every_state(mode, theta):
    new, out = step(in_mode(mode, turn_target=9.0), t=5.0, theta=theta, e=EPS2 + 3,
                    turn_around=True)
    assert new.mode is Mode.TURN_AROUND
    assert new.entered_at == 5.0
    assert new.turn_target == pytest.approx(m.wrap_angle(theta + math.pi))
    assert abs(m.wrap_angle(new.turn_target - theta)) == pytest.approx(math.pi)
    assert out.x_velocity == 0.0
    assert out.y_velocity == 0.0
    assert abs(out.angular_velocity) == pytest.approx(P.turn_around_rate)
    assert new.run_started_at is not None


def test_turn_around_wins_over_start_and_guards():
    new, _ = step(m.initial_state(), t=1.0, start=True, turn_around=True, e=-50.0)
    assert new.mode is Mode.TURN_AROUND


def run_turn_around(theta0: float, ticks: int = 200):
    """Turn in place with an ideal integrator; returns (states, outputs, thetas)."""
    dt = 0.1
    state, out = step(in_mode(Mode.STRAIGHT), t=0.0, theta=theta0, turn_around=True)
    states, outs, thetas = [state], [out], [theta0]
    theta = theta0
    for k in range(1, ticks):
        theta += out.angular_velocity * dt
        state, out = step(state, t=k * dt, theta=theta, e=0.0)
        states.append(state)
        outs.append(out)
        thetas.append(theta)
        if state.mode is not Mode.TURN_AROUND:
            break
    return states, outs, thetas


@pytest.mark.parametrize('theta0', [0.0, 0.7, -1.9, math.pi / 2, 3.0])
def test_turn_around_completes_into_straight(theta0):
    states, outs, thetas = run_turn_around(theta0)
    assert states[-1].mode is Mode.STRAIGHT, 'turn_around never completed'
    assert all(s.mode is Mode.TURN_AROUND for s in states[:-1])
    for o in outs[:-1]:
        assert (o.x_velocity, o.y_velocity) == (0.0, 0.0)
        assert abs(o.angular_velocity) == pytest.approx(P.turn_around_rate)
    final = thetas[-1]
    assert abs(m.wrap_angle(final - (theta0 + math.pi))) <= P.turn_around_tolerance
    # The completing tick outputs the straight refinement at the new heading.
    assert outs[-1].x_velocity == pytest.approx(30 * math.cos(final))
    assert outs[-1].y_velocity == pytest.approx(30 * math.sin(final))
    assert outs[-1].angular_velocity == 0.0
    expected_ticks = math.pi / (P.turn_around_rate * 0.1)
    assert len(states) == pytest.approx(expected_ticks, abs=2)


def test_turn_around_tolerance_boundary():
    target = 1.0
    state = in_mode(Mode.TURN_AROUND, entered_at=0.0, turn_target=target)
    tol = P.turn_around_tolerance
    # (wrap_angle rounds by an ulp of pi, so the boundary is probed 1e-9 either side)
    for theta in (target - tol + 1e-9, target + tol - 1e-9, target):
        new, _ = step(state, t=1.0, theta=theta)
        assert new.mode is Mode.STRAIGHT, theta
    for theta in (target - tol - 1e-9, target + tol + 1e-9, target + 1.0):
        new, out = step(state, t=1.0, theta=theta)
        assert new.mode is Mode.TURN_AROUND, theta
        assert (out.x_velocity, out.y_velocity) == (0.0, 0.0)


def test_turn_around_rotates_towards_the_target_either_way():
    state = in_mode(Mode.TURN_AROUND, turn_target=1.0)
    _, out = step(state, t=1.0, theta=0.5)
    assert out.angular_velocity == pytest.approx(+P.turn_around_rate)
    _, out = step(state, t=1.0, theta=1.5)          # overshot: back the other way
    assert out.angular_velocity == pytest.approx(-P.turn_around_rate)
    # Across the +-pi seam the short way round is taken.
    state = in_mode(Mode.TURN_AROUND, turn_target=math.pi - 0.1)
    _, out = step(state, t=1.0, theta=-math.pi + 0.1)
    assert out.angular_velocity == pytest.approx(-P.turn_around_rate)


def test_stop_aborts_turn_around():
    states, _, _ = run_turn_around(0.0, ticks=5)
    assert states[-1].mode is Mode.TURN_AROUND
    new, out = step(states[-1], t=1.0, theta=0.4, stop=True)
    assert new.mode is Mode.STOP
    assert (out.x_velocity, out.y_velocity, out.angular_velocity) == (0.0, 0.0, 0.0)
    # and it stays stopped at the old target heading without a start
    new, out = step(new, t=1.1, theta=math.pi)
    assert new.mode is Mode.STOP


def test_turn_around_again_retargets():
    state = in_mode(Mode.TURN_AROUND, turn_target=0.0)
    new, _ = step(state, t=2.0, theta=1.0, turn_around=True)
    assert new.turn_target == pytest.approx(m.wrap_angle(1.0 + math.pi))
    assert new.entered_at == 2.0


@pytest.mark.parametrize(('a', 'expected'), [
    (0.0, 0.0), (math.pi, math.pi), (-math.pi, math.pi), (3 * math.pi, math.pi),
    (2 * math.pi, 0.0), (-0.5, -0.5), (7.0, 7.0 - 2 * math.pi)])
def test_wrap_angle(a, expected):
    assert m.wrap_angle(a) == pytest.approx(expected, abs=1e-12)
    assert -math.pi < m.wrap_angle(a) <= math.pi


# --- parameters ----------------------------------------------------------------------------
@pytest.mark.parametrize('kw', [
    {'epsilon_1': 0.0},
    {'epsilon_1': -1.0},
    {'epsilon_1': 11.0, 'epsilon_2': 10.0},
    {'epsilon_1': math.nan},
    {'turn_clock': 'wall'},
    {'turn_clock': ''},
    {'straight_speed': 0.0},
    {'straight_speed': -30.0},
    {'straight_speed': math.inf},
    {'straight_speed': math.nan},
    {'turn_rate': 0.0},
    {'turn_rate': -1.0},
    {'turn_rate': math.inf},
    {'turn_around_rate': 0.0},
    {'turn_around_rate': math.nan},
    {'turn_around_tolerance': 0.0},
    {'turn_around_tolerance': -0.1},
])
def test_params_validation(kw):
    with pytest.raises(ValueError):
        AgvParams(**kw)


def test_params_valid_edge_cases():
    assert AgvParams(epsilon_1=10.0, epsilon_2=10.0).epsilon_1 == 10.0
    assert AgvParams(turn_clock='run').turn_clock == 'run'


# --- closed loop ---------------------------------------------------------------------------
def circle_track(radius: float = 200.0, n: int = 360):
    cx, cy = 400.0, 300.0
    angles = [2 * math.pi * k / n for k in range(n)]
    pts = [(cx + radius * math.cos(a), cy + radius * math.sin(a)) for a in angles]
    return build_track('circle', pts, 17.0, (cx - radius, cy), {1: (cx + radius, cy)})


def test_closed_loop_completes_a_lap_on_a_circle():
    """The default machine (state clock) drives a lap of a 200 ft circle, 0.1 s ticks,
    unicycle kinematics integrated in 10 substeps per tick."""
    track = circle_track()
    dt, substeps = 0.1, 10
    x, y = track.pickup.stop_x, track.pickup.stop_y
    theta = track.start_heading
    state = m.initial_state()
    hint = None
    last_s = track.project(x, y).s
    progress, max_e, t = 0.0, 0.0, 0.0
    modes = set()
    for k in range(3000):
        p = track.project(x, y, hint)
        hint = p.segment
        e = track.displacement(x, y, theta, hint)
        d = (p.s - last_s + track.length / 2) % track.length - track.length / 2
        progress += d
        last_s = p.s
        max_e = max(max_e, abs(e))
        if progress >= track.length:
            break
        state, out = m.react(state, AgvInputs(t=t, x=x, y=y, theta=theta, e=e,
                                              start=(k == 0)), P)
        modes.add(state.mode)
        # forward speed along the heading the command was computed for
        v = out.x_velocity * math.cos(theta) + out.y_velocity * math.sin(theta)
        h = dt / substeps
        for _ in range(substeps):
            x += v * math.cos(theta) * h
            y += v * math.sin(theta) * h
            theta += out.angular_velocity * h
        t += dt
    msg = f'progress {progress:.0f}/{track.length:.0f} ft in {t:.1f} s, max |e| {max_e:.2f} ft'
    assert progress >= track.length, 'no full lap: ' + msg
    assert max_e < 2 * EPS2, msg
    assert t < 200.0, msg
    assert {Mode.STRAIGHT, Mode.LEFT} <= modes, msg
