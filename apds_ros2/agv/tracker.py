"""A tracking controller for the AGV, swappable for the spec's machine (``controller:
tracker`` on the AGV node): the same inputs (start, stop, turn_around, x, y, theta, e), the
same outputs (x', y', theta'), the same top speed of 30 ft/s.

The spec's machine only steers once |e| passes eps2 = 10 ft, more than the track's half-width
(8.6 ft), and then pivots at pi/16 rad/s while crawling: it leaves the drawn road at sharp
bends and laps at about a third of full speed. This one drives at full speed and steers all
the time, proportionally to e and its rate (a PD law): theta' = kp*e + kd*de/dt. Since e > 0
means the track lies to the right and a right turn increases theta on the y-down screen, the
law needs no sign change. With the lateral error a double integrator at speed v, the gains
give the closed loop s^2 + v*kd*s + v*kp: at v = 30 ft/s, kp = 0.2 and kd = 0.13 put its
poles at a natural frequency of 2.4 rad/s with damping 0.8, well inside what a 0.1 s control
period with one period of delay can carry; the steady error in the sharpest bend (radius
~41 ft, theta' = 0.73 rad/s) is 0.73/0.2 = 3.7 ft.

States: stop, straight (tracking), turn_around — the values of ``machine.Mode``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

from apds_ros2 import constants as c
from apds_ros2.agv.machine import AgvInputs, AgvOutputs, Mode, wrap_angle


@dataclass(frozen=True)
class TrackerParams:
    speed: float = c.STRAIGHT_SPEED_FTPS     # ft/s, the spec's top speed
    kp: float = 0.2                          # rad/s per ft of e
    kd: float = 0.13                         # rad/s per ft/s of de/dt
    max_rate: float = 2.0                    # rad/s, a bound on theta'
    turn_around_rate: float = math.pi / 8    # rad/s while turning in place
    turn_around_tolerance: float = 0.03      # rad

    def __post_init__(self) -> None:
        for name in ('speed', 'kp', 'max_rate', 'turn_around_rate', 'turn_around_tolerance'):
            value = getattr(self, name)
            if not (value > 0 and math.isfinite(value)):
                raise ValueError(f'{name} must be a positive number, not {value!r}')
        if not (self.kd >= 0 and math.isfinite(self.kd)):
            raise ValueError(f'kd must be a non-negative number, not {self.kd!r}')


@dataclass(frozen=True)
class TrackerState:
    mode: Mode = Mode.STOP
    entered_at: float = 0.0
    turn_target: float = 0.0
    last_e: float | None = None      # e and t of the previous tracking tick, for de/dt
    last_t: float | None = None


def initial_state() -> TrackerState:
    return TrackerState()


def react(state: TrackerState, inp: AgvInputs,
          params: TrackerParams) -> tuple[TrackerState, AgvOutputs]:
    """One reaction: stop and turn_around as in the spec's machine, else the PD law."""
    if inp.stop:
        return TrackerState(mode=Mode.STOP, entered_at=inp.t), AgvOutputs()
    mode = state.mode
    if inp.turn_around:
        state = TrackerState(mode=Mode.TURN_AROUND, entered_at=inp.t,
                             turn_target=wrap_angle(inp.theta + math.pi))
        mode = Mode.TURN_AROUND
    elif mode is Mode.STOP and inp.start:
        state, mode = TrackerState(mode=Mode.STRAIGHT, entered_at=inp.t), Mode.STRAIGHT
    if mode is Mode.STOP:
        return state, AgvOutputs()
    if mode is Mode.TURN_AROUND:
        remaining = wrap_angle(state.turn_target - inp.theta)
        if abs(remaining) > params.turn_around_tolerance:
            return state, AgvOutputs(
                angular_velocity=math.copysign(params.turn_around_rate, remaining))
        state = TrackerState(mode=Mode.STRAIGHT, entered_at=inp.t)
    rate = 0.0
    if state.last_e is not None and inp.t > state.last_t:
        rate = (inp.e - state.last_e) / (inp.t - state.last_t)
    omega = max(-params.max_rate, min(params.max_rate, params.kp * inp.e + params.kd * rate))
    state = replace(state, last_e=inp.e, last_t=inp.t)
    return state, AgvOutputs(x_velocity=params.speed * math.cos(inp.theta),
                             y_velocity=params.speed * math.sin(inp.theta),
                             angular_velocity=omega)
