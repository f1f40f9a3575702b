"""The Foxglove layout of docs/foxglove-layout.json, made here so that it names the live view's
channels and fields as they are (test/live/test_live_units.py checks the file against it):

    python -m apds_ros2.live.layout > docs/foxglove-layout.json

The file is a layout as Foxglove exports one and imports it (Layouts -> Import from file):
``configById`` (panel id -> its config), ``layout`` (the split tree), ``globalVariables``,
``userNodes``, ``playbackConfig``. Each panel's config is written by foxglove-sdk's layout
types (``foxglove.layouts``: the app's panel config keys), so no key is made up here. Pure:
no ROS.
"""

from __future__ import annotations

import json
import sys
from typing import Any

import foxglove.layouts as fl

from apds_ros2 import constants as c
from apds_ros2.live import scene as s
from apds_ros2.track.geometry import default_track

SCENE_PANEL = '3D!apds_scene'
E_PANEL = 'Plot!apds_displacement'
VELOCITY_PANEL = 'Plot!apds_velocity'
QUEUE_PANEL = 'RawMessages!apds_queue'
APDS_PANEL = 'RawMessages!apds_state'
LOG_PANEL = 'RosOut!apds_events'


def _config(model: Any) -> dict[str, Any]:
    return json.loads(model.to_json())


def _series(topic: str, field: str, label: str, **style: Any) -> fl.PlotSeries:
    return fl.PlotSeries(value=f'{topic}.{field}', label=label, enabled=True,
                         timestamp_method='receiveTime', **style)


def layout() -> dict[str, Any]:
    """The layout: the 3D scene on the left; e(t) with its bands, the velocities, the queue,
    the APDS's state and the events on the right."""
    track = default_track()
    xs, ys = track.points[:, 0], track.points[:, 1]
    centre = tuple(round(v, 2) for v in s.to_world(float(xs.min() + xs.max()) / 2,
                                                   float(ys.min() + ys.max()) / 2))
    scene = fl.ThreeDeeConfig(
        follow_tf=s.WORLD_FRAME, follow_mode='follow-none',
        topics={c.LIVE_SCENE: fl.BaseRendererSceneUpdateTopicSettings(visible=True)},
        camera_state=fl.ThreeDeeCameraState(perspective=True, distance=260.0, phi=35.0,
                                            theta_offset=0.0, target=(*centre, 0.0),
                                            target_offset=(0.0, 0.0, 0.0), fovy=45.0))
    bands = {'line_style': 'dashed'}
    e_plot = fl.PlotConfig(paths=[
        _series(c.LIVE_DISPLACEMENT, 'e_ft', 'e(t) ft'),
        _series(c.LIVE_DISPLACEMENT, 'abs_e_ft', '|e(t)| ft'),
        _series(c.LIVE_DISPLACEMENT, 'eps1_ft', 'eps1 ft', **bands),
        _series(c.LIVE_DISPLACEMENT, 'eps2_ft', 'eps2 ft', **bands),
        _series(c.LIVE_DISPLACEMENT, 'half_width_ft', 'half-width ft', line_style='dotted')],
        show_legend=True, y_axis_label='ft')
    v_plot = fl.PlotConfig(paths=[
        _series(c.LIVE_VELOCITY, 'vx_ftps', 'vx ft/s'),
        _series(c.LIVE_VELOCITY, 'vy_ftps', 'vy ft/s'),
        _series(c.LIVE_VELOCITY, 'speed_ftps', 'speed ft/s'),
        _series(c.LIVE_VELOCITY, 'omega_radps', 'omega rad/s', use_right_y_axis=True)],
        show_legend=True, y_axis_label='ft/s', right_y_axis=fl.PlotRightAxis(label='rad/s'))
    configs = {
        SCENE_PANEL: _config(scene),
        E_PANEL: _config(e_plot),
        VELOCITY_PANEL: _config(v_plot),
        QUEUE_PANEL: _config(fl.RawMessagesConfig(topic_path=c.LIVE_QUEUE, expansion='all')),
        APDS_PANEL: _config(fl.RawMessagesConfig(topic_path=c.LIVE_APDS, expansion='all')),
        LOG_PANEL: _config(fl.LogConfig(topic_to_render=c.LIVE_EVENTS, search_terms=[],
                                        min_log_level=1)),
    }
    tables = {'first': QUEUE_PANEL, 'second': {'first': APDS_PANEL, 'second': LOG_PANEL,
                                               'direction': 'column', 'splitPercentage': 35},
              'direction': 'row', 'splitPercentage': 50}
    right = {'first': E_PANEL, 'second': {'first': VELOCITY_PANEL, 'second': tables,
                                          'direction': 'column', 'splitPercentage': 45},
             'direction': 'column', 'splitPercentage': 35}
    return {'configById': configs, 'globalVariables': {}, 'userNodes': {},
            'playbackConfig': {'speed': 1},
            'layout': {'first': SCENE_PANEL, 'second': right, 'direction': 'row',
                       'splitPercentage': 55}}


def text() -> str:
    """The layout file's text."""
    return json.dumps(layout(), indent=2, sort_keys=True) + '\n'


if __name__ == '__main__':
    sys.stdout.write(text())
