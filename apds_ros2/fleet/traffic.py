"""The fleet's traffic rule, pure (docs/fleet.md, "The traffic rule", has why it is safe).

**One-way flow with a headway.** Every vehicle of a fleet drives the same way round (the way
the track's start heading points, ``FLOW``), so no two ever meet head on, and the DS plans
every leg that way (delivery/machine.py, direction rule ``one_way``). A vehicle is *held*
(its AGV commands zero velocities) while another vehicle is ahead of it, along the road in the
flow direction, within ``headway`` ft of arc, or within ``headway`` ft in a straight line in
front of it (the second covers a curve, where the chord is shorter than the arc). Held, it
waits; the one ahead is never held by the one behind, so the leader of any queue moves on as
soon as its own task lets it (a delivery's stand, a pickup, a wait for work at the station).

Why no two come closer than the judge's ``safety_distance`` (ecs/fleet_judge.py, 20 ft): the
AGV hears the poses of step k and its command takes effect for step k+1, so a follower at
full speed closes at most 2 steps x 3 ft = 6 ft on a stopped leader before it stands; the
headway (40 ft) less that is still above the safety distance with room for the lateral
offset |e| <= eps2 of both. Why it cannot deadlock: every held vehicle waits for the one
ahead of it; a cycle of waits would need every vehicle within a headway of the next all round
the loop, N x headway >= the track's length, which ``road_capacity`` refuses; the rest is the
dispatcher's FIFO (scheduler/fleet.py): only the vehicle at the head of the station's queue is
ever free, so no vehicle with work waits behind an idle one.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

from apds_ros2.track.geometry import CCW, Track

DEFAULT_HEADWAY_FT = 40.0
DEFAULT_START_SPACING_FT = 60.0


@dataclass(frozen=True)
class TrafficParams:
    headway: float = DEFAULT_HEADWAY_FT          # ft: hold while the next one is this close
    start_spacing: float = DEFAULT_START_SPACING_FT   # ft of arc between default start poses

    def __post_init__(self) -> None:
        for name in ('headway', 'start_spacing'):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ValueError(f'{name} must be a positive number of feet, got {value!r}')


_FLOWS: dict[int, tuple[Track, int]] = {}   # id(track) -> (track, its flow): asked each step


def flow(track: Track) -> int:
    """The one direction of a fleet: the way the start heading points at the pickup."""
    known = _FLOWS.get(id(track))
    if known is None or known[0] is not track:
        going = track.travel_direction(track.project(track.pickup.x, track.pickup.y).s,
                                       track.start_heading)
        known = _FLOWS[id(track)] = (track, going)
    return known[1]


def holds(track: Track, places: Sequence[tuple[float, float, float, float]],
          params: TrafficParams) -> list[bool]:
    """For each vehicle of ``places`` (x, y, theta, s: its pose and the arc length of its
    projection on the centreline, as the ECS publishes them), whether it must wait: another
    is within the headway ahead of it, along the road in the flow direction or straight
    ahead. O(N^2) for N vehicles, no projection."""
    going, length, headway = flow(track), track.length, params.headway
    out = []
    for i, (x, y, theta, s) in enumerate(places):
        hx, hy = math.cos(theta), math.sin(theta)
        wait = False
        for j, (ox, oy, _, os_) in enumerate(places):
            if i == j:
                continue
            ahead = ((os_ - s) if going > 0 else (s - os_)) % length
            dx, dy = ox - x, oy - y
            if (0.0 < ahead <= headway or (
                    dx * dx + dy * dy <= headway * headway and dx * hx + dy * hy > 0.0)):
                wait = True
                break
        out.append(wait)
    return out


def road_capacity(track: Track, params: TrafficParams) -> int:
    """The most vehicles the road holds under the rule: fewer than one per start spacing
    (and a spacing above the headway), so that no cycle of waits can close round the loop."""
    return max(1, math.ceil(track.length / max(params.start_spacing, params.headway)) - 1)


def start_poses(track: Track, count: int, first: tuple[float, float, float] | None,
                params: TrafficParams) -> list[tuple[float, float, float]]:
    """Default start poses: vehicle 1 at ``first`` (default the pickup station, facing the
    start heading), each next one ``start_spacing`` ft behind the one before along the
    centreline, facing the flow."""
    x0, y0, th0 = first if first is not None else (track.pickup.x, track.pickup.y,
                                                   track.start_heading)
    going = flow(track)
    s0 = track.project(x0, y0).s
    poses = [(float(x0), float(y0), float(th0))]
    for k in range(1, count):
        s = s0 - going * k * params.start_spacing
        x, y = track.point_at(s)
        poses.append((float(x), float(y), track.heading_at(s, going)))
    return poses


def start_problem(track: Track, poses: Sequence[tuple[float, float, float]],
                  params: TrafficParams, safety_distance: float) -> str | None:
    """Why a fleet cannot start from ``poses`` (None: it can): more vehicles than the road
    holds, or two start poses closer than the headway (the rule would hold both at once or
    the judge find them in violation from the start)."""
    capacity = road_capacity(track, params)
    if len(poses) > capacity:
        return (f'{len(poses)} vehicles are more than the road holds: at most {capacity} on '
                f'{track.length:.0f} ft with a spacing of '
                f'{max(params.start_spacing, params.headway):g} ft')
    least = max(safety_distance, params.headway)
    for i, a in enumerate(poses):
        for j in range(i + 1, len(poses)):
            b = poses[j]
            d = math.hypot(a[0] - b[0], a[1] - b[1])
            if d <= least:
                return (f'vehicles {i + 1} and {j + 1} start {d:.1f} ft apart: start poses '
                        f'must be more than {least:g} ft apart')
    return None


__all__ = ['CCW', 'TrafficParams', 'flow', 'holds', 'road_capacity', 'start_poses',
           'start_problem']
