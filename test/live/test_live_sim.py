"""``./apds sim --foxglove``: the live view in the simulator's own process, with no APDS
driving: the standing AGV's poses come, and Ctrl-C (SIGINT) stops the command cleanly, the
live view's server with it."""

from __future__ import annotations

import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
from kit.foxglove_ws import FoxgloveClient

from apds_ros2 import constants as c

pytestmark = pytest.mark.system
ROOT = Path(__file__).resolve().parents[2]


def free_ports(n: int) -> list[int]:
    socks = [socket.socket() for _ in range(n)]
    try:
        for sock in socks:
            sock.bind(('127.0.0.1', 0))
        return [sock.getsockname()[1] for sock in socks]
    finally:
        for sock in socks:
            sock.close()


def test_the_simulator_alone_serves_the_live_view_and_stops_on_ctrl_c():
    shim, live = free_ports(2)
    proc = subprocess.Popen(
        [sys.executable, '-m', 'apds_ros2.tools.cli', 'sim', '--port', str(shim), '--rtf',
         '5', '--foxglove', '--foxglove-port', str(live)], cwd=ROOT,
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        client = FoxgloveClient(f'ws://127.0.0.1:{live}', timeout=30)
        client.wait_for([c.LIVE_POSE, c.LIVE_SCENE])
        client.subscribe([c.LIVE_POSE, c.LIVE_SCENE])
        deadline = time.monotonic() + 30
        while len(client.payloads(c.LIVE_POSE)) < 30 and time.monotonic() < deadline:
            time.sleep(0.1)
        proc.send_signal(signal.SIGINT)
        output, _ = proc.communicate(timeout=30)
        client.wait_closed(timeout=5)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 0, output[-3000:]
    assert f'Foxglove:          ws://127.0.0.1:{live}' in output
    assert output.rstrip().endswith('stopped.'), output[-2000:]
    poses = client.json_messages(c.LIVE_POSE)
    assert len(poses) > 20
    steps = [round(p['t'] / 0.1) for p in poses]
    assert steps == list(range(steps[0], steps[0] + len(steps)))    # every step, in order
    assert {(p['x'], p['y']) for p in poses} == {(52.5, 267.5)}      # nobody drives it
    assert client.payloads(c.LIVE_SCENE)                             # the scene, on subscribing
    with socket.socket() as sock, pytest.raises(ConnectionRefusedError):
        sock.connect(('127.0.0.1', live))
