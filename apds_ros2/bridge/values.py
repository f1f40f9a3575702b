"""What the bridge accepts from a ros_shim simulator, as pure functions (no ROS, no I/O).

Every value the worker receives goes through here before the APDS can see it: a GET reply's
status and body (``decode_reply``), then the topic's value (``parse_time``, ``parse_pose``,
``parse_queue``, ``parse_algorithm``). Each either returns the value the APDS gets or raises
``RefusedError`` with a reason a person can act on; nothing else escapes (a decoder that chokes on
a value, deep nesting or a number too large for a float, refuses it), because a bad reply
must cost the APDS one reading, never the link.

The bounds are the project simulator's own (``apds_ros2.ecs.world``): what it would refuse to
hold, the bridge refuses to hand over, so the APDS sees from a course simulator only what it
could see from the project's.

Two stateful pieces keep one run's numbers consistent when the simulator behind the URL is
restarted (a fresh world: its clock from 0, its own package ids, likely the old ones again):

* ``SimClock`` judges each /time reading (new step, same step, refused, restart) and keeps
  the APDS's clock running on across a restart (APDS time = simulator time + offset), since
  the APDS's machines measure durations on it and would wait out a clock that went back;
* ``WorldIds`` gives each world's packages ids the APDS has not seen (the first world keeps
  the simulator's own), so a new world's package 1 is not taken for the old world's, already
  delivered or on board, and maps the APDS's pickups and deliveries back to the world they
  belong to (none for a package of a world that is gone).
"""

from __future__ import annotations

import json
import math
import re
from collections import OrderedDict
from typing import Any

from apds_ros2 import algorithm
from apds_ros2 import constants as c
from apds_ros2.ecs.world import MAX_DELIVERY_TIME_S, MAX_QUEUE, MAX_TIME_S
from apds_ros2.shim import protocol as p
from apds_ros2.track.geometry import Track

POSE_LIMIT_FT = 1e5       # |x|, |y|, |e|: the course track spans ~800 ft; beyond is absurd
ANGLE_LIMIT_RAD = 1e6     # |theta|: an unwrapped heading may grow, but not this far
MAX_QUEUE_ENTRIES = MAX_QUEUE   # /request entries at most (the project simulator's bound)
JUMP_LIMIT_S = 60.0       # s of simulation time two successive readings may differ by
RESTART_CONFIRM = 3       # readings running on from a clock that went back = a restart
ID_MAP_LIMIT = 100_000    # ids of the current world remembered (oldest forgotten first)

_NUMBER_RE = re.compile(r'^\s*-?(0|[1-9][0-9]*)(\.[0-9]+)?([eE][+-]?[0-9]+)?\s*$')
LIMITS = {c.X_POSITION: POSE_LIMIT_FT, c.Y_POSITION: POSE_LIMIT_FT,
          c.ANGLE_POSITION: ANGLE_LIMIT_RAD, c.ANGLE_POSITION_SPEC: ANGLE_LIMIT_RAD,
          c.DISPLACEMENT: POSE_LIMIT_FT}


class RefusedError(ValueError):
    """A value the bridge will not hand over, with the reason."""


def show(value: Any, limit: int = 60) -> str:
    """A value for a reason: short, printable, never failing (huge ints, odd text)."""
    try:
        text = repr(value)
    except Exception:   # a repr that fails must not hide the refusal
        text = f'<{type(value).__name__}>'
    return text if len(text) <= limit else text[:limit - 3] + '...'


# --- the reply ------------------------------------------------------------------------------
def decode_reply(status: int, body: bytes, kind: str, preferred: str | None = None) -> Any:
    """The value in a GET reply (None: the simulator has published nothing there yet)."""
    if status != 200:
        raise RefusedError(f'HTTP {status}: {show(body[:120])}')
    try:
        data = json.loads(body)
    except (ValueError, RecursionError):
        raise RefusedError(f'not JSON: {show(body[:80])}') from None
    try:
        raw = p.value_of(data, kind, preferred)
    except ValueError as exc:
        raise RefusedError(str(exc)) from None
    except Exception as exc:   # a reply the decoder chokes on is refused
        raise RefusedError(f'unreadable reply ({type(exc).__name__})') from None
    return None if raw is None or raw == '' else raw


