"""The judge's watch on the vehicle (the World keeps the packages): how far off the track it is,
when it is off the track and back, when it is lost, and how often it turned around in place.
Pure: no ROS, no I/O, no clock reads; the World calls it at every physics substep.

**Lost** (docs/simulator.md, "The judge"): |e| beyond ``reach_limit`` = the arrival radius
(45 ft) + the largest distance of any place's labelled point from the centreline. The pickup
and delivered rules need the AGV within the arrival radius of the labelled point, so beyond
that limit no place is within reach (triangle inequality: the distance to a labelled point is
at least |e| minus that point's own distance from the centreline): the AGV can neither pick
up nor deliver, and the spec's controller, which steers to hold |e| within eps2 = 10 ft, has
lost the road. It takes no time beyond it: the first substep past the limit decides.

**Turn-arounds**: intervals of turning in place (vx = vy = 0, omega != 0) that turn through at
least a quarter turn, each counted once: a turn-around is half a turn; a quarter keeps a sliver
of in-place rotation (velocity components arriving one by one in realtime mode) from counting.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from apds_ros2.track.geometry import Track

OFF_TRACK = 'off_track'
BACK_ON_TRACK = 'back_on_track'
LOST = 'lost'
TURN_AROUND_MIN_RAD = math.pi / 2     # in-place rotation that counts as a turn-around


def reach_limit(track: Track, arrival_radius: float) -> float:
    """|e| beyond which no place of ``track`` is within ``arrival_radius`` (ft)."""
    places = [track.pickup, *track.houses.values()]
    return arrival_radius + max(math.hypot(p.x - p.stop_x, p.y - p.stop_y) for p in places)


@dataclass
class Judge:
    """The vehicle's record: ``observe`` each substep's e, ``rotate`` each step's motion."""

    off_track_limit: float      # ft: |e| beyond it is off the track (an event each time)
    lost_limit: float           # ft: |e| beyond it is lost (once; the run ends)
    half_width: float           # ft: the road's edge
    max_abs_e: float = 0.0
    time_beyond_limit: float = 0.0
    time_beyond_half_width: float = 0.0
    off_track: bool = False
    lost: dict[str, Any] | None = None      # {time, e} of the first substep beyond lost_limit
    turn_arounds: int = 0
    off_track_events: int = 0
    _spun: float = 0.0          # rad turned in place in the current interval

    def observe(self, t: float, e: float, h: float) -> list[tuple[str, str, str]]:
        """Substep at ``t`` (``h`` s long) with displacement ``e``: the events it decides,
        as (kind, reason, detail)."""
        a, events = abs(e), []
        self.max_abs_e = max(self.max_abs_e, a)
        if a > self.off_track_limit:
            self.time_beyond_limit += h
        if a > self.half_width:
            self.time_beyond_half_width += h
        if a > self.off_track_limit and not self.off_track:
            self.off_track = True
            self.off_track_events += 1
            events.append((OFF_TRACK, f'|e| > off-track limit {self.off_track_limit:g} ft',
                           f'e = {e:.3f} ft'))
        elif a <= self.off_track_limit and self.off_track:
            self.off_track = False
            events.append((BACK_ON_TRACK, '', f'e = {e:.3f} ft'))
        if a > self.lost_limit and self.lost is None:
            self.lost = {'time': t, 'e': e}
            events.append((LOST, f'|e| > lost limit {self.lost_limit:.1f} ft: no place is '
                                 'within reach', f'e = {e:.3f} ft'))
        return events

    def rotate(self, vx: float, vy: float, omega: float, dt: float) -> None:
        """A step of ``dt`` s at these velocities: turning in place, or not."""
        if vx == 0.0 and vy == 0.0 and omega != 0.0:
            before, self._spun = self._spun, self._spun + abs(omega) * dt
            if before < TURN_AROUND_MIN_RAD <= self._spun:
                self.turn_arounds += 1
        else:
            self._spun = 0.0

    def as_dict(self) -> dict[str, Any]:
        """The displacement block of the results."""
        return {'max_abs': self.max_abs_e, 'off_track_limit': self.off_track_limit,
                'half_width': self.half_width, 'lost_limit': self.lost_limit,
                'time_beyond_limit': self.time_beyond_limit,
                'time_beyond_half_width': self.time_beyond_half_width,
                'off_track_events': self.off_track_events}
