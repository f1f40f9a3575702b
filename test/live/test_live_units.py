"""The live view's pure parts: the frame convention (feet to metres, the screen's y flipped,
heading to yaw), the static scene drawn from the track, the driven path's bounded chunks, the
records, and the parameter file agreeing with the node's defaults."""

from __future__ import annotations

import ast
import math
from pathlib import Path

import pytest
import yaml

from apds_ros2 import constants as c
from apds_ros2.live import records as r
from apds_ros2.live import scene as s
from apds_ros2.track.geometry import default_track

pytestmark = pytest.mark.unit
ROOT = Path(__file__).resolve().parents[2]


def test_the_world_frame_is_metres_with_the_screen_y_flipped():
    assert s.to_world(100.0, 50.0) == pytest.approx((30.48, -15.24))
    # Heading pi/2 in the y-down frame points down the screen: -y in the world, yaw -pi/2.
    yaw = s.yaw_of(math.pi / 2)
    assert (math.cos(yaw), math.sin(yaw)) == pytest.approx((0.0, -1.0))
    qx, qy, qz, qw = s.yaw_quaternion(yaw)
    assert (qx, qy) == (0.0, 0.0) and qz * qz + qw * qw == pytest.approx(1.0)
    assert 2 * math.atan2(qz, qw) == pytest.approx(yaw)


def test_the_static_scene_draws_the_track_edges_centreline_houses_and_pickup():
    track = default_track()
    entities = {e.id: e for e in s.static_scene(track, c.ARRIVAL_RADIUS_FT)}
    assert {'track/left', 'track/right', 'track/centre', 'pickup'} <= set(entities)
    assert {f'house/{n}' for n in track.houses} <= set(entities)
    centre = entities['track/centre'].lines[0]
    assert centre.closed and len(centre.points) > 400
    # Every centreline point is a track point in the world frame; each edge point lies a
    # half-width (in metres) from the centreline.
    for x, y, _ in centre.points[::50]:
        p = track.project(x / s.FT_TO_M, -y / s.FT_TO_M)
        assert abs(p.offset) < 0.05
    for side, sign in (('track/left', 1), ('track/right', -1)):
        for x, y, _ in entities[side].lines[0].points[::50]:
            p = track.project(x / s.FT_TO_M, -y / s.FT_TO_M)
            assert p.offset == pytest.approx(sign * track.half_width, abs=0.3)
    house = entities['house/1'].boxes[0]
    hx, hy = s.to_world(track.houses[1].x, track.houses[1].y)
    assert house.centre[:2] == pytest.approx((hx, hy))
    assert s.agv_entity().frame == s.AGV_FRAME and s.agv_entity().frame_locked


def test_the_path_grows_in_joined_chunks_and_drops_the_oldest():
    trail = s.PathTrail(chunk=4, max_chunks=2, send_every=2)
    sent, deleted = [], []
    trail.add(0.0, 0.0)
    trail.add(0.1, 0.0)                 # closer than PATH_MIN_STEP_FT: not kept
    assert trail.chunks == {0: [(0.0, 0.0, 0.05)]}
    for i in range(1, 12):
        out, gone = trail.add(float(i), 0.0)
        sent += [e.id for e in out]
        deleted += gone
    assert len(trail.chunks) == 2 and deleted == ['path/0', 'path/1']
    assert sent.count('path/0') >= 1 and 'path/2' in sent
    first, second = (trail.chunks[n] for n in sorted(trail.chunks))
    assert second[0] == first[-1]        # a chunk starts where the last ended
    xs = [p[0] / s.FT_TO_M for n in sorted(trail.chunks) for p in trail.chunks[n]]
    assert xs[-1] == pytest.approx(11.0)


def test_the_records_carry_their_units_and_no_nan():
    assert r.pose(1.5, 2.0, 3.0, 0.1, -0.4) == {'t': 1.5, 'x': 2.0, 'y': 3.0, 'theta': 0.1,
                                                'e': -0.4}
    d = r.displacement(2.0, -8.0, 7.0, 10.0, 8.6)
    assert d['abs_e_ft'] == 8.0 and set(d) == set(r.DISPLACEMENT_SCHEMA['properties'])
    v = r.velocity(0.0, 3.0, 4.0, 0.2)
    assert v['speed_ftps'] == 5.0 and set(v) == set(r.VELOCITY_SCHEMA['properties'])
    q = r.queue(3.0, [(1, 2, 5.0, 100.0, math.nan)])
    assert q['ids'] == [1] and q['packages'][0]['arrival_s'] is None
    assert set(q) == set(r.QUEUE_SCHEMA['properties'])
    assert r.event_line(3, 4, '/pickup', 'not at the station', '', 9.0) == (
        True, '9.0 s refused package 4 on /pickup: not at the station')
    assert r.event_line(2, 4, '', '', '', 9.0) == (False, '9.0 s delivered package 4')


def _declared_defaults() -> dict[str, object]:
    """The node's declare(self, name, default, ...) calls, read from its source."""
    tree = ast.parse((ROOT / 'apds_ros2' / 'live' / 'node.py').read_text())
    out = {}
    for call in ast.walk(tree):
        if (isinstance(call, ast.Call) and isinstance(call.func, ast.Name)
                and call.func.id == 'declare'):
            name, default = call.args[1].value, call.args[2]
            out[name] = (getattr(c, default.attr) if isinstance(default, ast.Attribute)
                         else default.value)
    return out


def test_the_parameter_file_holds_the_node_defaults():
    values = yaml.safe_load((ROOT / 'config' / 'apds_live_view.yaml').read_text())
    params = values[c.LIVE_VIEW_NODE]['ros__parameters']
    assert params == _declared_defaults()
    assert params['host'] == '127.0.0.1' and params['port'] == 8765


def test_the_layout_file_is_the_one_made_from_the_channels():
    from apds_ros2.live import layout
    assert (ROOT / 'docs' / 'foxglove-layout.json').read_text() == layout.text(), (
        'python -m apds_ros2.live.layout > docs/foxglove-layout.json')
    made = layout.layout()
    assert set(made) == {'configById', 'globalVariables', 'userNodes', 'playbackConfig',
                         'layout'}
    topics = set()
    for config in made['configById'].values():
        topics |= set(config.get('topics', {}))
        topics |= {p['value'].split('.')[0] for p in config.get('paths', [])}
        topics |= {config[k] for k in ('topicPath', 'topicToRender') if k in config}
    assert topics == {c.LIVE_SCENE, c.LIVE_DISPLACEMENT, c.LIVE_VELOCITY, c.LIVE_QUEUE,
                      c.LIVE_APDS, c.LIVE_EVENTS}
    fields = {p['value'].split('.')[1] for cfg in made['configById'].values()
              for p in cfg.get('paths', [])}
    assert fields <= set(r.DISPLACEMENT_SCHEMA['properties']) | set(
        r.VELOCITY_SCHEMA['properties'])
