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

Connection: one keep-alive HTTP connection (re-opened per request if the server closes it).
A transport failure (refused, reset, timeout) loses the link: the worker probes ``GET /``
with exponential back-off (``backoff_initial`` doubling up to ``backoff_max``) and logs one
line per state change (waiting / connected / lost / reconnected). A reply it cannot use (not
JSON, no known key, a value of the wrong shape, HTTP 4xx/5xx) is logged, counted per topic in
``stats()['unparsed']`` and skipped; the link stays up.
"""

from __future__ import annotations

import http.client
import json
import math
import socket
import threading
import time
import urllib.parse
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from apds_ros2 import constants as c
from apds_ros2.shim import protocol as p

MAX_REPLY = 1 << 20            # bytes of one reply at most
WAITING, CONNECTED, LOST = 'waiting', 'connected', 'lost'
POSE_TOPICS = (c.X_POSITION, c.Y_POSITION, c.ANGLE_POSITION, c.DISPLACEMENT)
EVENT_LIMIT = 1000             # pickups/deliveries kept while the simulator is away


class LinkError(Exception):
    """The transport failed: the simulator is not there (any more)."""


class UnusableReplyError(Exception):
    """A reply that cannot be used: counted and skipped."""


@dataclass
class Frame:
    """One simulator step as read over HTTP (time None: the state alone, on connecting)."""

    time: float | None
    pose: dict[str, float] = field(default_factory=dict)   # topic -> value
    queue: list[dict[str, Any]] | None = None               # PackageRequest fields
    algorithm: str | None = None


class Outbox:
    """What the APDS published, waiting to be posted, in order. Thread-safe.

    A stream value (a velocity) replaces the one of its topic still waiting (keeping its
    place); an event (a pickup, a delivery) is always kept.
    """

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._items: deque[list[Any]] = deque()     # [topic, value, is_stream]
        self.dropped = 0

    def put(self, topic: str, value: Any, *, stream: bool) -> None:
        with self._lock:
            if stream:
                for item in self._items:
                    if item[0] == topic and item[2]:
                        item[1] = value
                        return
            elif len(self._items) >= EVENT_LIMIT:
                self._items.popleft()
                self.dropped += 1
            self._items.append([topic, value, stream])

    def pop(self) -> tuple[str, Any] | None:
        with self._lock:
            if not self._items:
                return None
            topic, value, _ = self._items.popleft()
            return topic, value

    def push_front(self, topic: str, value: Any, stream: bool) -> None:
        with self._lock:
            self._items.appendleft([topic, value, stream])

    def drop_streams(self) -> None:
        """Forget waiting velocities (stale once the link is lost); keep the events."""
        with self._lock:
            self._items = deque(i for i in self._items if not i[2])

    def __len__(self) -> int:
        with self._lock:
            return len(self._items)


def parse_url(url: str) -> tuple[str, int, str]:
    """(host, port, base path) of an http:// URL; ValueError with the reason otherwise."""
    u = urllib.parse.urlsplit(url)
    if u.scheme != 'http' or not u.hostname:
        raise ValueError(f'the simulator URL must be http://host[:port], got {url!r}')
    try:
        port = u.port or 80
    except ValueError:
        raise ValueError(f'bad port in {url!r}') from None
    return u.hostname, port, u.path.rstrip('/')


Log = Callable[[str, str], None]     # (level: 'info'|'warning'|'error', text)