def number(value: Any, what: str) -> float:
    """A finite float from a JSON number or a plain ASCII decimal string."""
    if isinstance(value, str):
        if len(value) > 64 or not _NUMBER_RE.match(value):
            raise RefusedError(f'{what} is not a number: {show(value)}')
        value = float(value)
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise RefusedError(f'{what} is not a number: {show(value)}')
    try:
        x = float(value)
    except OverflowError:
        raise RefusedError(f'{what} is too large: {show(value)}') from None
    if not math.isfinite(x):
        raise RefusedError(f'{what} is not finite: {x!r}')
    return x


def parse_time(value: Any) -> float:
    """A /time reading: seconds of simulation time, 0 ≤ t ≤ MAX_TIME_S."""
    t = number(value, '/time')
    if not 0.0 <= t <= MAX_TIME_S:
        raise RefusedError(f'/time {t:g} is outside 0..{MAX_TIME_S:g} s')
    return t


def parse_pose(topic: str, value: Any) -> float:
    """A pose or e(t) reading, within the topic's bound."""
    x = number(value, topic)
    limit = LIMITS[topic]
    if abs(x) > limit:
        raise RefusedError(f'{topic} {x:g} is beyond ±{limit:g}')
    return x


def parse_algorithm(value: Any) -> str:
    """FCFS or EDF from an /algorithm reading (FIFO is FCFS); plain ASCII only, so that
    look-alikes ('ＥＤＦ', 'ﬁfo') are refused rather than guessed."""
    if not isinstance(value, str):
        raise RefusedError(f'/algorithm is not a string: {show(value)}')
    name, problem = algorithm.parse_algorithm(value)
    if problem is not None:
        raise RefusedError(f'/algorithm {show(value)} refused: {problem}')
    return name


def parse_queue(value: Any, track: Track) -> list[tuple[dict[str, Any], dict[str, Any]]]:
    """A /request reading: per entry (PackageRequest fields with the simulator's own id, the
    entry's course keys as the simulator wrote them). Any bad entry refuses the whole reading,
    so the last good queue stands (a queue short of one entry would withdraw that package
    from the APDS, and its return would stamp it as a new arrival)."""
    if isinstance(value, str):
        try:
            value = json.loads(value)
        except (ValueError, RecursionError):
            raise RefusedError(f'the queue is not a list: {show(value)}') from None
    if not isinstance(value, list):
        raise RefusedError(f'the queue is not a list: {show(value)}')
    if len(value) > MAX_QUEUE_ENTRIES:
        raise RefusedError(f'the queue has {len(value)} entries, more than {MAX_QUEUE_ENTRIES}')
    houses = {n: (h.x, h.y) for n, h in track.houses.items()}
    try:
        fields = p.queue_value(value, houses)
    except ValueError as exc:
        raise RefusedError(str(exc)) from None
    except Exception as exc:   # e.g. a number too large for a float
        raise RefusedError(f'the queue cannot be read ({type(exc).__name__}: '
                           f'{show(exc)})') from None
    out: list[tuple[dict[str, Any], dict[str, Any]]] = []
    first: dict[int, int] = {}
    for i, (f, raw) in enumerate(zip(fields, value, strict=True)):
        pid = f['id']
        if pid in first:
            raise RefusedError(f'queue entries {first[pid]} and {i} have the same id {pid}')
        first[pid] = i
        problem = package_problem(f, track)
        if problem is not None:
            raise RefusedError(f'queue entry {i} (id {pid}): {problem}')
        if isinstance(raw, str):
            raw = json.loads(raw)
        course = {k: raw[k] for k in p.COURSE_KEYS if k in raw} if isinstance(raw, dict) else {}
        out.append((f, {**course, 'id': pid}))
    return out


