"""The AGV state machine: Lee & Seshia's Fig. 4.13 with the spec's numbers, as a Mealy machine.

States stop, straight, left, right (Fig. 2 of the spec), plus turn_around, which the delivery
service needs to change travel direction between legs. One ``react`` per control tick: state
and inputs in, next state and outputs out; no I/O, no clock reads (time is an input).

The spec's changes to the figure: speed 30 ft/s in straight and 30/(1+e^-(t-5)) in left and
right, turn rate pi/16 instead of pi, eps1 = 7 ft, eps2 = 10 ft. The figure is drawn with y
up; the course screen has y down, so a right turn (clockwise on screen) *increases* theta:
right has theta' = +pi/16 and left theta' = -pi/16, while the guards keep the figure's signs
(e > 0 means the track lies to the AGV's right, so the AGV turns right).

The spec leaves open what t is in the turn speed: ``turn_clock='state'`` counts from entering
the turn state (the AGV slows to a crawl, pivots and accelerates back), ``'run'`` counts from
the start of the run (after ~10 s every turn is at full speed). docs/agv.md measures both.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from enum import StrEnum

from apds_ros2 import constants as c


class Mode(StrEnum):
    """The machine's states; the values are AgvState.STATE_* of apds_interfaces."""

    STOP = 'stop'
    STRAIGHT = 'straight'
    LEFT = 'left'
    RIGHT = 'right'
    TURN_AROUND = 'turn_around'


TURN_CLOCKS = ('state', 'run')


@dataclass(frozen=True)
class AgvParams:
    """The machine's constants; defaults are the spec's."""

    epsilon_1: float = c.EPSILON_1_FT          # ft: back to straight when |e| < eps1
    epsilon_2: float = c.EPSILON_2_FT          # ft: start turning when |e| > eps2
    straight_speed: float = c.STRAIGHT_SPEED_FTPS   # ft/s in straight; the turn speed's ceiling
    turn_rate: float = c.TURN_RATE_RADPS       # rad/s in left/right
    turn_clock: str = 'state'                  # what t is in 30/(1+e^-(t-5)): see module doc
    turn_around_rate: float = math.pi / 8      # rad/s while turning in place
    turn_around_tolerance: float = 0.03        # rad; > half a tick's rotation, so never skipped

    def __post_init__(self) -> None:
        if not 0 < self.epsilon_1 <= self.epsilon_2:
            raise ValueError('need 0 < epsilon_1 <= epsilon_2')
        if self.turn_clock not in TURN_CLOCKS:
            raise ValueError(f'turn_clock must be one of {TURN_CLOCKS}, not {self.turn_clock!r}')
        for name in ('straight_speed', 'turn_rate', 'turn_around_rate', 'turn_around_tolerance'):
            value = getattr(self, name)
            if not (value > 0 and math.isfinite(value)):
                raise ValueError(f'{name} must be a positive number, not {value!r}')


@dataclass(frozen=True)
class AgvInputs:
    """One tick's inputs: the pure start/stop/turn_around events and the sensed values."""

    t: float                    # s, simulation time of this tick
    x: float = 0.0              # ft
    y: float = 0.0              # ft
    theta: float = 0.0          # rad, heading in the screen frame
    e: float = 0.0              # ft, displacement e(t), > 0 when the track is to the right
    start: bool = False
    stop: bool = False
    turn_around: bool = False
    hold: bool = False          # a fleet's traffic rule: stand while true (Controller.step)


@dataclass(frozen=True)
class AgvOutputs:
    """The velocity command: x' and y' in ft/s, theta' in rad/s."""

    x_velocity: float = 0.0
    y_velocity: float = 0.0
    angular_velocity: float = 0.0


@dataclass(frozen=True)
class AgvState:
    """The machine's state: its mode and when it was entered (for the turn speed's t)."""

    mode: Mode = Mode.STOP
    entered_at: float = 0.0      # s, when the current mode was entered
    run_started_at: float | None = None   # s, the first start (t = 0 of 'run' turn clock)
    turn_target: float = 0.0     # rad, the heading turn_around is heading for


def initial_state() -> AgvState:
    """Fig. 2's initial state: stop."""
    return AgvState()


def wrap_angle(a: float) -> float:
    """An angle in (-pi, pi]."""
    a = math.fmod(a + math.pi, 2 * math.pi)
    if a <= 0:
        a += 2 * math.pi
    return a - math.pi


def turn_speed(t: float, params: AgvParams) -> float:
    """The spec's 30/(1+e^-(t-5)) (with 30 = straight_speed), overflow-safe."""
    z = -(t - 5.0)
    if z > 700:
        return 0.0
    return params.straight_speed / (1.0 + math.exp(z))


def next_mode(state: AgvState, inp: AgvInputs, params: AgvParams) -> Mode:
    """The transition function: Fig. 2's guards, then the added turn_around."""
    mode, e = state.mode, inp.e
    if inp.stop:
        return Mode.STOP
    if inp.turn_around:
        return Mode.TURN_AROUND
    if mode is Mode.STOP:
        return Mode.STRAIGHT if inp.start else Mode.STOP
    if mode is Mode.TURN_AROUND:
        done = abs(wrap_angle(state.turn_target - inp.theta)) <= params.turn_around_tolerance
        return Mode.STRAIGHT if done else Mode.TURN_AROUND
    if mode is Mode.STRAIGHT:
        if e > params.epsilon_2:
            return Mode.RIGHT
        if e < -params.epsilon_2:
            return Mode.LEFT
        return Mode.STRAIGHT
    if mode is Mode.RIGHT:
        if abs(e) < params.epsilon_1:
            return Mode.STRAIGHT
        if e < -params.epsilon_2:
            return Mode.LEFT
        return Mode.RIGHT
    # Mode.LEFT
    if abs(e) < params.epsilon_1:
        return Mode.STRAIGHT
    if e > params.epsilon_2:
        return Mode.RIGHT
    return Mode.LEFT


def outputs_in(state: AgvState, inp: AgvInputs, params: AgvParams) -> AgvOutputs:
    """The refinement of ``state.mode`` (Fig. 2's boxes) evaluated at this tick."""
    mode = state.mode
    if mode is Mode.STOP:
        return AgvOutputs()
    if mode is Mode.TURN_AROUND:
        remaining = wrap_angle(state.turn_target - inp.theta)
        return AgvOutputs(angular_velocity=math.copysign(params.turn_around_rate, remaining))
    if mode is Mode.STRAIGHT:
        speed, rate = params.straight_speed, 0.0
    else:
        if params.turn_clock == 'state':
            t = inp.t - state.entered_at
        else:
            t = inp.t - (state.run_started_at if state.run_started_at is not None else inp.t)
        speed = turn_speed(t, params)
        rate = params.turn_rate if mode is Mode.RIGHT else -params.turn_rate
    return AgvOutputs(x_velocity=speed * math.cos(inp.theta),
                      y_velocity=speed * math.sin(inp.theta),
                      angular_velocity=rate)


def react(state: AgvState, inp: AgvInputs, params: AgvParams) -> tuple[AgvState, AgvOutputs]:
    """One reaction: take the enabled transition, output the destination state's refinement."""
    mode = next_mode(state, inp, params)
    new = state
    if mode is not state.mode or inp.turn_around:
        new = replace(state, mode=mode, entered_at=inp.t)
        if mode is Mode.TURN_AROUND:
            new = replace(new, turn_target=wrap_angle(inp.theta + math.pi))
    if mode is not Mode.STOP and new.run_started_at is None:
        new = replace(new, run_started_at=inp.t)
    return new, outputs_in(new, inp, params)
