"""A synthetic course-like track for tests and bench/bench_realtime_factor.py: a rounded
rectangle through the course's labelled points (pickup on the left side, house 1 right, house 2
bottom, house 3 top), so that a test does not depend on the track derived from the screenshot.
"""

from __future__ import annotations

import math
from pathlib import Path

import yaml

from apds_ros2.track.geometry import Track, build_track

PICKUP = (52.5, 267.5)
HOUSES = {1: (575.0, 265.0), 2: (313.0, 443.0), 3: (290.0, 115.0)}
LEFT, RIGHT, TOP, BOTTOM = 52.5, 575.0, 115.0, 443.0
WIDTH_FT = 17.0


def course_like_points(radius: float = 60.0, spacing: float = 2.0) -> list[tuple[float, float]]:
    """The centreline, ~``spacing`` ft apart, clockwise on screen from the top-left corner."""
    corners = [  # (centre of the corner arc, start angle); screen frame, y down
        ((RIGHT - radius, TOP + radius), -math.pi / 2),
        ((RIGHT - radius, BOTTOM - radius), 0.0),
        ((LEFT + radius, BOTTOM - radius), math.pi / 2),
        ((LEFT + radius, TOP + radius), math.pi),
    ]
    points: list[tuple[float, float]] = []
    for i, ((cx, cy), a0) in enumerate(corners):
        # the straight leading into this corner, from the previous corner's end
        (px, py), pa = corners[i - 1]
        sx, sy = px + radius * math.cos(pa + math.pi / 2), py + radius * math.sin(pa + math.pi / 2)
        ex, ey = cx + radius * math.cos(a0), cy + radius * math.sin(a0)
        n = max(1, round(math.hypot(ex - sx, ey - sy) / spacing))
        points += [(sx + (ex - sx) * j / n, sy + (ey - sy) * j / n) for j in range(n)]
        m = max(2, round(radius * math.pi / 2 / spacing))
        points += [(cx + radius * math.cos(a0 + math.pi / 2 * j / m),
                    cy + radius * math.sin(a0 + math.pi / 2 * j / m)) for j in range(m)]
    return points


def course_like_track() -> Track:
    return build_track('course_like', course_like_points(), WIDTH_FT, PICKUP, HOUSES)


def write_course_like_track(path: str | Path) -> Path:
    """The same track as a track file (docs/track.md format), for the node's track_file."""
    path = Path(path)
    path.write_text(yaml.safe_dump({
        'name': 'course_like',
        'width': WIDTH_FT,
        'pickup': {'x': PICKUP[0], 'y': PICKUP[1], 'heading': math.pi / 2},
        'houses': {h: {'x': x, 'y': y} for h, (x, y) in HOUSES.items()},
        'centreline': [[round(x, 4), round(y, 4)] for x, y in course_like_points()],
    }, sort_keys=False))
    return path
