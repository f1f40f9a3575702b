"""Why two thresholds? The AGV driven alone on the course track with several (eps1, eps2).

The AGV machine (apds_ros2/agv/machine.py) leaves straight for left/right when |e| > eps2 and
goes back to straight only when |e| < eps1. With eps1 < eps2 that is hysteresis: between the
two thresholds the machine keeps its mode. With eps1 = eps2 there is no band: the first tick
a turn brings |e| back under the threshold the machine goes straight, |e| grows past it again
a tick or two later, and it turns again, so it chatters between straight and a turn; and
since every entry into left/right restarts the turn speed 30/(1+e^-(t-5)) from 0.2 ft/s, the
chattering AGV crawls.

``drive`` closes the AGV's loop with the ECS world alone, with the same one-step link as the
composition (the AGV reacts at step k to the pose at t_k; its velocity moves the world from
step k+1): a start at t = 0 and nothing else, so it goes round counter-clockwise for
``duration`` s. It counts the mode switches among straight/left/right, the largest |e|, and
the lap times (from the arc length the AGV progresses along the centreline). ``table1``
measures the same on the whole composition's Table 1 run (modes read back from the trace).
"""

from __future__ import annotations

import itertools
import math
import random
from collections.abc import Sequence
from typing import Any

from apds_ros2 import constants as c
from apds_ros2.agv import machine as agv
from apds_ros2.ecs.world import World
from apds_ros2.system.offline import OfflineOptions, run_offline
from apds_ros2.track.geometry import Track, default_track

STEP = c.CONTROL_PERIOD_S
DRIVING = ('straight', 'left', 'right')
DEFAULT_PAIRS = ((7.0, 10.0), (10.0, 10.0), (7.0, 7.0))
DEFAULT_NOISE = (0.0, 0.5, 1.0)
CHATTER_TICKS = 2     # a mode held this many ticks or fewer (0.2 s) counts as chatter


def drive(eps1: float, eps2: float, duration: float = 600.0, turn_clock: str = 'state',
          track: Track | None = None, noise: float = 0.0, seed: int = 0) -> dict[str, Any]:
    """The AGV alone for ``duration`` s with thresholds (eps1, eps2); its measurements.
    ``noise``: the standard deviation (ft) of Gaussian noise added to the e the AGV reads
    (seeded by ``seed``; the world's own e, and so max |e|, stay exact)."""
    track = track or default_track()
    rng = random.Random(seed)
    params = agv.AgvParams(epsilon_1=eps1, epsilon_2=eps2, turn_clock=turn_clock)
    world = World(track)
    state, velocity = agv.initial_state(), None
    modes: list[str] = []
    steps = round(duration / STEP)
    for k in range(steps + 1):
        t = k * STEP
        if velocity is not None:
            world.set_velocity(velocity.x_velocity, velocity.y_velocity,
                               velocity.angular_velocity)
        if k > 0:
            world.advance(STEP, now=t)
        if k == steps:
            break
        state, velocity = agv.react(state, agv.AgvInputs(
            t=t, x=world.x, y=world.y, theta=world.theta,
            e=world.e + (rng.gauss(0.0, noise) if noise > 0 else 0.0), start=k == 0), params)
        modes.append(state.mode.value)
    return {**measure(world, modes, eps1, eps2, duration, turn_clock), 'noise': noise,
            'seed': seed}


def switches(modes: Sequence[str]) -> int:
    """Transitions between two different driving modes (straight, left, right)."""
    driving = [m for m in modes if m in DRIVING]
    return sum(a != b for a, b in itertools.pairwise(driving))


def dwells(modes: Sequence[str]) -> list[tuple[str, int]]:
    """(mode, ticks held) for each stretch of one mode."""
    return [(m, len(list(g))) for m, g in itertools.groupby(modes)]


def chatter(modes: Sequence[str]) -> int:
    """Stretches of a driving mode held ``CHATTER_TICKS`` ticks or less between two other
    driving modes (a stop or a turn-around on either side is the DS's doing, not chatter)."""
    runs = dwells(modes)
    return sum(m in DRIVING and ticks <= CHATTER_TICKS and a in DRIVING and b in DRIVING
               for (a, _), (m, ticks), (b, _) in zip(runs, runs[1:], runs[2:], strict=False))


