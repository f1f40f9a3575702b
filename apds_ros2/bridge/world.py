"""Which simulator world the bridge is talking to, and what the APDS was told of its packages.

A restarted simulator (its clock went back: ``values.SimClock``) is a fresh world: its
packages reach the APDS under new ids (``values.WorldIds``) and the APDS's clock runs on, so
the APDS drops the old world's packages as withdrawn and delivers the new world's; a pickup
or delivery of an old world's package is not posted to the new one. After a lost link the
first queue is compared with the last one told: a package that is not what it was means a
fresh world even when the clock did not go back. No I/O here; the worker (``bridge.link``)
reads, posts and logs.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

from apds_ros2.bridge import values as v

Parsed = Sequence[tuple[dict[str, Any], dict[str, Any]]]   # values.parse_queue's (fields, course)


def _key(f: dict[str, Any]) -> tuple:
    """What identifies a package apart from its id (a fresh world may reuse the id)."""
    return (f['house_number'], f['location_x'], f['location_y'], f['delivery_time'],
            f['deadline'])


class Worlds:
    """The current world's clock, ids and packages; see the module docstring."""

    def __init__(self) -> None:
        self.clock = v.SimClock()
        self.ids = v.WorldIds()
        self._packages: dict[int, dict[str, Any]] = {}   # raw id -> its course keys
        self._fields: dict[int, tuple] = {}               # raw id -> what the APDS was told
        self._verify = False          # compare the next queue with the last one

    def lost(self) -> None:
        """The link went down: the clock's next reading may be another world's."""
        self.clock.lost()
        self._verify = True

    def new_world(self) -> None:
        self.ids.new_world()
        self._packages, self._fields = {}, {}
        self._verify = False

    def changed(self, parsed: Parsed) -> int | None:
        """After a lost link, once: the id of a package of the queue that is not the one it
        was (then this is a fresh world); None otherwise."""
        if not self._verify:
            return None
        self._verify = False
        return next((f['id'] for f, _ in parsed
                     if self._fields.get(f['id'], _key(f)) != _key(f)), None)

    def told(self, parsed: Parsed) -> list[dict[str, Any]]:
        """The queue under the APDS's ids, remembered as what the APDS was told
        (RefusedError, remembering nothing, when the ids run out)."""
        out = [{**f, 'id': self.ids.apds(f['id'])} for f, _ in parsed]
        self._packages = {f['id']: course for f, course in parsed}
        self._fields = {f['id']: _key(f) for f, _ in parsed}
        return out

    def outgoing(self, event: dict[str, Any]) -> dict[str, Any] | None:
        """A pickup or delivery of the APDS's as the simulator's package (its id and course
        keys, its time on the simulator's clock); None for a package of a world gone."""
        raw = self.ids.raw(event['id'])
        if raw is None:
            return None
        out = {**self._packages.get(raw, {}), 'id': raw}
        when = event.get('time')
        if when is not None and math.isfinite(when - self.clock.offset):
            out['time'] = when - self.clock.offset
        return out
