"""Track geometry: the committed course track, synthetic tracks, and malformed track files."""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from apds_ros2.track.geometry import (
    CCW,
    CW,
    DEFAULT_TRACK,
    Track,
    build_track,
    default_track,
    load_track,
)

ROOT = Path(__file__).resolve().parents[2]
SCREENSHOT = ROOT / 'docs' / 'figures' / 'fig7-simulator-route.png'   # the spec's Figure 7
LABELLED = {'pickup': (52.5, 267.5), 'house1': (575.0, 265.0), 'house2': (313.0, 443.0),
            'house3': (290.0, 115.0)}

R = 50.0                 # synthetic circle: radius, centre, vertex count
CX, CY = 100.0, 100.0
N = 3600


def circle_track(reverse: bool = False) -> Track:
    """A circle listed counter-clockwise on screen (or clockwise with ``reverse``).

    On screen (y down) angle a sits at (CX + R cos a, CY - R sin a), so increasing a is
    counter-clockwise; vertex k is at a = 2 pi k / N, i.e. s = k * chord.
    """
    a = 2 * math.pi * np.arange(N) / N
    pts = np.column_stack([CX + R * np.cos(a), CY - R * np.sin(a)])
    if reverse:
        pts = np.vstack([pts[:1], pts[:0:-1]])     # same start, other way round
    return build_track('circle', pts, 10.0, (CX + R, CY), {1: (CX - R, CY)})


def circle_s(angle: float) -> float:
    """Arc length along the circle polygon of the vertex at ``angle`` (a multiple of 2 pi/N)."""
    k = round(angle / (2 * math.pi / N)) % N
    return k * 2 * R * math.sin(math.pi / N)


def s_gap(a: float, b: float, length: float) -> float:
    """Distance between two arc lengths on a loop of ``length``."""
    d = (a - b) % length
    return min(d, length - d)


def at_angle(angle: float, radius: float) -> tuple[float, float]:
    return CX + radius * math.cos(angle), CY - radius * math.sin(angle)


def ccw_heading(angle: float) -> float:
    """Heading (y-down frame) of counter-clockwise travel round the circle at ``angle``."""
    return math.atan2(-math.cos(angle), -math.sin(angle))


RECT = [(0.0, 0.0), (200.0, 0.0), (200.0, 100.0), (0.0, 100.0)]    # clockwise on screen


def rect_track() -> Track:
    return build_track('rect', RECT, 12.0, (0.0, 50.0), {1: (200.0, 50.0), 2: (100.0, 100.0)})


@pytest.fixture(scope='module')
def course() -> Track:
    return load_track(DEFAULT_TRACK)


# --- the committed course track --------------------------------------------------------------
@pytest.mark.unit
def test_course_loads(course):
    assert course.name == 'course'
    assert default_track().length == course.length
    assert course.start_heading == pytest.approx(math.pi / 2)
    assert sorted(course.houses) == [1, 2, 3]
    assert (course.pickup.x, course.pickup.y) == LABELLED['pickup']
    for k in (1, 2, 3):       # the labelled coordinates, not fitted ones
        assert (course.houses[k].x, course.houses[k].y) == LABELLED[f'house{k}']
        assert course.place(f'house{k}') is course.houses[k]
    assert course.place('pickup') is course.pickup


@pytest.mark.unit
def test_course_length_and_width(course):
    assert 1300.0 <= course.length <= 1700.0
    assert 14.0 <= course.width <= 20.0


@pytest.mark.unit
def test_course_spacing_about_one_foot(course):
    seg = np.diff(course.cum)
    assert seg.min() > 0.5 and seg.max() < 1.5
    assert len(course.points) == pytest.approx(course.length, rel=0.05)


@pytest.mark.unit
@pytest.mark.parametrize('name', sorted(LABELLED))
def test_labelled_points_near_centreline(course, name):
    place = course.place(name)
    p = course.project(place.x, place.y)
    assert abs(p.offset) < 10.0
    assert math.hypot(place.x - place.stop_x, place.y - place.stop_y) < 10.0
    assert place.s == pytest.approx(p.s)
    assert course.point_at(place.s) == pytest.approx((place.stop_x, place.stop_y), abs=1e-6)