def package_problem(f: dict[str, Any], track: Track) -> str | None:
    """Why the APDS could not deliver this package (None: it could), by the project
    simulator's rules: a known house, a location at it and on the road, bounded times."""
    dt, deadline = f['delivery_time'], f['deadline']
    if not 0.0 <= dt <= MAX_DELIVERY_TIME_S:
        return f'delivery_time {dt:g} s is outside 0..{MAX_DELIVERY_TIME_S:g} s'
    if not 0.0 <= deadline <= MAX_TIME_S:
        return f'deadline {deadline:g} s is outside 0..{MAX_TIME_S:g} s'
    if f['house_number'] not in track.houses:
        return (f'unknown house {f["house_number"]} (houses: '
                f'{", ".join(map(str, track.houses))})')
    key = (id(track), f['house_number'], f['location_x'], f['location_y'])
    problem = _PLACES.get(key, '?')
    if problem == '?':
        if len(_PLACES) >= 4096:
            _PLACES.clear()
        problem = _PLACES[key] = _place_problem(track, *key[1:])
    return problem


_PLACES: dict[tuple[int, int, float, float], str | None] = {}   # (track, house, x, y) -> why


def _place_problem(track: Track, number: int, x: float, y: float) -> str | None:
    """Why a location cannot be house ``number``'s drop-off (cached: most are the house's)."""
    house = track.houses[number]
    d = math.hypot(x - house.x, y - house.y)
    if d > c.ARRIVAL_RADIUS_FT:
        return (f'location ({x:g}, {y:g}) is {d:.3g} ft from house {number} at '
                f'({house.x:g}, {house.y:g}); the limit is {c.ARRIVAL_RADIUS_FT:g} ft')
    near = track.project(x, y, hint=_house_segment(track, number))
    off = math.hypot(x - near.x, y - near.y)
    allowed = max(track.half_width, math.hypot(house.x - house.stop_x, house.y - house.stop_y))
    if off > allowed + 1e-9:
        return f'location ({x:g}, {y:g}) is off the road: {off:.1f} ft from its centreline'
    return None


_SEGMENTS: dict[tuple[int, int], int] = {}


def _house_segment(track: Track, house: int) -> int:
    """The centreline segment nearest a house: a hint that makes ``project`` walk a few
    segments instead of searching them all (a queue is checked entry by entry)."""
    key = (id(track), house)
    seg = _SEGMENTS.get(key)
    if seg is None:
        h = track.houses[house]
        seg = _SEGMENTS[key] = track.project(h.x, h.y).segment
    return seg


# --- one run across restarts ----------------------------------------------------------------
NEW, SAME, REFUSED, RESTART = 'new', 'same', 'refused', 'restart'


