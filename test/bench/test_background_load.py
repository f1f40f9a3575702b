"""The load generator of ./apds bench (bench.BackgroundLoad): its busy loops are its own, all
gone when it is left, and a loop whose starter died ends by itself (no orphan spinning)."""

from __future__ import annotations

import os
import subprocess
import sys
import time

import pytest

from apds_ros2.tools import bench

pytestmark = pytest.mark.system


def alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    with open(f'/proc/{pid}/stat') as f:
        return f.read().rsplit(')', 1)[1].split()[0] != 'Z'


def test_loops_start_and_are_all_stopped() -> None:
    load = bench.BackgroundLoad(3.0, settle_s=0.0)
    with load:
        load._set(3)
        pids = [p.pid for p in load._procs]
        assert len(pids) == 3 and all(alive(pid) for pid in pids)
    assert not load._procs and not any(alive(pid) for pid in pids)


def test_a_loop_ends_when_its_starter_dies() -> None:
    starter = ('import os, subprocess, sys\n'
               f'loop = {bench.BUSY_LOOP!r}\n'
               'p = subprocess.Popen([sys.executable, "-c", loop, str(os.getpid())],\n'
               '                     stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)\n'
               'print(p.pid, flush=True)\n')
    out = subprocess.run([sys.executable, '-c', starter], capture_output=True, text=True,
                         timeout=30)
    pid = int(out.stdout.split()[0])
    end = time.monotonic() + 10
    while alive(pid) and time.monotonic() < end:
        time.sleep(0.1)
    assert not alive(pid)
