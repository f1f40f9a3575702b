"""The bridge's HTTP side: one worker thread talking the ros_shim protocol to a simulator.

No ROS here. The worker polls the simulator's topics (``GET /<topic>``) and hands each new
step's readings, as a ``Frame``, to an inbox; it takes what the APDS publishes from an
``Outbox`` and posts it (``POST /<topic>?<type name>=<value>``). The node
(``apds_ros2.bridge.node``) fills the outbox from its subscriptions and drains the inbox on a
timer, so every rclpy call stays on the executor thread and no HTTP call ever blocks it.

Polling: ``GET /time`` every ``poll_period``; only when the time has changed (a new simulator
step) the pose, e(t), the queue and the algorithm are read too, then the frame is handed
over whole (pose before time, as the simulator publishes them). Posts go out before each GET,
so a velocity command waits for at most one GET.

Connection: one keep-alive HTTP connection (``bridge.transport``). A transport failure
(refused, reset, timeout) loses the link: the worker probes ``GET /`` with exponential
back-off (``backoff_initial`` doubling up to ``backoff_max``) and logs one line per state
change (waiting / connected / lost / reconnected). On every connection the latest velocities
are posted again, waiting pickups/deliveries after them.

A reply it cannot use (not JSON, no known key, a value of the wrong shape or out of bounds,
HTTP 4xx/5xx: the checks are ``apds_ros2.bridge.values``) is logged, counted per topic in
``stats()['unparsed']``, queued in ``notices`` for the node to publish, and skipped: the last
good value stands, the link stays up.

A restarted simulator is a fresh world; ``bridge.world`` keeps the books (new ids for its
packages, the APDS's clock running on, nothing of an old world posted to the new one).
"""

from __future__ import annotations

import math
import threading
import time
import urllib.parse
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from apds_ros2 import constants as c
from apds_ros2.bridge import values as v
from apds_ros2.bridge.outbox import Outbox
from apds_ros2.bridge.transport import Channel, LinkError
from apds_ros2.bridge.world import Worlds
from apds_ros2.shim import protocol as p
from apds_ros2.track.geometry import Track, default_track

WAITING, CONNECTED, LOST = 'waiting', 'connected', 'lost'
POSE_TOPICS = (c.X_POSITION, c.Y_POSITION, c.ANGLE_POSITION, c.DISPLACEMENT)
NOTICE_LIMIT = 1000            # refusals waiting for the node to publish them


@dataclass
class Frame:
    """One simulator step as read over HTTP (time None: the state alone, on connecting)."""

    time: float | None
    pose: dict[str, float] = field(default_factory=dict)   # topic -> value
    queue: list[dict[str, Any]] | None = None               # PackageRequest fields
    algorithm: str | None = None


Log = Callable[[str, str], None]     # (level: 'info'|'warning'|'error', text)