@pytest.mark.unit
def test_course_order_and_start(course):
    """s runs counter-clockwise from the pickup: down the left, house 2, house 1, house 3."""
    s = {name: course.place(name).s for name in LABELLED}
    assert min(s['pickup'], course.length - s['pickup']) < 2.0
    assert s['house2'] < s['house1'] < s['house3']
    assert course.travel_direction(s['pickup'], course.start_heading) == CCW
    x = course.points[:, 0]
    y = course.points[:, 1]
    assert 0.5 * np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y) < 0   # CCW on screen


@pytest.mark.unit
def test_course_closed_and_smooth(course):
    pts = course.points
    d = np.roll(pts, -1, axis=0) - pts           # includes the closing segment last -> first
    assert np.hypot(*d[-1]) < 1.5
    heading = np.arctan2(d[:, 1], d[:, 0])
    turn = np.degrees(np.angle(np.exp(1j * (np.roll(heading, -1) - heading))))
    assert np.abs(turn).max() < 4.0
    assert abs(turn.sum()) == pytest.approx(360.0, abs=1e-6)   # one loop, no figure eight


@pytest.mark.unit
def test_course_no_self_intersection(course):
    a = course.points
    b = np.roll(a, -1, axis=0)
    n = len(a)

    def orient(p, q, r):
        return ((q[..., 0] - p[..., 0]) * (r[..., 1] - p[..., 1])
                - (q[..., 1] - p[..., 1]) * (r[..., 0] - p[..., 0]))

    i, j = np.triu_indices(n, k=2)
    keep = ~((i == 0) & (j == n - 1))            # the closing segment touches the first
    i, j = i[keep], j[keep]
    crosses = ((orient(a[i], b[i], a[j]) * orient(a[i], b[i], b[j]) < 0)
               & (orient(a[j], b[j], a[i]) * orient(a[j], b[j], b[i]) < 0))
    assert not crosses.any(), f'segments cross: {np.argwhere(crosses)[:5].ravel()}'


@pytest.mark.unit
def test_course_edges_do_not_fold(course):
    """Curvature radius everywhere above half the width, so the edges are simple offsets."""
    pts = course.points
    d = np.roll(pts, -1, axis=0) - pts
    heading = np.arctan2(d[:, 1], d[:, 0])
    turn = np.abs(np.angle(np.exp(1j * (np.roll(heading, -1) - heading))))
    radius = np.hypot(*d.T) / np.maximum(turn, 1e-12)
    assert radius.min() > course.half_width


@pytest.mark.unit
def test_course_displacement_matches_offset(course):
    """e = offset travelling along +s, -offset against it, at random points near the track."""
    rng = np.random.default_rng(7)
    for s in rng.uniform(0, course.length, 50):
        px, py = course.point_at(s)
        tx, ty = course.tangent_at(s)
        off = rng.uniform(-8, 8)
        x, y = px + off * ty, py - off * tx         # left of +s is (ty, -tx)
        p = course.project(x, y)
        assert s_gap(p.s, s, course.length) < 0.5
        assert p.offset == pytest.approx(off, abs=0.02)
        for direction in (CCW, CW):
            e = course.displacement(x, y, course.heading_at(s, direction))
            assert e == pytest.approx(direction * off, abs=0.02)


@pytest.mark.unit
def test_course_hint_agrees_with_global(course):
    """Walking round the track with the previous segment as hint, as the simulator does."""
    hint = None
    for s in np.arange(0.0, 2 * course.length, 0.7):
        x, y = course.point_at(s)
        tx, ty = course.tangent_at(s)
        x, y = x + 3.0 * ty, y - 3.0 * tx
        local = course.project(x, y, hint)
        full = course.project(x, y)
        assert s_gap(local.s, full.s, course.length) < 1e-9
        assert local.offset == pytest.approx(full.offset)
        hint = local.segment


@pytest.mark.unit
def test_course_hint_far_away_falls_back(course):
    far = course.place('house1')
    p = course.project(far.x, far.y, hint=course.project(*LABELLED['pickup']).segment)
    assert s_gap(p.s, far.s, course.length) < 1e-9


@pytest.mark.system
def test_course_track_is_regenerable(tmp_path):
    """scripts/derive_track.py regenerates the committed track file byte for byte."""
    assert SCREENSHOT.exists(), f'{SCREENSHOT} is missing'
    out = tmp_path / 'track.yaml'
    subprocess.run([sys.executable, str(ROOT / 'scripts' / 'derive_track.py'), str(SCREENSHOT),
                    '--track-out', str(out), '--overlay-out', str(tmp_path / 'overlay.png')],
                   check=True, capture_output=True, timeout=300)
    assert out.read_bytes() == DEFAULT_TRACK.read_bytes()


