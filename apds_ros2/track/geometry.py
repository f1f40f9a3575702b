"""The track as geometry: a closed centreline in feet, screen frame (origin top-left, y down).

Pure (numpy only, no ROS). Arc length s runs counter-clockwise on screen, the way an AGV
leaving the pickup with heading pi/2 (down the left side) goes round; ``load_track`` puts any
centreline into that order. The simulator uses it for e(t), the DS for the shorter way round.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import yaml

CCW = +1   # direction of increasing s: counter-clockwise on screen
CW = -1


class Projection(NamedTuple):
    """Where a point lies relative to the centreline (a named tuple: the simulator makes one
    per physics substep, and a tuple is several times cheaper to make than a frozen
    dataclass)."""

    s: float            # arc length of the nearest centreline point, ft, in [0, length)
    x: float            # that point, ft
    y: float
    offset: float       # signed distance to it, ft: > 0 when the point is left of +s
    tangent: tuple[float, float]   # unit tangent at s, pointing along +s
    segment: int        # index of the segment, a hint for the next projection


@dataclass(frozen=True)
class Place:
    """A labelled point of the course (pickup station or house) and its stop point."""

    name: str
    x: float
    y: float
    s: float            # arc length of its projection onto the centreline (the stop point)
    stop_x: float
    stop_y: float


@dataclass(frozen=True)
class Track:
    """A closed centreline with its width and labelled places."""

    name: str
    points: np.ndarray          # (N, 2) ft, ordered counter-clockwise on screen, not closed
    width: float                # ft
    start_heading: float        # rad, the AGV's heading at the pickup
    pickup: Place
    houses: dict[int, Place] = field(default_factory=dict)
    cum: np.ndarray = field(default=None, repr=False)       # (N+1,) arc length at vertices

    @property
    def length(self) -> float:
        return float(self.cum[-1])

    @property
    def half_width(self) -> float:
        return self.width / 2.0

    # --- queries ---------------------------------------------------------------------------
    @functools.cached_property
    def _segments(self) -> tuple[list[float], ...]:
        """Per segment, as plain floats for the local walk: ax, ay, dx, dy, |d|^2, |d|."""
        a = self.points
        d = np.roll(a, -1, axis=0) - a
        len2 = np.einsum('ij,ij->i', d, d)
        return (a[:, 0].tolist(), a[:, 1].tolist(), d[:, 0].tolist(), d[:, 1].tolist(),
                len2.tolist(), np.sqrt(len2).tolist())

    @functools.cached_property
    def _trust2(self) -> float:
        """Squared distance within which a local minimum found from a hint is trusted."""
        return (4.0 * self.width) ** 2

    def project(self, x: float, y: float, hint: int | None = None) -> Projection:
        """Nearest centreline point. With ``hint`` (the segment of a recent projection) it
        walks from there to the nearest local minimum, O(distance moved); without one, or if
        that minimum is farther than four track widths, it searches every segment."""
        if hint is not None:
            seg, t, d2 = self._walk(x, y, hint % len(self.points))
            if d2 <= self._trust2:
                return self._projection(x, y, seg, t)
        return self._projection(x, y, *self._nearest(x, y))

    def _walk(self, x: float, y: float, seg: int) -> tuple[int, float, float]:
        """From segment ``seg`` to the nearest local minimum of the distance to (x, y): the
        segment, the parameter t on it and the squared distance (one loop, the segment
        arithmetic inline: it runs ten times per simulator step)."""
        ax, ay, dx, dy, len2, _ = self._segments
        n = len(ax)
        best = None
        for step in (0, 1, -1):      # 0: the hint itself, then each way while it gets closer
            moved = False
            i = seg
            for _ in range(n if step else 1):
                i = (i + step) % n
                px, py = x - ax[i], y - ay[i]
                li = len2[i]
                t = 0.0 if li == 0 else min(1.0, max(0.0, (px * dx[i] + py * dy[i]) / li))
                ex, ey = px - t * dx[i], py - t * dy[i]
                d2 = ex * ex + ey * ey
                if best is not None and d2 >= best[2]:
                    break
                best, moved = (i, t, d2), True
            if step and moved:
                break
        return best

    def _nearest(self, x: float, y: float) -> tuple[int, float]:
        a = self.points
        ab = np.roll(a, -1, axis=0) - a
        ap = np.array([x, y]) - a
        denom = np.einsum('ij,ij->i', ab, ab)
        t = np.clip(np.einsum('ij,ij->i', ap, ab) / np.where(denom == 0, 1, denom), 0.0, 1.0)
        closest = a + ab * t[:, None]
        d2 = np.einsum('ij,ij->i', closest - [x, y], closest - [x, y])
        k = int(np.argmin(d2))
        return k, float(t[k])

    @functools.cached_property
    def _cum(self) -> tuple[list[float], float]:
        """The arc length at each vertex as plain floats, and the length."""
        return self.cum.tolist(), float(self.cum[-1])

    def _projection(self, x: float, y: float, seg: int, t: float) -> Projection:
        ax, ay, dx, dy, _, seg_len = self._segments
        cum, total = self._cum
        px, py = ax[seg] + dx[seg] * t, ay[seg] + dy[seg] * t
        length = seg_len[seg]
        tx, ty = (dx[seg] / length, dy[seg] / length) if length > 0 else (1.0, 0.0)
        # Left of +s in the y-down frame is the tangent turned by -pi/2: (ty, -tx).
        offset = (x - px) * ty + (y - py) * (-tx)
        s = (cum[seg] + t * length) % total
        return Projection(s, px, py, offset, (tx, ty), seg)

    def locate(self, x: float, y: float, theta: float,
               hint: int | None = None) -> tuple[float, Projection]:
        """e(t) (see ``displacement``) and the projection it came from, in one search."""
        p = self.project(x, y, hint)
        dx, dy = p.x - x, p.y - y
        side = dx * -math.sin(theta) + dy * math.cos(theta)
        if side == 0.0:
            return 0.0, p
        return math.copysign(math.hypot(dx, dy), side), p

    def displacement(self, x: float, y: float, theta: float, hint: int | None = None) -> float:
        """e(t): sideways distance from the AGV centre to the centreline, ft.

        Positive when the track lies to the AGV's right (Fig. 3), in either travel direction:
        the AGV's right in the y-down frame is (-sin theta, cos theta).
        """
        return self.locate(x, y, theta, hint)[0]

    def point_at(self, s: float) -> tuple[float, float]:
        """The centreline point at arc length s (wrapped)."""
        s %= self.length
        seg = int(np.searchsorted(self.cum, s, side='right') - 1)
        seg = min(max(seg, 0), len(self.points) - 1)
        a, b = self.points[seg], self.points[(seg + 1) % len(self.points)]
        seg_len = float(self.cum[seg + 1] - self.cum[seg])
        t = 0.0 if seg_len == 0 else (s - float(self.cum[seg])) / seg_len
        x, y = a + (b - a) * t
        return float(x), float(y)

    def tangent_at(self, s: float) -> tuple[float, float]:
        """Unit tangent along +s at arc length s."""
        s %= self.length
        seg = int(np.searchsorted(self.cum, s, side='right') - 1)
        seg = min(max(seg, 0), len(self.points) - 1)
        a, b = self.points[seg], self.points[(seg + 1) % len(self.points)]
        d = b - a
        norm = float(np.hypot(*d))
        return (float(d[0] / norm), float(d[1] / norm)) if norm else (1.0, 0.0)

    def heading_at(self, s: float, direction: int = CCW) -> float:
        """Heading (rad, y-down frame) of travel along the track at s in ``direction``."""
        tx, ty = self.tangent_at(s)
        return math.atan2(direction * ty, direction * tx)

    def distance_along(self, s_from: float, s_to: float, direction: int) -> float:
        """Arc length from s_from to s_to travelling in ``direction`` (CCW or CW)."""
        d = (s_to - s_from) % self.length
        return d if direction == CCW else (self.length - d) % self.length

    def shorter_direction(self, s_from: float, s_to: float) -> tuple[int, float]:
        """(direction, distance) of the shorter way round; CCW on a tie."""
        ccw = self.distance_along(s_from, s_to, CCW)
        cw = self.distance_along(s_from, s_to, CW)
        return (CCW, ccw) if ccw <= cw else (CW, cw)

    def travel_direction(self, s: float, theta: float) -> int:
        """Which way round an AGV at s with heading theta is going."""
        tx, ty = self.tangent_at(s)
        return CCW if tx * math.cos(theta) + ty * math.sin(theta) >= 0 else CW

    def place(self, name: str) -> Place:
        """'pickup' or 'house<N>'."""
        if name == 'pickup':
            return self.pickup
        return self.houses[int(name.removeprefix('house'))]


def _signed_area(points: np.ndarray) -> float:
    x, y = points[:, 0], points[:, 1]
    return 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))


def build_track(name: str, points: Any, width: float, pickup: tuple[float, float],
                houses: dict[int, tuple[float, float]],
                start_heading: float = math.pi / 2) -> Track:
    """A Track from raw data; reorders the centreline counter-clockwise on screen."""
    pts = np.asarray(points, dtype=float)
    if pts.ndim != 2 or pts.shape[1] != 2 or len(pts) < 3:
        raise ValueError('centreline must be a list of at least 3 [x, y] points')
    if not np.all(np.isfinite(pts)):
        raise ValueError('centreline has non-finite coordinates')
    if np.allclose(pts[0], pts[-1]):
        pts = pts[:-1]
        if len(pts) < 3:
            raise ValueError('centreline must be a list of at least 3 [x, y] points')
    # In the y-down frame a positive shoelace area is clockwise on screen.
    if _signed_area(pts) > 0:
        pts = pts[::-1].copy()
    seg = np.hypot(*(np.roll(pts, -1, axis=0) - pts).T)
    cum = np.concatenate([[0.0], np.cumsum(seg)])
    if not (width > 0 and math.isfinite(width)):
        raise ValueError('track width must be a positive number of feet')
    if not math.isfinite(float(start_heading)):
        raise ValueError('start heading must be a finite number of radians')
    bare = Track(name=name, points=pts, width=float(width), start_heading=float(start_heading),
                 pickup=None, houses={}, cum=cum)  # type: ignore[arg-type]

    def place(label: str, xy: tuple[float, float]) -> Place:
        if not (math.isfinite(float(xy[0])) and math.isfinite(float(xy[1]))):
            raise ValueError(f'{label} has non-finite coordinates')
        p = bare.project(float(xy[0]), float(xy[1]))
        return Place(name=label, x=float(xy[0]), y=float(xy[1]), s=p.s, stop_x=p.x, stop_y=p.y)

    return Track(name=name, points=pts, width=float(width), start_heading=float(start_heading),
                 pickup=place('pickup', pickup),
                 houses={int(k): place(f'house{int(k)}', v) for k, v in sorted(houses.items())},
                 cum=cum)


def load_track(path: str | Path) -> Track:
    """Load a track file (format in docs/track.md); a file read before is not parsed again
    while it is unchanged (a Track is immutable)."""
    p = Path(path).resolve()
    stat = p.stat()
    return _load_track(p, stat.st_mtime_ns, stat.st_size)


@functools.lru_cache(maxsize=8)
def _load_track(path: Path, mtime_ns: int, size: int) -> Track:
    loader = getattr(yaml, 'CSafeLoader', yaml.SafeLoader)
    data = yaml.load(path.read_text(), Loader=loader)   # a safe loader, C if available
    if not isinstance(data, dict):
        raise ValueError(f'{path}: a track file is a mapping')
    try:
        pickup = data['pickup']
        return build_track(
            name=str(data.get('name', Path(path).stem)),
            points=data['centreline'],
            width=float(data['width']),
            pickup=(float(pickup['x']), float(pickup['y'])),
            houses={int(k): (float(v['x']), float(v['y'])) for k, v in data['houses'].items()},
            start_heading=float(pickup.get('heading', math.pi / 2)),
        )
    except (KeyError, TypeError, AttributeError) as exc:
        raise ValueError(f'{path}: missing or malformed field: {exc}') from exc


DEFAULT_TRACK = Path(__file__).resolve().parent.parent / 'data' / 'course_track.yaml'


def default_track() -> Track:
    """The course track derived from the spec's Figure 7 (scripts/derive_track.py)."""
    return load_track(DEFAULT_TRACK)