class SimClock:
    """Judges /time readings and keeps the APDS's clock monotonic across restarts.

    While connected, the clock should only run forward by less than ``JUMP_LIMIT_S`` a
    reading; a reading that goes back (or leaps) is refused unless ``RESTART_CONFIRM``
    readings in a row run on from it, which one glitch cannot fake. After a lost link the
    loss is the evidence: a clock that went back is a restarted simulator at once (its queue
    must not be read under the old world's ids), one that ran on is the same world.
    """

    def __init__(self) -> None:
        self.last: float | None = None      # the last accepted reading (simulator time)
        self.offset = 0.0                   # APDS time - simulator time
        self.after_loss = False
        self._run: list[float] = []         # readings running on from a discontinuity

    @property
    def apds_last(self) -> float | None:
        return None if self.last is None else self.last + self.offset

    def lost(self) -> None:
        """The link was lost: the next reading decides which world is back."""
        self.after_loss, self._run = True, []

    def observe(self, t: float) -> tuple[str, str]:
        """(NEW | SAME | REFUSED | RESTART, reason) for a valid reading ``t``."""
        last = self.last
        if last is None:
            return self._accept(t, NEW)
        if t == last:
            self.after_loss = False
            return SAME, ''
        if self.after_loss:
            self.after_loss = False
            return self._accept(t, RESTART if t < last else NEW,
                                f'the clock went back from {last:g} to {t:g} s across a lost '
                                f'link' if t < last else '')
        if last < t <= last + JUMP_LIMIT_S:
            self._run = []
            return self._accept(t, NEW)
        run = self._run
        if run and t == run[-1]:
            return SAME, ''
        if run and run[-1] < t <= run[-1] + JUMP_LIMIT_S:
            run.append(t)
        else:
            self._run = run = [t]
        what = 'went back' if t < last else f'leapt over {JUMP_LIMIT_S:g} s'
        if len(run) >= RESTART_CONFIRM:
            self._run = []
            return self._accept(t, RESTART if t < last else NEW,
                                f'the clock {what} from {last:g} to {run[0]:g} s and ran on '
                                f'for {len(run)} readings')
        return REFUSED, (f'/time {t:g} {what} from {last:g} s: held back until '
                         f'{RESTART_CONFIRM} readings run on from it (a restarted simulator)')

    def _accept(self, t: float, verdict: str, reason: str = '') -> tuple[str, str]:
        if verdict == RESTART:
            # Continue one control step after the last time the APDS saw.
            self.offset = max(self.offset, self.apds_last + c.CONTROL_PERIOD_S - t)
        self.last = t
        return verdict, reason


class WorldIds:
    """Package ids between the simulator's worlds and the APDS's one run.

    World 0 keeps the simulator's ids (0, the APDS's 'unassigned', becomes ``p.MAX_ID``).
    Each later world's packages get ids above every id handed out before, in the order they
    first appear, so the APDS never confuses them with packages of a world that is gone.
    """

    def __init__(self) -> None:
        self.world = 0
        self._to_apds: OrderedDict[int, int] = OrderedDict()   # this world's raw -> APDS
        self._to_raw: dict[int, int] = {}
        self._retired: set[int] = set()   # APDS ids of earlier worlds (the SS keeps them)
        self._top = 0                                 # the largest APDS id handed out

    def new_world(self) -> None:
        self.world += 1
        self._retired |= set(self._to_raw)
        self._to_apds.clear()
        self._to_raw.clear()

    def apds(self, raw: int) -> int:
        """The APDS's id of this world's package ``raw`` (ValueError if it cannot have one)."""
        pid = self._to_apds.get(raw)
        if pid is not None:
            self._to_apds.move_to_end(raw)
            return pid
        if self.world == 0:
            pid = raw if raw != 0 else p.MAX_ID
            if pid in self._to_raw:
                raise RefusedError(f'package id {raw} clashes with the id {pid} given to the '
                              f'simulator\'s package {self._to_raw[pid]}')
        else:
            pid = self._top
            for _ in range(len(self._to_raw) + len(self._retired) + 2):
                pid = pid % p.MAX_ID + 1
                if pid not in self._to_raw and pid not in self._retired:
                    break
        if len(self._to_apds) >= ID_MAP_LIMIT:
            _, old = self._to_apds.popitem(last=False)
            del self._to_raw[old]
        self._to_apds[raw] = pid
        self._to_raw[pid] = raw
        self._top = max(self._top, pid) if self.world == 0 else pid
        return pid

    def raw(self, pid: int) -> int | None:
        """The simulator's id of the APDS's package ``pid`` in this world (None: not of it)."""
        raw = self._to_raw.get(pid)
        if raw is None and self.world == 0 and pid != p.MAX_ID:
            return pid        # world 0 keeps the simulator's ids, seen or not
        return raw