# --- synthetic tracks ------------------------------------------------------------------------
@pytest.mark.unit
def test_circle_length():
    t = circle_track()
    assert t.length == pytest.approx(N * 2 * R * math.sin(math.pi / N))
    assert t.length == pytest.approx(2 * math.pi * R, rel=1e-6)


@pytest.mark.unit
@pytest.mark.parametrize('angle_deg', [0, 30, 90, 135, 180, 270, 359.9])
@pytest.mark.parametrize('radius', [R - 7.0, R, R + 7.0])
def test_circle_project(angle_deg, radius):
    t = circle_track()
    angle = math.radians(angle_deg)
    p = t.project(*at_angle(angle, radius))
    # From inside, the nearest point is a hair off the vertex: (R - r) sin(pi / N) < 0.01 ft.
    assert s_gap(p.s, circle_s(angle), t.length) < (1e-6 if radius >= R else 0.01)
    assert p.offset == pytest.approx(R - radius, abs=1e-3)   # left of CCW travel is inside
    assert (p.x, p.y) == pytest.approx(at_angle(angle, R), abs=0.01)
    heading = ccw_heading(angle)
    assert p.tangent == pytest.approx((math.cos(heading), math.sin(heading)), abs=1e-3)


@pytest.mark.unit
def test_circle_reordered_counter_clockwise():
    fwd, rev = circle_track(), circle_track(reverse=True)
    assert len(rev.points) == N
    x, y = at_angle(math.radians(90), R + 3)        # top of the circle
    pf, pr = fwd.project(x, y), rev.project(x, y)
    assert pr.offset == pytest.approx(pf.offset)
    assert pr.tangent == pytest.approx(pf.tangent)
    assert pr.tangent[0] < -0.99                     # CCW on screen: leftwards along the top


@pytest.mark.unit
@pytest.mark.parametrize('radius', [R - 6.0, R + 6.0])
@pytest.mark.parametrize('angle_deg', [10, 100, 200, 300])
def test_circle_displacement_sign(radius, angle_deg):
    """e > 0 when the track lies to the AGV's right, both sides, both directions."""
    t = circle_track()
    angle = math.radians(angle_deg)
    x, y = at_angle(angle, radius)
    along = ccw_heading(angle)                        # along +s
    against = along + math.pi
    inside = radius < R
    # Travelling CCW the centre is on the left, so from inside the track is on the right.
    e_along = t.displacement(x, y, along)
    e_against = t.displacement(x, y, against)
    assert abs(e_along) == pytest.approx(6.0, abs=1e-3)
    assert (e_along > 0) == inside
    assert e_against == pytest.approx(-e_along)
    assert t.travel_direction(t.project(x, y).s, along) == CCW
    assert t.travel_direction(t.project(x, y).s, against) == CW


@pytest.mark.unit
def test_displacement_sign_on_a_straight():
    """The rectangle's bottom side (y = 100), screen frame, y down."""
    t = rect_track()
    # AGV just above the bottom side on screen (y = 95), heading right (+x): its right is
    # +y (down), where the track is.
    assert t.displacement(100.0, 95.0, 0.0) == pytest.approx(5.0)
    assert t.displacement(100.0, 95.0, math.pi) == pytest.approx(-5.0)
    assert t.displacement(100.0, 104.0, 0.0) == pytest.approx(-4.0)
    assert t.displacement(100.0, 104.0, math.pi) == pytest.approx(4.0)
    # On the line itself.
    assert t.displacement(100.0, 100.0, 0.3) == 0.0


@pytest.mark.unit
def test_rectangle_reordered_counter_clockwise():
    t = rect_track()
    assert t.length == pytest.approx(600.0)
    # Listed clockwise, reordered: leaving the pickup (0, 50) with heading pi/2 (down the
    # left side) is +s.
    assert t.travel_direction(t.pickup.s, math.pi / 2) == CCW
    assert t.heading_at(t.pickup.s, CCW) == pytest.approx(math.pi / 2)
    # Down the left side, along the bottom to house 2, up the right side to house 1.
    d2 = t.distance_along(t.pickup.s, t.houses[2].s, CCW)
    d1 = t.distance_along(t.pickup.s, t.houses[1].s, CCW)
    assert d2 == pytest.approx(150.0)
    assert d1 == pytest.approx(300.0)
    assert (t.houses[2].stop_x, t.houses[2].stop_y) == pytest.approx((100.0, 100.0))