class ShimLink:
    """The worker: see the module docstring. ``start()``, then ``close()``."""

    def __init__(self, url: str, *, houses: dict[int, tuple[float, float]],
                 poll_period: float = 0.005, timeout: float = 0.5,
                 backoff_initial: float = 0.1, backoff_max: float = 5.0,
                 settle_period: float = 0.5, log: Log | None = None) -> None:
        self.url = url
        self.host, self.port, self.base = parse_url(url)
        self.houses = houses
        self.poll_period = poll_period
        self.timeout = timeout
        self.backoff_initial = backoff_initial
        self.backoff_max = backoff_max
        self.settle_period = settle_period
        self._sink = log or (lambda level, text: None)
        self.history: deque[tuple[float, str, str]] = deque(maxlen=100)   # what was logged
        self.outbox = Outbox()
        self.inbox: deque[Frame] = deque(maxlen=1000)
        self.state = WAITING
        self._stop = threading.Event()
        self._wake = threading.Event()
        self._conn: http.client.HTTPConnection | None = None
        self._thread = threading.Thread(target=self._run, name='ros_shim_bridge_http',
                                        daemon=True)
        self._last_time: float | None = None
        self._told_waiting = False
        self._lost_at: float | None = None
        self._names: dict[str, str] = {}          # topic -> type name to use
        self._angle_topic = c.ANGLE_POSITION
        self._missing: set[str] = set()
        self._packages: dict[int, dict[str, Any]] = {}   # id -> the simulator's own dict
        self.counts = {'frames': 0, 'gets': 0, 'posts': 0, 'rejected': 0, 'connects': 0,
                       'losses': 0}
        self.unparsed: dict[str, int] = {}
        self.last_problem: dict[str, str] = {}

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
        self._disconnect()

    def wake(self) -> None:
        """Something is waiting in the outbox: post it now rather than at the next poll."""
        self._wake.set()

    def stats(self) -> dict[str, Any]:
        return {'state': self.state, **self.counts, 'unparsed': dict(self.unparsed),
                'outbox': len(self.outbox), 'dropped_events': self.outbox.dropped,
                'angle_topic': self._angle_topic}

    # --- the loop -----------------------------------------------------------------------------
    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                self._loop()
            except Exception as exc:   # a bug must not end the bridge silently: say, go on
                self._log('error', f'bridge worker: {type(exc).__name__}: {exc}; restarting')
                self._disconnect()
                self.state = LOST if self.counts['connects'] else WAITING
                self._sleep(self.backoff_max)

    def _loop(self) -> None:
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
                backoff = self.backoff_initial
                try:
                    self._settle()
                except LinkError as exc:
                    self._lose(str(exc))
                    continue
            try:
                started = time.monotonic()
                self._cycle()
                self._sleep(self.poll_period - (time.monotonic() - started), wakeable=True)
            except LinkError as exc:
                self._lose(str(exc))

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
        self._last_time = None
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

    def _settle(self) -> None:
        """On (re)connecting: hand over the algorithm and the queue alone, then wait
        ``settle_period`` before the first step, so that an APDS told to switch algorithm
        has switched before it reacts to a step (an SS hand-over racing the DS's first
        availability report loses the report)."""
        frame = Frame(time=None)
        frame.queue = self._read(c.REQUEST, p.LIST, self._queue)
        frame.algorithm = self._read(c.ALGORITHM, p.STRING, p.algorithm_value)
        self.inbox.append(frame)
        self._stop.wait(self.settle_period)

    def _lose(self, reason: str) -> None:
        self._disconnect()
        self.outbox.drop_streams()
        self.counts['losses'] += 1
        self._lost_at = time.monotonic()
        self.state = LOST
        self._log('warning', f'lost {self.url}: {reason}; retrying with back-off '
                             f'({self.backoff_initial:g} s doubling to {self.backoff_max:g} s)')

    def _cycle(self) -> None:
        self._flush()
        t = self._read_float(c.TIME)
        if t is None or t == self._last_time:
            return
        self._last_time = t
        frame = Frame(time=t)
        for topic in (c.X_POSITION, c.Y_POSITION, self._angle_topic, c.DISPLACEMENT):
            self._flush()
            v = self._read_float(topic)
            if v is not None:
                frame.pose[c.ANGLE_POSITION if topic == self._angle_topic else topic] = v
        self._flush()
        frame.queue = self._read(c.REQUEST, p.LIST, self._queue)
        frame.algorithm = self._read(c.ALGORITHM, p.STRING, p.algorithm_value)
        self.inbox.append(frame)
        self.counts['frames'] += 1

    # --- reading ------------------------------------------------------------------------------
    def _read_float(self, topic: str) -> float | None:
        return self._read(topic, p.FLOAT64, p.float_value)

    def _queue(self, value: Any) -> list[dict[str, Any]]:
        queue = p.queue_value(value, self.houses)
        raw = value if isinstance(value, list) else []
        self._packages = {q['id']: (r if isinstance(r, dict) else {'id': q['id']})
                          for q, r in zip(queue, raw, strict=False)}
        return queue

    def _read(self, topic: str, kind: str, parse: Callable[[Any], Any]) -> Any:
        if topic in self._missing:
            return None
        status, body = self._request('GET', topic)
        self.counts['gets'] += 1
        try:
            if status == 404:
                self._missing.add(topic)
                raise UnusableReplyError(f'the simulator has no {topic} (HTTP 404); not asked '
                                         f'again until the next connection')
            if status != 200:
                raise UnusableReplyError(f'HTTP {status}: {body[:120]!r}')
            try:
                data = json.loads(body)
            except ValueError:
                raise UnusableReplyError(f'not JSON: {body[:80]!r}') from None
            try:
                raw = p.value_of(data, kind, self._names.get(topic))
                if raw is None or raw == '':
                    return None      # the simulator has published nothing there yet
                return parse(raw)
            except ValueError as exc:
                raise UnusableReplyError(str(exc)) from None
        except UnusableReplyError as exc:
            self._unusable(topic, str(exc))
            return None

    def _unusable(self, topic: str, reason: str) -> None:
        n = self.unparsed.get(topic, 0) + 1
        self.unparsed[topic] = n
        self.last_problem[topic] = reason
        if n == 1 or n % 100 == 0:
            self._log('warning', f'skipped a value of {topic} ({n} so far): {reason}')

    # --- writing ------------------------------------------------------------------------------
    def _flush(self) -> None:
        while True:
            item = self.outbox.pop()
            if item is None:
                return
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
            known = self._packages.get(value['id'], {})
            text = p.post_value(p.DICTIONARY, {**known, **value})
        else:
            if not math.isfinite(value):
                self._unusable(topic, f'not posted: non-finite {value!r}')
                return
            text = p.post_value(p.FLOAT64, value)
        query = urllib.parse.urlencode({name: text})
        status, body = self._request('POST', f'{topic}?{query}')
        self.counts['posts'] += 1
        if status != 200:
            self.counts['rejected'] += 1
            self._log('warning', f'the simulator refused POST {topic} {text}: HTTP {status} '
                                 f'{body[:160]!r}')

    # --- transport ----------------------------------------------------------------------------
    def _probe(self) -> dict[str, Any]:
        status, body = self._request('GET', '/')
        if status != 200:
            raise LinkError(f'GET / answered HTTP {status}')
        try:
            table = json.loads(body)
        except ValueError:
            raise LinkError(f'GET / is not JSON ({body[:60]!r}): not a ros_shim '
                            f'simulator') from None
        return table if isinstance(table, dict) else {}

    def _disconnect(self) -> None:
        if self._conn is not None:
            self._conn.close()
            self._conn = None

    def _request(self, method: str, target: str) -> tuple[int, bytes]:
        """One request on the keep-alive connection; a stale connection is retried once."""
        for attempt in (0, 1):
            if self._conn is None:
                self._conn = http.client.HTTPConnection(self.host, self.port,
                                                        timeout=self.timeout)
            try:
                self._conn.request(method, self.base + target,
                                   headers={'Connection': 'keep-alive'})
                resp = self._conn.getresponse()
                body = resp.read(MAX_REPLY + 1)
                if len(body) > MAX_REPLY or resp.will_close:
                    self._disconnect()
                return resp.status, body[:MAX_REPLY]
            except (http.client.RemoteDisconnected, BrokenPipeError,
                    ConnectionResetError) as exc:
                self._disconnect()
                if attempt:
                    raise LinkError(f'{type(exc).__name__}: {exc}') from None
            except (OSError, http.client.HTTPException) as exc:
                self._disconnect()
                reason = ('timed out' if isinstance(exc, socket.timeout) else
                          f'{type(exc).__name__}: {exc}')
                raise LinkError(reason) from None
        raise LinkError('unreachable')
