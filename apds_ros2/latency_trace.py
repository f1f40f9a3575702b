"""The control loop's opt-in latency trace: when each /displacement sample leaves the
simulator and when the AGV's answer to it leaves the AGV (bench/bench_latency.py reads it;
docs/performance.md, "Latency", says why a trace and what it costs).

Off unless a node's ``latency_trace`` parameter names a file. Then the simulator notes every
/displacement sample just before it publishes it (``sample <ns> <step> <e>``), and the AGV,
at each reaction while active, the moment its velocity commands have left their publishers
(every ``publish()`` returned; when nothing changed, nothing is sent and this is the moment
its decision stood), with the reaction's start and the displacement it acted on
(``command <ns> <started ns> <t> <e> <messages sent>``). The stamps are CLOCK_MONOTONIC
(``time.perf_counter_ns``): one clock for every process on a host, so a trace of one process
per node compares as one of a single process does.

A line is appended with one write(2) (~3 us) outside the span it measures: the simulator's
is held and written just before its next stamp, the AGV's just after its own. The file is
appended to, never truncated (a respawned node goes on in it): give each run a fresh path.
"""

from __future__ import annotations

import os
import time
import weakref
from pathlib import Path

from rclpy.node import Node

from apds_ros2.node_support import declare

PARAMETER = 'latency_trace'
SAMPLE = 'sample'       # the simulator: a /displacement sample about to be published
COMMAND = 'command'     # the AGV: a reaction's velocity commands sent (or none needed)


def _line(kind: str, stamp: int, fields: tuple[object, ...]) -> bytes:
    return ' '.join((kind, str(stamp), *map(repr, fields))).encode() + b'\n'


def _close(fd: int, held: list[bytes]) -> None:
    if held[0]:
        os.write(fd, held[0])
    os.close(fd)


class LatencyTrace:
    """Stamped lines appended to one file; closed (the held line written) when collected or
    at exit."""

    def __init__(self, path: str) -> None:
        self._fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_APPEND, 0o644)
        self._held = [b'']
        self._closer = weakref.finalize(self, _close, self._fd, self._held)

    def hold(self, kind: str, *fields: object) -> None:
        """Stamp now, before what is to be measured; the line is written at the next call
        (or on close), so writing it does not delay what follows the stamp."""
        if self._held[0]:
            os.write(self._fd, self._held[0])
        self._held[0] = _line(kind, time.perf_counter_ns(), fields)

    def write(self, kind: str, *fields: object) -> None:
        """Stamp now, once what is measured is done, and write the line at once."""
        os.write(self._fd, _line(kind, time.perf_counter_ns(), fields))

    def close(self) -> None:
        self._closer()


def from_parameter(node: Node) -> LatencyTrace | None:
    """The node's trace as its ``latency_trace`` parameter asks (None: off). A file that cannot
    be opened is said in one line and the node runs untraced."""
    path = declare(node, PARAMETER, '',
                   "append the control loop's latency trace to this file ('' = off; "
                   'apds_ros2/latency_trace.py)')
    if not path:
        return None
    try:
        return LatencyTrace(path)
    except OSError as exc:
        node.get_logger().error(f'{PARAMETER}: cannot open {path!r} ({exc.strerror}): '
                                'running untraced')
        return None


def read(path: str | Path) -> dict[str, list[tuple[int | float, ...]]]:
    """The lines of a trace by kind, their fields as numbers (stamps and counts int), in the
    order written; {} for a file that is missing."""
    out: dict[str, list[tuple[int | float, ...]]] = {}
    p = Path(path)
    if not p.is_file():
        return out
    for line in p.read_text().splitlines():
        kind, *fields = line.split()
        out.setdefault(kind, []).append(tuple(
            int(f) if f.lstrip('-').isdigit() else float(f) for f in fields))
    return out