@pytest.mark.unit
def test_rectangle_project_corner_and_offset():
    t = rect_track()
    p = t.project(-3.0, 50.0)              # outside the left side: right of +s (down)
    assert p.offset == pytest.approx(-3.0)
    assert (p.x, p.y) == pytest.approx((0.0, 50.0))
    p = t.project(-5.0, -5.0)              # outside the top-left corner: at the corner
    assert (p.x, p.y) == pytest.approx((0.0, 0.0))


@pytest.mark.unit
def test_circle_distance_along_and_shorter_direction():
    t = circle_track()
    length = t.length
    assert t.distance_along(10.0, 50.0, CCW) == pytest.approx(40.0)
    assert t.distance_along(10.0, 50.0, CW) == pytest.approx(length - 40.0)
    assert t.distance_along(50.0, 10.0, CCW) == pytest.approx(length - 40.0)
    assert t.distance_along(50.0, 10.0, CW) == pytest.approx(40.0)
    assert t.distance_along(20.0, 20.0, CCW) == 0.0
    assert t.distance_along(20.0, 20.0, CW) == 0.0
    assert t.shorter_direction(10.0, 50.0) == (CCW, pytest.approx(40.0))
    assert t.shorter_direction(50.0, 10.0) == (CW, pytest.approx(40.0))
    # Across the seam at s = 0.
    assert t.shorter_direction(length - 5.0, 5.0) == (CCW, pytest.approx(10.0))
    assert t.shorter_direction(5.0, length - 5.0) == (CW, pytest.approx(10.0))
    # A tie goes counter-clockwise.
    assert t.shorter_direction(0.0, length / 2) == (CCW, pytest.approx(length / 2))
    # Wrapped arguments.
    assert t.distance_along(10.0 + length, 50.0 - length, CCW) == pytest.approx(40.0)


@pytest.mark.unit
def test_circle_point_and_heading_at():
    t = circle_track()
    angle = math.radians(60)
    s = circle_s(angle)
    assert t.point_at(s) == pytest.approx(at_angle(angle, R), abs=1e-6)
    assert t.point_at(s + t.length) == pytest.approx(at_angle(angle, R), abs=1e-6)
    assert math.cos(t.heading_at(s, CCW) - ccw_heading(angle)) == pytest.approx(1.0, abs=1e-6)
    assert math.cos(t.heading_at(s, CW) - ccw_heading(angle) - math.pi) == pytest.approx(
        1.0, abs=1e-6)


