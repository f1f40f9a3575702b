"""The live view on a realtime run, seen through a Foxglove WebSocket client of the test kit's
own (kit/foxglove_ws.py): ``./apds run --mode realtime --rtf 10 --scenario single
--foxglove`` on a free port, the client subscribed while it runs. The poses received equal
the simulator's trace (every one a row of it, in order, no gap once subscribed); the scene is
a foxglove.SceneUpdate holding the track's lines, decoded by the schema the server advertised
(kit/protobuf.py); the server is gone when the run ends. One run for the module."""

from __future__ import annotations

import json
import math
import socket
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest
from kit import protobuf as pb
from kit.foxglove_ws import FoxgloveClient

from apds_ros2 import constants as c
from apds_ros2.ecs.results import rounded
from apds_ros2.live import scene as s
from apds_ros2.track.geometry import default_track

pytestmark = pytest.mark.system
ROOT = Path(__file__).resolve().parents[2]
RTF = 10.0
WATCHED = [c.LIVE_POSE, c.LIVE_SCENE, c.LIVE_TF, c.LIVE_DISPLACEMENT, c.LIVE_VELOCITY,
           c.LIVE_QUEUE, c.LIVE_EVENTS, c.LIVE_ALGORITHM, c.LIVE_APDS]


def free_port() -> int:
    with socket.socket() as sock:
        sock.bind(('127.0.0.1', 0))
        return sock.getsockname()[1]


@pytest.fixture(scope='module')
def watched(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    """The run, watched from its start to its end; its results, the client, the port."""
    out = tmp_path_factory.mktemp('live')
    port = free_port()
    proc = subprocess.Popen(
        [sys.executable, '-m', 'apds_ros2.tools.cli', 'run', '--mode', 'realtime', '--rtf',
         str(RTF), '--scenario', 'single', '--foxglove', '--foxglove-port', str(port),
         '--results', str(out / 'results.json')], cwd=ROOT, stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT, text=True)
    client = None
    try:
        client = FoxgloveClient(f'ws://127.0.0.1:{port}', timeout=60)
        client.wait_for(WATCHED)
        client.subscribe(WATCHED)
        output, _ = proc.communicate(timeout=120)
        time.sleep(0.2)                   # the last frames in flight
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        if client is not None:
            client.close()
    return {'returncode': proc.returncode, 'output': output, 'client': client, 'port': port,
            'results': json.loads((out / 'results.json').read_text())}


def test_the_run_completes_with_the_view_on(watched):
    assert watched['returncode'] == 0, watched['output'][-3000:]
    assert watched['results']['complete'], watched['output'][-3000:]
    assert watched['client'].subprotocol in ('foxglove.websocket.v1', 'foxglove.sdk.v1')


def test_the_poses_received_are_the_simulators_trace_in_order_without_a_gap(watched):
    trace = watched['results']['trace']
    client = watched['client']
    assert client.channels[c.LIVE_POSE]['encoding'] == 'json'
    received = [[p['t'], p['x'], p['y'], p['theta'], p['e']] for p in client.json_messages(
        c.LIVE_POSE)]
    poses = rounded(received)             # as the results file holds the trace
    assert len(poses) > len(trace) / 2, (len(poses), len(trace))
    first = trace.index(poses[0])
    assert poses == trace[first:first + len(poses)]
    assert poses[-1] == trace[-1]         # to the run's last step
    # Each message's log time is its sample's simulated time.
    stamps = [t for t, _ in client.received[c.LIVE_POSE]]
    assert stamps == [round(p[0] * 1e9) for p in received]


def _scene_updates(client: FoxgloveClient) -> list[dict[str, Any]]:
    messages = pb.schema_messages(client.schema_bytes(c.LIVE_SCENE))
    return [pb.decode(messages, 'foxglove.SceneUpdate', p) for p in client.payloads(
        c.LIVE_SCENE)]


def test_the_scene_is_a_scene_update_holding_the_track(watched):
    client = watched['client']
    channel = client.channels[c.LIVE_SCENE]
    assert (channel['schemaName'], channel['encoding']) == ('foxglove.SceneUpdate', 'protobuf')
    updates = _scene_updates(client)
    first = {e['id']: e for e in updates[0]['entities']}   # sent on subscribing
    assert {'track/left', 'track/right', 'track/centre', 'pickup', 'agv', 'house/1'} <= set(
        first)
    track = default_track()
    for name, offset in (('track/centre', 0.0), ('track/left', track.half_width),
                         ('track/right', -track.half_width)):
        entity = first[name]
        assert entity['frame_id'] == s.WORLD_FRAME
        (line,) = entity['lines']
        points = line['points']
        assert len(points) > 400
        for p in points[::40]:          # metres, y flipped: back in feet on the track's line
            proj = track.project(p.get('x', 0.0) / s.FT_TO_M, -p.get('y', 0.0) / s.FT_TO_M)
            assert proj.offset == pytest.approx(offset, abs=0.3)
    assert first['agv']['frame_id'] == s.AGV_FRAME and first['agv']['frame_locked']
    path = [e for u in updates[1:] for e in u.get('entities', []) if e['id'].startswith('path/')]
    assert path, 'the driven path never came'
    x, y = (path[-1]['lines'][0]['points'][-1].get(k, 0.0) for k in ('x', 'y'))
    last = watched['results']['trace'][-1]
    assert math.dist((x / s.FT_TO_M, -y / s.FT_TO_M), last[1:3]) < 10.0


def test_the_other_channels_speak(watched):
    client = watched['client']
    assert client.channels[c.LIVE_TF]['schemaName'] == 'foxglove.FrameTransform'
    assert client.channels[c.LIVE_EVENTS]['schemaName'] == 'foxglove.Log'
    tf, poses = ([t for t, _ in client.received[topic]] for topic in (c.LIVE_TF, c.LIVE_POSE))
    # A transform per pose, at its simulated time, once subscribed (the channels' subscriptions
    # take effect one after another: one may start a step or two before another).
    assert len(tf) > len(poses) - 5 and tf == poses[len(poses) - len(tf):]
    e = client.json_messages(c.LIVE_DISPLACEMENT)[-1]
    assert (e['eps1_ft'], e['eps2_ft']) == (c.EPSILON_1_FT, c.EPSILON_2_FT)
    assert client.json_messages(c.LIVE_ALGORITHM)[0]['algorithm'] == c.FCFS
    assert any(q['ids'] == [1] for q in client.json_messages(c.LIVE_QUEUE))
    states = client.json_messages(c.LIVE_APDS)      # the run ends as the package is dropped
    assert {'to_house', 'delivering'} <= {m['ds_phase'] for m in states}, states
    assert {'straight', 'stop'} <= {m['agv_state'] for m in states}, states
    messages = pb.schema_messages(client.schema_bytes(c.LIVE_EVENTS))
    lines = [pb.decode(messages, 'foxglove.Log', p)['message']
             for p in client.payloads(c.LIVE_EVENTS)]
    assert any('delivered package 1' in line for line in lines), lines


def test_the_server_is_stopped_at_the_runs_end(watched):
    with socket.socket() as sock, pytest.raises(ConnectionRefusedError):
        sock.connect(('127.0.0.1', watched['port']))