def progress(world_trace: Sequence[Sequence[float]], track: Track) -> list[tuple[float, float]]:
    """(t, arc length travelled counter-clockwise so far) per trace row."""
    out, hint, total, last = [], None, 0.0, None
    half = track.length / 2
    for t, x, y, *_ in world_trace:
        p = track.project(x, y, hint)
        hint = p.segment
        if last is not None:
            d = (p.s - last) % track.length
            total += d - track.length if d > half else d
        last = p.s
        out.append((t, total))
    return out


def lap_times(world_trace: Sequence[Sequence[float]], track: Track) -> list[float]:
    """Seconds each completed lap took (first crossing of k track lengths)."""
    marks, k = [0.0], 1
    for t, s in progress(world_trace, track):
        while s >= k * track.length:
            marks.append(t)
            k += 1
    return [b - a for a, b in itertools.pairwise(marks)]


def measure(world: World, modes: Sequence[str], eps1: float, eps2: float, duration: float,
            turn_clock: str) -> dict[str, Any]:
    laps = lap_times(world.trace, world.track)
    travelled = progress(world.trace, world.track)[-1][1]
    driving = [m for m in modes if m in DRIVING]
    n = switches(modes)
    return {
        'eps1': eps1, 'eps2': eps2, 'turn_clock': turn_clock, 'duration': duration,
        'switches': n, 'switches_per_minute': round(n / (duration / 60.0), 2),
        'chatter': chatter(modes),
        'turn_entries': sum(b != a and b != 'straight'
                            for a, b in itertools.pairwise(driving)),
        'time_share': {m: round(driving.count(m) / max(1, len(driving)), 4) for m in DRIVING},
        'max_abs_e': round(world.max_abs_e, 3),
        'time_beyond_half_width': round(world.time_beyond_half_width, 2),
        'laps': len(laps), 'lap_times': [round(x, 1) for x in laps],
        'mean_lap_time': round(sum(laps) / len(laps), 1) if laps else None,
        'distance': round(travelled, 1), 'track_length': round(world.track.length, 2),
        'mean_speed': round(travelled / duration, 2),
    }


def modes_from_trace(trace: Sequence[Sequence[float]], params: agv.AgvParams) -> list[str]:
    """The AGV's mode during each step, read back from the world's pose trace: the pose
    change over step k is the refinement output at k-1, which names its mode (theta' =
    +-turn_rate: right/left, +-turn_around_rate: turn_around, none and no move: stop)."""
    modes = []
    for a, b in itertools.pairwise(trace):
        dt = b[0] - a[0]
        rate = (b[3] - a[3]) / dt
        moved = math.hypot(b[1] - a[1], b[2] - a[2]) > 1e-9
        if abs(rate - params.turn_rate) < 1e-6:
            modes.append('right')
        elif abs(rate + params.turn_rate) < 1e-6:
            modes.append('left')
        elif abs(abs(rate) - params.turn_around_rate) < 1e-6:
            modes.append('turn_around')
        else:
            modes.append('straight' if moved else 'stop')
    return modes


def table1(eps1: float, eps2: float, algorithm: str = c.FCFS,
           turn_clock: str = 'state') -> dict[str, Any]:
    """Table 1 through the whole composition with thresholds (eps1, eps2)."""
    params = agv.AgvParams(epsilon_1=eps1, epsilon_2=eps2, turn_clock=turn_clock)
    r = run_offline(OfflineOptions(algorithm=algorithm, agv=params))
    modes = modes_from_trace(r['trace'], params)
    n = switches(modes)
    return {'eps1': eps1, 'eps2': eps2, 'algorithm': algorithm, 'complete': r['complete'],
            'sim_time': round(r['time'], 1), 'switches': n,
            'chatter': chatter(modes),
            'switches_per_minute': round(n / (r['time'] / 60.0), 2),
            'max_abs_e': round(r['displacement']['max_abs'], 3),
            'makespan': None if r['makespan'] is None else round(r['makespan'], 1),
            'max_lateness': None if r['max_lateness'] is None else round(r['max_lateness'], 1)}


def per_lap(r: dict[str, Any]) -> float | None:
    """Switches per lap (per track length travelled)."""
    if not r['distance']:
        return None
    return r['switches'] / (r['distance'] / r['track_length'])