@pytest.mark.unit
def test_circle_hint_agrees_with_global():
    t = circle_track()
    rng = np.random.default_rng(3)
    for angle in rng.uniform(0, 2 * math.pi, 100):
        x, y = at_angle(angle, R + rng.uniform(-8, 8))
        full = t.project(x, y)
        for delta in (-30, -5, 0, 5, 30, 200, N // 2):   # near and far hints
            local = t.project(x, y, hint=(full.segment + delta) % N)
            assert s_gap(local.s, full.s, t.length) < 1e-9
            assert local.offset == pytest.approx(full.offset)


# --- malformed track files -------------------------------------------------------------------
def good_data() -> dict:
    return {
        'name': 'square',
        'width': 10.0,
        'pickup': {'x': 0.0, 'y': 50.0, 'heading': math.pi / 2},
        'houses': {1: {'x': 100.0, 'y': 50.0}},
        'centreline': [[0, 0], [100, 0], [100, 100], [0, 100]],
    }


def write(tmp_path: Path, data: object) -> Path:
    path = tmp_path / 'track.yaml'
    path.write_text(yaml.safe_dump(data))
    return path


@pytest.mark.unit
def test_good_file_loads(tmp_path):
    t = load_track(write(tmp_path, good_data()))
    assert t.name == 'square'
    assert t.length == pytest.approx(400.0)
    assert t.distance_along(t.pickup.s, t.houses[1].s, CCW) == pytest.approx(200.0)


@pytest.mark.unit
def test_closed_centreline_is_accepted(tmp_path):
    data = good_data()
    data['centreline'].append([0, 0])
    assert len(load_track(write(tmp_path, data)).points) == 4


@pytest.mark.unit
def test_name_defaults_to_file_stem(tmp_path):
    data = good_data()
    del data['name']
    assert load_track(write(tmp_path, data)).name == 'track'


@pytest.mark.unit
@pytest.mark.parametrize('key', ['width', 'centreline', 'pickup', 'houses'])
def test_missing_key(tmp_path, key):
    data = good_data()
    del data[key]
    with pytest.raises(ValueError, match='missing or malformed field'):
        load_track(write(tmp_path, data))


@pytest.mark.unit
@pytest.mark.parametrize('key', ['x', 'y'])
def test_missing_pickup_coordinate(tmp_path, key):
    data = good_data()
    del data['pickup'][key]
    with pytest.raises(ValueError, match='missing or malformed field'):
        load_track(write(tmp_path, data))


@pytest.mark.unit
def test_missing_house_coordinate(tmp_path):
    data = good_data()
    del data['houses'][1]['y']
    with pytest.raises(ValueError, match='missing or malformed field'):
        load_track(write(tmp_path, data))


@pytest.mark.unit
@pytest.mark.parametrize('houses', [[{'x': 1, 'y': 2}], 'none', None])
def test_houses_not_a_mapping(tmp_path, houses):
    data = good_data()
    data['houses'] = houses
    with pytest.raises(ValueError, match='missing or malformed field'):
        load_track(write(tmp_path, data))


@pytest.mark.unit
def test_not_a_mapping(tmp_path):
    with pytest.raises(ValueError, match='a track file is a mapping'):
        load_track(write(tmp_path, [[0, 0], [1, 0], [1, 1]]))
    (tmp_path / 'empty.yaml').write_text('')
    with pytest.raises(ValueError, match='a track file is a mapping'):
        load_track(tmp_path / 'empty.yaml')


@pytest.mark.unit
@pytest.mark.parametrize('bad', [math.nan, math.inf, -math.inf])
def test_non_finite_centreline(tmp_path, bad):
    data = good_data()
    data['centreline'][2][1] = bad
    with pytest.raises(ValueError, match='non-finite'):
        load_track(write(tmp_path, data))


@pytest.mark.unit
@pytest.mark.parametrize('bad', [math.nan, math.inf])
def test_non_finite_width(tmp_path, bad):
    data = good_data()
    data['width'] = bad
    with pytest.raises(ValueError, match='positive number'):
        load_track(write(tmp_path, data))


@pytest.mark.unit
@pytest.mark.parametrize('where', ['pickup', 'house'])
def test_non_finite_place(tmp_path, where):
    data = good_data()
    (data['pickup'] if where == 'pickup' else data['houses'][1])['x'] = math.nan
    with pytest.raises(ValueError, match='non-finite'):
        load_track(write(tmp_path, data))


@pytest.mark.unit
def test_non_finite_heading(tmp_path):
    data = good_data()
    data['pickup']['heading'] = math.inf
    with pytest.raises(ValueError, match='heading'):
        load_track(write(tmp_path, data))


@pytest.mark.unit
@pytest.mark.parametrize('points', [[], [[0, 0]], [[0, 0], [1, 1]], [[0, 0], [1, 0], [0, 0]]])
def test_too_few_points(tmp_path, points):
    data = good_data()
    data['centreline'] = points
    with pytest.raises(ValueError, match='at least 3'):
        load_track(write(tmp_path, data))


@pytest.mark.unit
@pytest.mark.parametrize('points', [[[0, 0, 0], [1, 0, 0], [1, 1, 0]], [0, 1, 2, 3]])
def test_points_not_pairs(tmp_path, points):
    data = good_data()
    data['centreline'] = points
    with pytest.raises(ValueError, match=r'\[x, y\] points'):
        load_track(write(tmp_path, data))


@pytest.mark.unit
@pytest.mark.parametrize('width', [0, 0.0, -17.0])
def test_zero_or_negative_width(tmp_path, width):
    data = good_data()
    data['width'] = width
    with pytest.raises(ValueError, match='track width must be a positive number of feet'):
        load_track(write(tmp_path, data))


@pytest.mark.unit
def test_non_numeric_width(tmp_path):
    data = good_data()
    data['width'] = 'wide'
    with pytest.raises(ValueError):
        load_track(write(tmp_path, data))
