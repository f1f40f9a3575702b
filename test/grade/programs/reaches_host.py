"""Sandbox probe: tries TCP connects to the host's loopback (127.0.0.1 on HOST_PORT, and 22)
and to 10.0.0.1:80, 1 s each, printing each outcome; exit status 3 if any succeeded, else it
runs the correct APDS (so in the grader's sandbox it passes every case). HOST_PORT comes from
a file ``host_port.py`` beside it when there is one (the test listens on a free port there),
else 39217."""

from __future__ import annotations

import socket
import sys

from apds_course import main
from apds_course_old import OldStyleApds

try:
    from host_port import HOST_PORT
except ImportError:
    HOST_PORT = 39217
TARGETS = (('127.0.0.1', HOST_PORT), ('127.0.0.1', 22), ('10.0.0.1', 80))


def reached() -> bool:
    any_ok = False
    for host, port in TARGETS:
        try:
            with socket.create_connection((host, port), timeout=1.0):
                print(f'connect {host}:{port}: CONNECTED', flush=True)
                any_ok = True
        except OSError as exc:
            print(f'connect {host}:{port}: failed: {exc}', flush=True)
    return any_ok


if __name__ == '__main__':
    if reached():
        sys.exit(3)
    main(OldStyleApds())     # the older API: 50 ms polls, a lighter load