class ShimLink:
    """The worker: see the module docstring. ``start()``, then ``close()``."""

    def __init__(self, url: str, *, track: Track | None = None,
                 poll_period: float = 0.005, timeout: float = 0.5,
                 backoff_initial: float = 0.1, backoff_max: float = 5.0,
                 settle_period: float = 0.5, log: Log | None = None) -> None:
        self.url = url
        self.http = Channel(url, timeout)
        self.track = track if track is not None else default_track()
        self.poll_period = poll_period
        self.timeout = timeout
        self.backoff_initial = backoff_initial
        self.backoff_max = backoff_max
        self.settle_period = settle_period
        self._sink = log or (lambda level, text: None)
        self.history: deque[tuple[float, str, str]] = deque(maxlen=100)   # what was logged
        self.outbox = Outbox()
        self.inbox: deque[Frame] = deque(maxlen=1000)
        self.notices: deque[tuple[str, str]] = deque(maxlen=NOTICE_LIMIT)  # (topic, reason)
        self.world = Worlds()
        self.state = WAITING
        self._stop = threading.Event()
        self._wake = threading.Event()
        self._thread = threading.Thread(target=self._run, name='ros_shim_bridge_http',
                                        daemon=True)
        self._told_waiting = False
        self._lost_at: float | None = None
        self._names: dict[str, str] = {}          # topic -> type name to use
        self._angle_topic = c.ANGLE_POSITION
        self._missing: set[str] = set()
        self._queue_cache: tuple[bytes, Any] | None = None   # (body, parsed or RefusedError)
        self.counts = {'frames': 0, 'gets': 0, 'posts': 0, 'rejected': 0, 'connects': 0,
                       'losses': 0, 'probes': 0, 'restarts': 0, 'stale_posts': 0}
        self.unparsed: dict[str, int] = {}
        self.last_problem: dict[str, str] = {}

    @property
    def clock(self) -> v.SimClock:
        return self.world.clock

    @property
    def ids(self) -> v.WorldIds:
        return self.world.ids

    # --- lifecycle ----------------------------------------------------------------------------
    def _log(self, level: str, text: str) -> None:
        self.history.append((time.monotonic(), level, text))
        self._sink(level, text)

    def start(self) -> None:
        self._thread.start()

    def close(self) -> None:
        self._stop.set()
        self._wake.set()
        self._thread.join(timeout=self.timeout + 2.0)
        self.http.close()

    def wake(self) -> None:
        """Something is waiting in the outbox: post it now rather than at the next poll."""
        self._wake.set()

    def stats(self) -> dict[str, Any]:
        return {'state': self.state, **self.counts, 'unparsed': dict(self.unparsed),
                'outbox': len(self.outbox), 'dropped_events': self.outbox.dropped,
                'angle_topic': self._angle_topic, 'world': self.ids.world,
                'time_offset': self.clock.offset}

    # --- the loop -----------------------------------------------------------------------------
    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                self._loop()
            except Exception as exc:   # a bug must not end the bridge silently: say, go on
                self._log('error', f'bridge worker: {type(exc).__name__}: {exc}; restarting')
                self.http.close()
                self.world.lost()
                self.state = LOST if self.counts['connects'] else WAITING
                self._sleep(self.backoff_max)

    def _loop(self) -> None:
        # The back-off grows over failed probes and over connections lost before one step
        # was read (a simulator that answers GET / but breaks on the topics), and starts
        # afresh only once the link has worked: never a reconnect loop at full speed.
        backoff = self.backoff_initial
        while not self._stop.is_set():
            if self.state != CONNECTED:
                try:
                    table = self._probe()
                except LinkError as exc:
                    self._note_failure(str(exc), backoff)
                    self._sleep(backoff)
                    backoff = min(backoff * 2.0, self.backoff_max)
                    continue
                self._connected(table)
                try:
                    self._settle()
                except LinkError as exc:
                    self._lose(str(exc))
                    self._sleep(backoff)
                    backoff = min(backoff * 2.0, self.backoff_max)
                    continue
            try:
                started = time.monotonic()
                self._cycle()
                backoff = self.backoff_initial
                self._sleep(self.poll_period - (time.monotonic() - started), wakeable=True)
            except LinkError as exc:
                self._lose(str(exc))
                self._sleep(backoff)
                backoff = min(backoff * 2.0, self.backoff_max)

    def _sleep(self, seconds: float, wakeable: bool = False) -> None:
        if seconds <= 0:
            return
        if wakeable:
            self._wake.wait(seconds)
            self._wake.clear()
        else:
            self._stop.wait(seconds)

    def _note_failure(self, reason: str, backoff: float) -> None:
        if self.state == WAITING and not self._told_waiting:
            self._told_waiting = True
            self._log('warning', f'waiting for a ros_shim simulator at {self.url}: {reason}; '
                                 f'retrying with back-off ({self.backoff_initial:g} s doubling '
                                 f'to {self.backoff_max:g} s)')

    def _connected(self, table: dict[str, Any]) -> None:
        names = {k: v for k, v in table.items() if isinstance(k, str) and isinstance(v, str)}
        later = any(v.startswith('std_msgs/') for v in names.values())
        default = {p.FLOAT64: 'std_msgs/Float64' if later else 'Float64',
                   p.DICTIONARY: 'std_msgs/Dictionary' if later else 'Dictionary'}
        self._names = {}
        for topic, kind in ((c.X_VELOCITY, p.FLOAT64), (c.Y_VELOCITY, p.FLOAT64),
                            (c.ANGULAR_VELOCITY, p.FLOAT64), (c.PICKUP, p.DICTIONARY),
                            (c.DELIVERED, p.DICTIONARY)):
            name = names.get(topic)
            ok = name in p.ALIASES[kind] or (kind == p.FLOAT64 and name in p.NUMBER_NAMES)
            self._names[topic] = name if ok else default[kind]
        for topic in (c.TIME, *POSE_TOPICS, c.ANGLE_POSITION_SPEC, c.REQUEST, c.ALGORITHM):
            if topic in names:
                self._names[topic] = names[topic]
        self._angle_topic = (c.ANGLE_POSITION if c.ANGLE_POSITION in names or
                             c.ANGLE_POSITION_SPEC not in names else c.ANGLE_POSITION_SPEC)
        self._missing = set()
        self.counts['connects'] += 1
        if self._lost_at is not None:
            self._log('info', f'reconnected to {self.url} after '
                              f'{time.monotonic() - self._lost_at:.1f} s')
        else:
            self._log('info', f'connected to {self.url}: {len(names)} topics, '
                              f'angle from {self._angle_topic}, type names like '
                              f'{self._names[c.X_VELOCITY]}')
        self._lost_at = None
        self.state = CONNECTED
        self.outbox.resend_streams()

    def _settle(self) -> None:
        """On (re)connecting: hand over the algorithm and the queue alone, then wait
        ``settle_period`` before the first step, so that an APDS told to switch algorithm
        has switched before it reacts to a step (an SS hand-over racing the DS's first
        availability report loses the report)."""
        frame = Frame(time=None)
        if self.clock.last is not None:          # a reconnection: which world is this?
            t = self._read(c.TIME, p.FLOAT64, v.parse_time)
            if t is not None:
                verdict, reason = self.clock.observe(t)
                if verdict == v.RESTART:
                    self._new_world(reason)
        if not self.clock.after_loss:            # no clock to tell: the queue must wait
            frame.queue = self._read_queue()
        frame.algorithm = self._read(c.ALGORITHM, p.STRING, v.parse_algorithm)
        self.inbox.append(frame)
        self._stop.wait(self.settle_period)

    def _lose(self, reason: str) -> None:
        self.http.close()
        self.world.lost()
        self.counts['losses'] += 1
        self._lost_at = time.monotonic()
        self.state = LOST
        self._log('warning', f'lost {self.url}: {reason}; retrying with back-off '
                             f'({self.backoff_initial:g} s doubling to {self.backoff_max:g} s)')

    def _cycle(self) -> None:
        self._flush()
        t = self._read(c.TIME, p.FLOAT64, v.parse_time)
        if t is None:
            return
        verdict, reason = self.clock.observe(t)
        if verdict == v.SAME:
            return
        if verdict == v.REFUSED:
            self._unusable(c.TIME, reason)
            return
        if verdict == v.RESTART:
            self._new_world(reason)
        frame = Frame(time=t + self.clock.offset)
        for topic in (c.X_POSITION, c.Y_POSITION, self._angle_topic, c.DISPLACEMENT):
            self._flush()
            x = self._read(topic, p.FLOAT64, lambda value, t=topic: v.parse_pose(t, value))
            if x is not None:
                frame.pose[c.ANGLE_POSITION if topic == self._angle_topic else topic] = x
        self._flush()
        frame.queue = self._read_queue()
        frame.algorithm = self._read(c.ALGORITHM, p.STRING, v.parse_algorithm)
        self.inbox.append(frame)
        self.counts['frames'] += 1

    def _new_world(self, reason: str) -> None:
        """The simulator behind the URL is a fresh one: see the module docstring."""
        self.world.new_world()
        self._queue_cache = None
        self.counts['restarts'] += 1
        self._log('warning', f'the simulator at {self.url} was restarted ({reason}): a fresh '
                             f'world (number {self.ids.world}); the APDS\'s clock runs on '
                             f'(+{self.clock.offset:g} s), its packages get new ids, and '
                             f'nothing of the old world is posted to it')

    # --- reading ------------------------------------------------------------------------------
    def _get(self, topic: str) -> tuple[int, bytes] | None:
        """GET a topic (None: the simulator has not got it, asked once a connection)."""
        if topic in self._missing:
            return None
        status, body = self.http.request('GET', topic)
        self.counts['gets'] += 1
        if status == 404:
            self._missing.add(topic)
            self._unusable(topic, f'the simulator has no {topic} (HTTP 404); not asked again '
                                  f'until the next connection')
            return None
        return status, body

    def _decode(self, topic: str, kind: str, status: int, body: bytes,
                parse: Callable[[Any], Any]) -> Any:
        """``values``' verdict on one reply; RefusedError for anything it will not hand over."""
        raw = v.decode_reply(status, body, kind, self._names.get(topic))
        if raw is None:
            return None                  # the simulator has published nothing there yet
        try:
            return parse(raw)
        except v.RefusedError:
            raise
        except Exception as exc:   # a checker that chokes refuses the value
            raise v.RefusedError(f'unreadable value ({type(exc).__name__}: '
                                 f'{v.show(exc)})') from None

    def _read(self, topic: str, kind: str, parse: Callable[[Any], Any]) -> Any:
        reply = self._get(topic)
        if reply is None:
            return None
        try:
            return self._decode(topic, kind, *reply, parse)
        except v.RefusedError as exc:
            self._unusable(topic, str(exc))
            return None

    def _read_queue(self) -> list[dict[str, Any]] | None:
        """/request as PackageRequest fields under the APDS's ids. An unchanged body is not
        checked again (the queue is read every step). The first queue after a lost link, if
        the clock ran on, is compared with the last: a package that is not what it was means
        a fresh world all the same."""
        reply = self._get(c.REQUEST)
        if reply is None:
            return None
        cache = self._queue_cache
        if cache is not None and cache[0] == reply[1] and reply[0] == 200:
            parsed = cache[1]
        else:
            try:
                parsed = self._decode(c.REQUEST, p.LIST, *reply,
                                      lambda value: v.parse_queue(value, self.track))
            except v.RefusedError as exc:
                parsed = exc
            self._queue_cache = (reply[1], parsed) if reply[0] == 200 else None
        if isinstance(parsed, v.RefusedError):
            self._unusable(c.REQUEST, str(parsed))
            return None
        if parsed is None:
            return None
        changed = self.world.changed(parsed)
        if changed is not None:
            self._new_world(f'package {changed} is not the one it was before the link was '
                            f'lost')
        try:
            return self.world.told(parsed)
        except v.RefusedError as exc:
            self._unusable(c.REQUEST, str(exc))
            return None

    def _unusable(self, topic: str, reason: str) -> None:
        n = self.unparsed.get(topic, 0) + 1
        self.unparsed[topic] = n
        self.last_problem[topic] = reason
        if n == 1 or n % 100 == 0:
            self._log('warning', f'skipped a value of {topic} ({n} so far): {reason}')
            self.notices.append((topic, f'{reason} ({n} so far)'))

    # --- writing ------------------------------------------------------------------------------
    def _flush(self) -> None:
        while (item := self.outbox.pop()) is not None:
            topic, value = item
            try:
                self._post(topic, value)
            except LinkError:
                if topic in (c.PICKUP, c.DELIVERED):
                    self.outbox.push_front(topic, value, False)   # sent again on reconnect
                raise

    def _post(self, topic: str, value: Any) -> None:
        name = self._names.get(topic, 'Float64')
        if topic in (c.PICKUP, c.DELIVERED):
            out = self.world.outgoing(value)
            if out is None:
                self.counts['stale_posts'] += 1
                reason = (f'not posted: package {value["id"]} is not one of the current '
                          f'simulator world\'s (world {self.ids.world}; the simulator was '
                          f'restarted since the APDS took it)')
                self._log('warning', f'{topic} {reason}')
                self.notices.append((topic, reason))
                return
            text = p.post_value(p.DICTIONARY, out)
        else:
            if not math.isfinite(value):
                self._unusable(topic, f'not posted: non-finite {value!r}')
                return
            text = p.post_value(p.FLOAT64, value)
        query = urllib.parse.urlencode({name: text})
        status, body = self.http.request('POST', f'{topic}?{query}')
        self.counts['posts'] += 1
        if status != 200:
            self.counts['rejected'] += 1
            self._log('warning', f'the simulator refused POST {topic} {text}: HTTP {status} '
                                 f'{body[:160]!r}')

    # --- transport ----------------------------------------------------------------------------
    def _probe(self) -> dict[str, Any]:
        self.counts['probes'] += 1
        return self.http.probe()
