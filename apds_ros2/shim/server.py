"""The ros_shim HTTP endpoint: course programs (either ros_shim version) drive the simulator.

``ShimServerNode`` is an ordinary ROS 2 node that also runs a ``ThreadingHTTPServer`` on a
thread of its own. The two sides meet in two thread-safe places only:

* ``Snapshot``: the node's subscription callbacks (executor thread) write the latest value of
  every course topic under a lock; HTTP threads read it under the same lock (and cache each
  topic's encoded reply until the value changes).
* ``Outbox``: HTTP threads queue what a client wrote (a message to publish, a service to call);
  a node timer (``flush_period``, 2 ms) drains it on the executor thread and publishes. No rclpy
  object is touched by an HTTP thread. (A guard condition would wake the executor at once, but
  rclpy's EventsExecutor does not support guard conditions, so a short timer it is.)

Routes: ``GET /`` the topic table; ``GET /<topic>`` the latest value under every alias of its
type; ``POST /<topic>?<type name>=<value>`` publishes; ``/1/<topic>`` is the single vehicle's;
``/ui/`` the web page (``apds_ros2/shim/web/``) with ``/ui/state``, ``/ui/track`` and the
buttons ``POST /ui/add|reset|edf|fifo``. Everything answers JSON, errors included
(``{"error": reason, "status": code}``). docs/course-compatibility.md has the details.

Bad input is refused with its reason in the reply (4xx; 5xx only for the endpoint's own
trouble), before anything reaches the simulator: values the simulator's own rules would refuse
(an unknown house, a location off the track, a velocity or time out of range) included, since a
refusal published as a SimEvent never reaches the HTTP client. One client's share is bounded:
request line, headers and body sizes (414, 431, 413), a read deadline per request (408: a
stalled or trickling connection cannot hold its thread), open connections (503) and a
per-address token bucket (429 with Retry-After).
"""

from __future__ import annotations

import contextlib
import json
import math
import queue
import re
import socket
import threading
import time
import urllib.parse
from collections import deque
from collections.abc import Callable
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path
from typing import Any

from rclpy.node import Node
from std_msgs.msg import Float64, String
from std_srvs.srv import Trigger

from apds_interfaces.msg import (
    DeliveryReport,
    PackageQueue,
    PackageRequest,
    PickupRequest,
    SimEvent,
)
from apds_ros2 import constants as c
from apds_ros2.ecs import world as w
from apds_ros2.node_support import declare
from apds_ros2.qos import qos_for
from apds_ros2.shim import protocol as p
from apds_ros2.track.geometry import Track, default_track, load_track

WEB_DIR = Path(__file__).resolve().parent / 'web'
SERVICE_TIMEOUT_S = 3.0      # how long a button or /algorithm POST waits for the simulator
SERVICE_WAIT_S = 1.0         # a simulator service not discovered yet is waited for this long
                             # (at start-up DDS needs a moment to find it) before the refusal
EVENTS_KEPT = 20
SIM_SILENT_S = 1.0           # no /time for this long: the page says the simulator is silent
LOG_EVERY_S = 5.0            # refused requests: one log line per this long (a flood is quiet)

# Bounds on what one client can make the endpoint read, hold or do. Course requests are a few
# hundred bytes with a handful of headers; every bound is far above that and far below what
# would let one client exhaust memory or threads.
MAX_TARGET = 8192            # bytes of request target (path + query): 414 beyond
MAX_REQUEST_LINE = MAX_TARGET + 64   # bytes read for the request line at most (+ method, version)
MAX_BODY = 65536             # bytes of a request body: 413 beyond
MAX_HEADERS = 100            # header lines: 431 beyond
MAX_HEADER_LINE = 8192       # bytes of one header line: 431 beyond
MAX_HEADER_BYTES = 32768     # bytes of all header lines together: 431 beyond
MAX_CONNECTIONS = 256        # default of `max_connections`: open connections (= threads) at most;
                             # the course opens a connection per poll, ~10 at a time
READ_TIMEOUT_S = 10.0        # default of `read_timeout`: a request's head and body must arrive
                             # within it, and an idle keep-alive connection is closed after it,
                             # so a stalled or trickling client cannot hold a thread for longer
REAP_PERIOD_S = 0.1          # how often connections past their read deadline are looked for
LINGER_S = 1.0               # after an error reply with the request unread: read and drop the
LINGER_BYTES = 1 << 20       # rest this long / this much, so that the client sees the reply
                             # instead of a reset (closing with unread input sends RST)
# Per client address, a token bucket. All course programs on this machine share one address
# (127.0.0.1): the course's load is ~800 req/s in all (8 subscribers at 10 ms), and the
# endpoint's capacity here is 3,400-5,100 req/s (bench/bench_shim_load.py, saturate). The
# default is above both, so neither the course nor the bench is ever limited; it caps what one
# address can take from the others when the endpoint is served beyond loopback or on a faster
# machine.
RATE_LIMIT = 10000.0         # default of `rate_limit`: requests/s per address (0: no limit)
RATE_BURST = 2000.0          # default of `rate_burst`: requests at once per address
MAX_RATE_CLIENTS = 4096      # addresses the limiter remembers at most

_EVENT_NAMES = {SimEvent.KIND_ARRIVED: 'arrived', SimEvent.KIND_PICKED_UP: 'picked_up',
                SimEvent.KIND_DELIVERED: 'delivered', SimEvent.KIND_REFUSED: 'refused',
                SimEvent.KIND_OFF_TRACK: 'off_track', SimEvent.KIND_BACK_ON_TRACK: 'on_track',
                SimEvent.KIND_ALGORITHM: 'algorithm', SimEvent.KIND_RUN_COMPLETE: 'complete'}
_DEFAULTS = {p.FLOAT64: 0.0, p.STRING: '', p.LIST: [], p.DICTIONARY: None}
_STATIC = {'/ui/': ('index.html', 'text/html; charset=utf-8'),
           '/ui/app.js': ('app.js', 'text/javascript; charset=utf-8'),
           '/ui/style.css': ('style.css', 'text/css; charset=utf-8')}
_BUTTONS = {'/ui/add': c.ADD_RANDOM, '/ui/reset': c.RESET, '/ui/edf': c.SET_EDF,
            '/ui/fifo': c.SET_FCFS}
# Topics where every message counts (qos EVENT: reliable, KEEP_LAST 100): a burst larger than
# the reader's history would lose the oldest, each one a request some client got 200 for. At
# most this many of each go out per flush; the rest wait for the next, in order.
_EVENT_TOPICS = frozenset((c.ADD_REQUEST, c.PICKUP, c.DELIVERED))
MAX_EVENTS_PER_FLUSH = 25
# The simulator's bounds on commanded velocities: refused here with the reason in the reply,
# not only as a SimEvent the sender never sees.
_VELOCITY_LIMITS = {c.X_VELOCITY: w.MAX_SPEED_FTPS, c.Y_VELOCITY: w.MAX_SPEED_FTPS,
                    c.ANGULAR_VELOCITY: w.MAX_TURN_RATE_RADPS}


# --- the two meeting points ---------------------------------------------------------------
class Snapshot:
    """The latest value of every course topic, plus what the web page shows. Thread-safe."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._values: dict[str, Any] = {name: _DEFAULTS[t.kind] for name, t in p.TOPICS.items()}
        self._cache: dict[str, bytes] = {}
        self._events: deque[dict[str, Any]] = deque(maxlen=EVENTS_KEPT)
        self.carried: int | None = None
        self._last_time_wall: float | None = None
        self.requests = 0
        self.errors = 0

    def set(self, topic: str, value: Any) -> None:
        with self._lock:
            self._values[topic] = value
            self._cache.pop(topic, None)
            if topic == c.TIME:
                self._last_time_wall = time.monotonic()
            elif topic == c.REQUEST and self.carried is not None and \
                    all(d['id'] != self.carried for d in value):
                self.carried = None

    def get(self, topic: str) -> Any:
        with self._lock:
            return self._values[topic]

    def reply(self, topic: p.Topic) -> bytes:
        """The encoded GET reply of ``topic`` (cached until its value changes)."""
        with self._lock:
            body = self._cache.get(topic.name)
            if body is None:
                body = p.encode(p.reply(topic.kind, self._values[topic.name]))
                self._cache[topic.name] = body
            return body

    def event(self, ev: SimEvent) -> None:
        with self._lock:
            if ev.kind == SimEvent.KIND_PICKED_UP:
                self.carried = int(ev.package_id)
            elif ev.kind == SimEvent.KIND_DELIVERED and self.carried == ev.package_id:
                self.carried = None
            if ev.kind in (SimEvent.KIND_BACK_ON_TRACK,):
                return
            self._events.append({'time': ev.time, 'kind': _EVENT_NAMES.get(ev.kind, '?'),
                                 'id': int(ev.package_id), 'topic': ev.topic,
                                 'text': ev.reason or ev.detail})

    def reset(self) -> None:
        with self._lock:
            self.carried = None

    def count(self, status: int) -> None:
        with self._lock:
            self.requests += 1
            if status >= 400:
                self.errors += 1

    def ui_state(self) -> dict[str, Any]:
        with self._lock:
            v = self._values
            silent = (None if self._last_time_wall is None
                      else time.monotonic() - self._last_time_wall)
            return {
                'time': v[c.TIME], 'x': v[c.X_POSITION], 'y': v[c.Y_POSITION],
                'theta': v[c.ANGLE_POSITION], 'e': v[c.DISPLACEMENT],
                'vx': v[c.X_VELOCITY], 'vy': v[c.Y_VELOCITY], 'omega': v[c.ANGULAR_VELOCITY],
                'queue': list(v[c.REQUEST]), 'carried': self.carried,
                'algorithm': v[c.ALGORITHM], 'events': list(self._events),
                'sim': {'heard': silent is not None,
                        'alive': silent is not None and silent < SIM_SILENT_S,
                        'silent_for': silent},
                'http': {'requests': self.requests, 'errors': self.errors},
            }


class Action:
    """Something an HTTP thread asked the node to do; ``wait()`` for a service's answer."""

    def __init__(self, kind: str, target: str, payload: Any = None) -> None:
        self.kind = kind              # 'publish' or 'call'
        self.target = target          # topic or service name
        self.payload = payload
        self.result: tuple[bool, str] | None = None
        self.created = time.monotonic()
        self._done = threading.Event()

    def finish(self, ok: bool, message: str) -> None:
        self.result = (ok, message)
        self._done.set()

    def wait(self, timeout: float) -> tuple[bool, str] | None:
        return self.result if self._done.wait(timeout) else None


class Outbox:
    """Actions queued by HTTP threads, drained by the node's timer. Thread-safe."""

    def __init__(self, limit: int = 10000) -> None:
        self._q: deque[Action] = deque()
        self._lock = threading.Lock()
        self._limit = limit
        self.dropped = 0

    def put(self, action: Action) -> bool:
        with self._lock:
            if len(self._q) >= self._limit:
                self.dropped += 1
                return False
            self._q.append(action)
            return True

    def drain(self) -> list[Action]:
        with self._lock:
            if not self._q:
                return []
            out = list(self._q)
            self._q.clear()
            return out


# --- the web page's track -------------------------------------------------------------------
def track_json(track: Track, spacing_ft: float = 3.0) -> dict[str, Any]:
    """The track for the page: centreline, both edges, places, bounds (feet, screen frame)."""
    n = max(16, int(track.length / spacing_ft))
    centre, left, right = [], [], []
    hw = track.half_width
    for i in range(n):
        s = track.length * i / n
        x, y = track.point_at(s)
        tx, ty = track.tangent_at(s)
        nx, ny = ty, -tx            # left of +s in the y-down frame
        centre.append([round(x, 2), round(y, 2)])
        left.append([round(x + hw * nx, 2), round(y + hw * ny, 2)])
        right.append([round(x - hw * nx, 2), round(y - hw * ny, 2)])
    xs = [q[0] for q in left + right]
    ys = [q[1] for q in left + right]

    def place(pl: Any) -> dict[str, float]:
        return {'x': pl.x, 'y': pl.y, 'stop_x': pl.stop_x, 'stop_y': pl.stop_y}

    return {'name': track.name, 'width': track.width, 'length': track.length,
            'centre': centre, 'left': left, 'right': right,
            'pickup': place(track.pickup),
            'houses': {str(k): place(v) for k, v in track.houses.items()},
            'bounds': [min(xs), min(ys), max(xs), max(ys)]}


# --- HTTP ----------------------------------------------------------------------------------
_CONTENT_LENGTH = re.compile(r'^[0-9]{1,18}$')   # int() would take '+5', '1_0' and '٥'


class _Headers(dict):
    """Request headers, names lower-cased; ``get`` takes any case."""

    def get(self, name: str, default: Any = None) -> Any:
        return super().get(name.lower(), default)


class _Incomplete(Exception):  # noqa: N818 (not an error: the client went away)
    """The connection ended, or was cut, before the whole request arrived: nothing of it is
    applied (a request cut short must not publish what its first half said)."""


def raw_reply(status: int, reason: str, extra: str = '') -> bytes:
    """A whole JSON error reply, for places with no handler (the accept loop, the reaper)."""
    body = p.encode({'error': reason, 'status': status})
    phrase = BaseHTTPRequestHandler.responses.get(status, ('Error',))[0]
    return (f'HTTP/1.1 {status} {phrase}\r\nContent-Type: application/json\r\n'
            f'Connection: close\r\n{extra}Content-Length: {len(body)}\r\n\r\n').encode() + body


class RateLimiter:
    """A token bucket per client address: ``rate`` requests/s sustained, ``burst`` at once.

    Thread-safe. At most ``max_clients`` addresses are remembered: beyond that the ones whose
    bucket has refilled (owed nothing) are forgotten first.
    """

    def __init__(self, rate: float, burst: float, max_clients: int = MAX_RATE_CLIENTS) -> None:
        self.rate = max(0.0, float(rate))
        self.burst = max(1.0, float(burst))
        self._max = max(1, int(max_clients))
        self._buckets: dict[str, list[float]] = {}    # address -> [tokens, when]
        self._lock = threading.Lock()
        self.limited = 0

    def take(self, address: str, now: float | None = None) -> float:
        """0.0 if a request from ``address`` may go ahead now (it takes a token), else the
        seconds until it may."""
        if self.rate <= 0.0:
            return 0.0
        now = time.monotonic() if now is None else now
        with self._lock:
            bucket = self._buckets.get(address)
            if bucket is None:
                if len(self._buckets) >= self._max:
                    self._forget(now)
                bucket = self._buckets[address] = [self.burst, now]
            tokens = min(self.burst, bucket[0] + (now - bucket[1]) * self.rate)
            bucket[1] = now
            if tokens >= 1.0:
                bucket[0] = tokens - 1.0
                return 0.0
            bucket[0] = tokens
            self.limited += 1
            return (1.0 - tokens) / self.rate

    def _forget(self, now: float) -> None:
        full = [a for a, (tokens, when) in self._buckets.items()
                if tokens + (now - when) * self.rate >= self.burst]
        for a in full or list(self._buckets)[:max(1, self._max // 4)]:
            del self._buckets[a]


class ShimHttpServer(ThreadingHTTPServer):
    """A threaded HTTP server: a pool of connection threads (grown on demand, up to
    ``max_connections``; beyond that a connection is answered 503), a read deadline on every
    request, a per-address rate limit, and a clean, prompt stop.

    A thread per connection, as ThreadingHTTPServer does, costs ~0.1 ms to start, a large part
    of a request: course programs open a new connection for every poll. Pool threads stay.
    The socket timeout bounds each read, not their sum (a client sending a byte every few
    seconds would pass it forever), so the accept loop also cuts connections whose request has
    taken longer than ``read_timeout`` to arrive (``service_actions``).
    """

    daemon_threads = True
    block_on_close = False
    allow_reuse_address = True
    request_queue_size = 128

    def __init__(self, address: tuple[str, int], node: ShimServerNode, max_connections: int,
                 *, read_timeout: float = READ_TIMEOUT_S,
                 limiter: RateLimiter | None = None) -> None:
        self.node = node
        self._max = max(1, int(max_connections))
        self.read_timeout = float(read_timeout)
        self.limiter = limiter if limiter is not None else RateLimiter(0.0, 1.0)
        self._open: set[socket.socket] = set()
        self._reading: dict[socket.socket, tuple[float, bool]] = {}  # -> (since, idle)
        self._next_reap = 0.0
        self._lock = threading.Lock()
        self._jobs: queue.SimpleQueue[tuple[Any, Any] | None] = queue.SimpleQueue()
        self._workers = 0
        self._idle = 0
        self.refused = 0
        self.timed_out = 0
        self.closing = False
        super().__init__(address, ShimHandler)

    def process_request(self, request: Any, client_address: Any) -> None:
        with self._lock:
            full = len(self._open) >= self._max
            if not full:
                self._open.add(request)
                if self._idle == 0 and self._workers < self._max:
                    self._workers += 1
                    threading.Thread(target=self._work, name='ros_shim_http_conn',
                                     daemon=True).start()
                else:
                    self._idle -= 1
        if full:
            self.refused += 1
            with contextlib.suppress(OSError):
                request.sendall(raw_reply(503, f'too many open connections (at most '
                                               f'{self._max}); try again', 'Retry-After: 1\r\n'))
            self.shutdown_request(request)
            return
        with contextlib.suppress(OSError):
            request.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self._jobs.put((request, client_address))

    def _work(self) -> None:
        while True:
            job = self._jobs.get()
            if job is None:
                return
            request, client_address = job
            try:
                self.finish_request(request, client_address)
            except Exception:
                self.handle_error(request, client_address)
            finally:
                self.shutdown_request(request)
                with self._lock:
                    self._open.discard(request)
                    self._reading.pop(request, None)
                    self._idle += 1

    # --- read deadlines -------------------------------------------------------------------
    def reading(self, conn: socket.socket, idle: bool) -> None:
        """``conn`` waits for a request (``idle``) or for the rest of one, from now."""
        with self._lock:
            self._reading[conn] = (time.monotonic(), idle)

    def done_reading(self, conn: socket.socket) -> bool:
        """The request is in; False if its deadline had passed and the connection was cut."""
        with self._lock:
            return self._reading.pop(conn, None) is not None

    def service_actions(self) -> None:
        """Cut connections past their read deadline (serve_forever calls this every turn)."""
        now = time.monotonic()
        if now < self._next_reap:
            return
        self._next_reap = now + REAP_PERIOD_S
        with self._lock:
            late = [(s, idle) for s, (since, idle) in self._reading.items()
                    if now - since > self.read_timeout]
            for s, _ in late:
                del self._reading[s]
        for s, idle in late:
            self.timed_out += 1
            if not idle:        # a request had begun: say why it is dropped (never blocks)
                with contextlib.suppress(OSError):
                    s.send(raw_reply(408, f'the request did not arrive within '
                                          f'{self.read_timeout:g} s'), socket.MSG_DONTWAIT)
            with contextlib.suppress(OSError):
                s.shutdown(socket.SHUT_RDWR)    # the serving thread's read returns at once

    def close_connections(self) -> None:
        """Cut every open (keep-alive) connection and end the pool threads."""
        self.closing = True
        with self._lock:
            socks = list(self._open)
            workers = self._workers
        for s in socks:
            with contextlib.suppress(OSError):
                s.shutdown(socket.SHUT_RDWR)
        for _ in range(workers):
            self._jobs.put(None)

    def handle_error(self, request: Any, client_address: Any) -> None:
        if self.closing:
            return                  # connections cut by close_connections(): expected
        self.node.http_error(f'unexpected error serving {client_address}')


class ShimHandler(BaseHTTPRequestHandler):
    """One connection: the course's protocol on /, the web page on /ui/."""

    server: ShimHttpServer
    protocol_version = 'HTTP/1.1'      # keep-alive for clients that reuse connections
    server_version = 'apds-ros-shim/1'
    sys_version = ''

    def setup(self) -> None:
        self.timeout = self.server.read_timeout    # each read and write; the reaper, their sum
        super().setup()
        self._unread = False          # part of the request may still be in the socket
        self._body = b''

    def handle(self) -> None:
        self.close_connection = True
        self.handle_one_request()
        while not self.close_connection:
            self.handle_one_request()
        if self._unread:
            self._linger()

    def handle_one_request(self) -> None:
        """One request: read within the deadline, rate-limit, dispatch; never raises for what
        a client sends or does (a reset, a stall, a half request)."""
        srv, conn = self.server, self.connection
        self._unread, self._body, self.command = False, b'', None
        self.request_version = 'HTTP/1.1'          # so that errors get a status line
        started = False
        srv.reading(conn, idle=True)
        try:
            line = self.rfile.readline(MAX_REQUEST_LINE + 1)
            if not line:
                self.close_connection = True
                return
            started = self._unread = True
            srv.reading(conn, idle=False)
            self.raw_requestline = line
            self.path = self.requestline = ''
            wait = srv.limiter.take(self.client_address[0])   # every request counts, bad too
            if wait > 0.0:
                self._too_many(wait)
                return
            if len(line) > MAX_REQUEST_LINE:
                self.send_error(414, f'request line longer than {MAX_REQUEST_LINE} bytes '
                                     f'(request target: at most {MAX_TARGET})')
                return
            if not line.endswith(b'\n'):
                raise _Incomplete
            if not self.parse_request():
                return
            self._guarded(_METHODS.get(self.command, ShimHandler._not_allowed))
        except _Incomplete:
            self.close_connection = True
        except TimeoutError:
            self.close_connection = True
            if started:
                self.send_error(408, f'the request did not arrive within {srv.read_timeout:g} s')
        except OSError:             # reset by the client, or cut by the reaper
            self.close_connection = True
        finally:
            srv.done_reading(conn)

    def _too_many(self, wait: float) -> None:
        limiter = self.server.limiter
        self.close_connection = True
        self._send(429, {'error': f'too many requests from {self.client_address[0]} (at most '
                                  f'{limiter.rate:g}/s, {limiter.burst:g} at once); retry after '
                                  f'{wait:.3f} s', 'status': 429, 'retry_after': wait},
                   extra={'Retry-After': str(max(1, math.ceil(wait)))})

    def parse_request(self) -> bool:
        """Request line and headers, parsed by hand: http.server's email-based header parser
        costs ~70 us a request, a large share of one at 800 requests/s."""
        self.command = None
        self.request_version = 'HTTP/1.1'          # so that errors get a status line
        self.close_connection = True
        line = str(self.raw_requestline, 'iso-8859-1').rstrip('\r\n')
        self.requestline = line
        self.path = ''
        words = line.split()
        if len(words) != 3:
            self.send_error(400, f'bad request line {p.show(line)}: METHOD /path HTTP/1.1')
            return False
        command, path, version = words
        self.command = command                      # a HEAD's error reply has no body
        if version not in ('HTTP/1.0', 'HTTP/1.1'):
            # 400, not 505: a version nobody speaks is the client's mistake, and no reply of
            # this endpoint to bad input is a 5xx.
            self.send_error(400, f'{p.show(version)} is not HTTP/1.0 or HTTP/1.1')
            return False
        self.command, self.path, self.request_version = command, path, version
        headers = _Headers()
        total = 0
        for _ in range(MAX_HEADERS + 1):
            raw = self.rfile.readline(MAX_HEADER_LINE + 1)
            total += len(raw)
            if len(raw) > MAX_HEADER_LINE:
                self.send_error(431, f'a header line is longer than {MAX_HEADER_LINE} bytes')
                return False
            if total > MAX_HEADER_BYTES:
                self.send_error(431, f'the headers are longer than {MAX_HEADER_BYTES} bytes')
                return False
            if raw in (b'\r\n', b'\n'):
                break
            if not raw.endswith(b'\n'):
                raise _Incomplete                   # the connection ended inside the headers
            name, sep, value = raw.decode('iso-8859-1').partition(':')
            name, value = name.strip().lower(), value.strip()
            if not sep or not name:
                self.send_error(400, f'malformed header line {p.show(raw[:60])}')
                return False
            if name == 'content-length' and headers.get(name, value) != value:
                self.send_error(400, 'two different Content-Length headers')
                return False
            headers[name] = value
        else:
            self.send_error(431, f'more than {MAX_HEADERS} header lines')
            return False
        self.headers = headers  # type: ignore[assignment]
        conn = headers.get('connection', '').lower()
        self.close_connection = conn == 'close' if version == 'HTTP/1.1' else \
            conn != 'keep-alive'
        return True

    def _read_body(self) -> None:
        """Read the whole body (any method may have one), within the bounds, or refuse."""
        h = self.headers
        if 'transfer-encoding' in h:
            raise p.ProtocolError(411, 'Transfer-Encoding bodies (chunked) are not accepted: '
                                       'send Content-Length')
        text = h.get('content-length')
        if text is None or text == '0':
            length = 0
        elif not _CONTENT_LENGTH.match(text):
            raise p.ProtocolError(400, f'Content-Length {p.show(text)} is not a number of bytes')
        else:
            length = int(text)
        if length > MAX_BODY:
            raise p.ProtocolError(413, f'body of {length} bytes; at most {MAX_BODY}')
        if length and h.get('expect', '').lower() == '100-continue':
            self.wfile.write(b'HTTP/1.1 100 Continue\r\n\r\n')
        body = self.rfile.read(length) if length else b''
        if len(body) < length or not self.server.done_reading(self.connection):
            raise _Incomplete
        self._unread = False
        self._body = body

    def _linger(self) -> None:
        """After an error reply with the request partly unread: stop writing, read and drop
        what the client still sends (bounded in time and bytes), so it gets the reply."""
        conn = self.connection
        with contextlib.suppress(OSError):
            conn.shutdown(socket.SHUT_WR)
            end, left = time.monotonic() + LINGER_S, LINGER_BYTES
            while left > 0 and (remaining := end - time.monotonic()) > 0:
                conn.settimeout(remaining)
                chunk = conn.recv(min(65536, left))
                if not chunk:
                    break
                left -= len(chunk)

    # http.server's own error path, in JSON too.
    def send_error(self, code: int, message: str | None = None,
                   explain: str | None = None) -> None:
        reason = message or self.responses.get(code, ('error',))[0]
        self.close_connection = True
        self._send(code, {'error': reason, 'status': code})

    def log_message(self, format: str, *args: Any) -> None:
        pass                      # a line per request is far too many at 800 requests/s

    def _send(self, status: int, obj: Any = None, *, body: bytes | None = None,
              content_type: str = 'application/json', extra: dict[str, str] | None = None
              ) -> None:
        if body is None:
            body = p.encode(obj)
        try:
            self.send_response(status)
            self.send_header('Content-Type', content_type)
            self.send_header('Content-Length', str(len(body)))
            self.send_header('Cache-Control', 'no-store')
            for k, v in (extra or {}).items():
                self.send_header(k, v)
            if self.close_connection:
                self.send_header('Connection', 'close')
            # Headers and body in one write: two small writes meet Nagle's algorithm and the
            # client's delayed ACK, and every reply would wait ~40 ms.
            payload = b'\r\n' + (body if self.command != 'HEAD' else b'')
            self._headers_buffer.append(payload)
            self.flush_headers()
        except OSError:
            self.close_connection = True
        self.server.node.snapshot.count(status)

    def _fail(self, exc: p.ProtocolError) -> None:
        if self._unread:
            self.close_connection = True        # the rest of the request is not read
        self.server.node.http_refused(self.command or '-', self.path, exc)
        self._send(exc.status, {'error': exc.reason, 'status': exc.status})

    def _route(self) -> tuple[str, str]:
        """(path, unquoted; query) of the request target. A target starting with '/' is a
        path (urlsplit would take '//request/time' for host 'request' and path '/time')."""
        target = self.path
        if len(target) > MAX_TARGET:
            raise p.ProtocolError(414, f'request target longer than {MAX_TARGET} bytes')
        if target.startswith('/'):
            path, _, query = target.partition('#')[0].partition('?')
        elif target.lower().startswith(('http://', 'https://')):    # absolute form
            try:
                split = urllib.parse.urlsplit(target)
            except ValueError as exc:               # 'http://[', a netloc that NFKC-normalises
                raise p.ProtocolError(400, f'malformed request target: {exc}') from None
            path, query = split.path or '/', split.query
        else:
            raise p.ProtocolError(400, f'request target {p.show(target)} is not a path (/...)')
        return urllib.parse.unquote(path), query

    def _guarded(self, method: Callable[[ShimHandler], None]) -> None:
        try:
            self._read_body()
            method(self)
        except p.ProtocolError as exc:
            self._fail(exc)
        except (_Incomplete, OSError):
            raise
        except Exception as exc:   # never let one request take the server down
            self.server.node.http_error(f'{self.command} {self.path[:200]}: '
                                        f'{type(exc).__name__}: {exc}')
            self.close_connection = True
            self._send(500, {'error': f'internal error: {type(exc).__name__}', 'status': 500})

    def _not_allowed(self) -> None:
        self._send(405, {'error': f'{p.show(self.command)} is not part of the protocol: GET /, '
                                  f'GET /<topic>, POST /<topic>?<type name>=<value>',
                         'status': 405}, extra={'Allow': 'GET, HEAD, POST'})

    # --- GET ---------------------------------------------------------------------------------
    def _get(self) -> None:
        path, _ = self._route()
        node = self.server.node
        if path == '/':
            self._send(200, body=node.table_body)
        elif path == '/ui':
            self._send(301, {'location': '/ui/'}, extra={'Location': '/ui/'})
        elif path.startswith('/ui/'):
            self._get_ui(path)
        elif path == '/favicon.ico':
            self._send(204, body=b'')
        else:
            topic = p.resolve_topic(path)
            self._send(200, body=node.snapshot.reply(topic))

    def _get_ui(self, path: str) -> None:
        node = self.server.node
        if path == '/ui/state':
            self._send(200, node.snapshot.ui_state())
        elif path == '/ui/track':
            self._send(200, body=node.track_body)
        elif path in _STATIC:
            body, ctype = node.static(path)
            self._send(200, body=body, content_type=ctype)
        else:
            raise p.ProtocolError(404, f'no page {p.show(path)} (the page is /ui/)')

    # --- POST --------------------------------------------------------------------------------
    def _post(self) -> None:
        path, query = self._route()
        if not query and self._body:
            try:
                query = self._body.decode('utf-8')
            except UnicodeDecodeError:
                raise p.ProtocolError(400, 'the body is not UTF-8 form data '
                                           '(<type name>=<value>)') from None
        node = self.server.node
        if path == '/':
            raise p.ProtocolError(405, 'POST /<topic>?<type name>=<value>; GET / lists topics')
        if path in _BUTTONS:
            ok, message = node.call(_BUTTONS[path])
            self._send(200 if ok else 409, {'ok': ok, 'message': message})
            return
        if path.startswith('/ui'):
            raise p.ProtocolError(404, f'no button {p.show(path)} '
                                       f'(buttons: {", ".join(_BUTTONS)})')
        topic = p.resolve_topic(path)
        try:
            pairs = urllib.parse.parse_qsl(query, keep_blank_values=True, max_num_fields=64,
                                           errors='strict')
        except (ValueError, UnicodeDecodeError) as exc:
            raise p.ProtocolError(400, f'malformed query string: {exc}') from None
        if not topic.writable:
            # Answered 200 and not applied (course programs may publish positions), but a
            # value that would be refused on a writable topic is refused here too.
            name = p.parse_query(pairs, topic)[0] if topic.kind == p.FLOAT64 else (
                pairs[0][0] if pairs else p.TABLE_NAME[topic.kind])
            node.ignored_write(topic.name)
            self._send(200, {name: node.snapshot.get(topic.name), 'topic': topic.name,
                             'ignored': f'{topic.name} is published by the simulator; '
                                        f'the value was not applied'})
            return
        name, value = p.parse_query(pairs, topic)
        echoed = node.write(topic, value)
        self._send(200, {name: echoed, 'topic': topic.name})


_METHODS: dict[str, Callable[[ShimHandler], None]] = {
    'GET': ShimHandler._get, 'HEAD': ShimHandler._get, 'POST': ShimHandler._post}


# --- the node ------------------------------------------------------------------------------
class ShimServerNode(Node):
    """The simulator's ros_shim HTTP endpoint and web page, as a ROS 2 node."""

    def __init__(self, *, host: str | None = None, port: int | None = None,
                 track: Track | None = None, **kwargs: Any) -> None:
        super().__init__(c.SHIM_NODE, **kwargs)
        self.host = host if host is not None else declare(
            self, 'host', c.SHIM_HOST, 'Address to bind (127.0.0.1: this machine only).')
        port_param = declare(self, 'port', c.SHIM_PORT,
                             'TCP port (the course programs expect 3000; 0 = any free port).')
        self.requested_port = int(port if port is not None else port_param)
        self.flush_period = declare(self, 'flush_period', 0.002,
                                    'Seconds between drains of the HTTP write queue.', low=1e-4)
        max_conn = declare(self, 'max_connections', MAX_CONNECTIONS,
                           'Open HTTP connections (= serving threads) at most; more are '
                           'answered 503.')
        self.read_timeout = declare(
            self, 'read_timeout', READ_TIMEOUT_S,
            "Seconds a request's head and body may take to arrive (then 408 and closed); an "
            'idle keep-alive connection is closed after as long.', low=0.01)
        rate = declare(self, 'rate_limit', RATE_LIMIT,
                       'Requests/s per client address (a token bucket; beyond: 429 with '
                       'Retry-After); 0 = no limit.', low=0.0)
        burst = declare(self, 'rate_burst', RATE_BURST,
                        'Requests per client address at once (the bucket size).', low=1.0)
        self.limiter = RateLimiter(rate, burst)
        track_file = declare(self, 'track_file', '', "Track YAML for the page; '' = the course.")
        self.track = track or (load_track(track_file) if track_file else default_track())
        self.snapshot = Snapshot()
        self.outbox = Outbox()
        self.table_body = p.encode(p.topic_table())
        self.track_body = p.encode(track_json(self.track))
        self._static: dict[str, tuple[bytes, str]] = {}
        self._warned: set[str] = set()
        self.writes = 0
        self._waiting: list[Action] = []     # service calls waiting for the service to appear
        self._held: list[Action] = []        # event publishes beyond one flush's share
        self._log_lock = threading.Lock()
        self._log_next: dict[str, float] = {}
        self._log_skipped: dict[str, int] = {}
        self._rules = w.World(self.track)      # never stepped: only its add rule is asked
        try:   # bind first: a port in use must not leave a half-built node behind
            self._http: ShimHttpServer | None = self._bind(self.requested_port, int(max_conn))
        except OSError:
            super().destroy_node()
            raise

        for topic in (c.TIME, c.X_POSITION, c.Y_POSITION, c.ANGLE_POSITION, c.ANGLE_POSITION_SPEC,
                      c.DISPLACEMENT, c.X_VELOCITY, c.Y_VELOCITY, c.ANGULAR_VELOCITY):
            self.create_subscription(Float64, topic,
                                     lambda m, t=topic: self.snapshot.set(t, float(m.data)),
                                     qos_for(topic))
        self.create_subscription(PackageQueue, c.REQUEST, self._on_queue, qos_for(c.REQUEST))
        self.create_subscription(String, c.ALGORITHM,
                                 lambda m: self.snapshot.set(c.ALGORITHM, m.data),
                                 qos_for(c.ALGORITHM))
        self.create_subscription(SimEvent, c.EVENTS, self.snapshot.event, qos_for(c.EVENTS))
        self.create_subscription(PickupRequest, c.PICKUP, lambda m: self.snapshot.set(
            c.PICKUP, {'id': int(m.id), 'time': m.time}), qos_for(c.PICKUP))
        self.create_subscription(DeliveryReport, c.DELIVERED, lambda m: self.snapshot.set(
            c.DELIVERED, {'id': int(m.id), 'time': m.time}), qos_for(c.DELIVERED))

        self._pubs = {t: self.create_publisher(Float64, t, qos_for(t))
                      for t in (c.X_VELOCITY, c.Y_VELOCITY, c.ANGULAR_VELOCITY)}
        self._pubs[c.PICKUP] = self.create_publisher(PickupRequest, c.PICKUP, qos_for(c.PICKUP))
        self._pubs[c.DELIVERED] = self.create_publisher(DeliveryReport, c.DELIVERED,
                                                        qos_for(c.DELIVERED))
        self._pubs[c.ADD_REQUEST] = self.create_publisher(PackageRequest, c.ADD_REQUEST,
                                                          qos_for(c.ADD_REQUEST))
        self._sim_services = {name: self.create_client(Trigger, name)
                              for name in (c.ADD_RANDOM, c.RESET, c.SET_EDF, c.SET_FCFS)}
        self.create_timer(self.flush_period, self._flush)

        self._max_connections = int(max_conn)
        self.port = int(self._http.server_address[1])
        self._thread = self._serve(self._http)
        self.get_logger().info(f'ros_shim endpoint on {self.url} (web page {self.url}ui/)')

    @property
    def url(self) -> str:
        host = f'[{self.host}]' if ':' in self.host else self.host
        return f'http://{host}:{self.port}/'

    def _bind(self, port: int, max_connections: int) -> ShimHttpServer:
        return ShimHttpServer((self.host, port), self, max_connections,
                              read_timeout=self.read_timeout, limiter=self.limiter)

    @staticmethod
    def _serve(http: ShimHttpServer) -> threading.Thread:
        thread = threading.Thread(target=http.serve_forever, kwargs={'poll_interval': 0.1},
                                  name='ros_shim_http', daemon=True)
        thread.start()
        return thread

    def reopen(self) -> None:
        """Serve HTTP again, on the same port, after ``close()`` (a simulator coming back)."""
        if self._http is not None:
            return
        self._http = self._bind(self.port, self._max_connections)
        self._thread = self._serve(self._http)
        self.get_logger().info(f'ros_shim endpoint on {self.url} again')

    def close(self) -> None:
        """Stop serving HTTP (idempotent); the node itself stays until destroy_node()."""
        if self._http is None:
            return
        http, self._http = self._http, None
        http.shutdown()
        http.close_connections()
        http.server_close()
        self._thread.join(timeout=5)

    def destroy_node(self) -> None:
        self.close()
        super().destroy_node()

    def stats(self) -> dict[str, int]:
        """The endpoint's counters (since start; the connection ones since the last reopen)."""
        http = self._http
        return {'requests': self.snapshot.requests, 'errors': self.snapshot.errors,
                'writes': self.writes, 'rate_limited': self.limiter.limited,
                'refused_connections': http.refused if http else 0,
                'timed_out': http.timed_out if http else 0,
                'write_queue_dropped': self.outbox.dropped}

    # --- for HTTP threads (thread-safe: they only queue and read the snapshot) -------------
    def static(self, path: str) -> tuple[bytes, str]:
        cached = self._static.get(path)
        if cached is None:
            name, ctype = _STATIC[path]
            try:
                cached = ((WEB_DIR / name).read_bytes(), ctype)
            except OSError as exc:
                raise p.ProtocolError(404, f'the web page file {name} is missing: {exc}') from None
            self._static[path] = cached
        return cached

    def write(self, topic: p.Topic, value: Any) -> Any:
        """Queue a client's write to ``topic``; the value as applied (echoed in the reply).
        Raises ProtocolError with the reason for what the simulator would refuse."""
        if topic.name == c.ALGORITHM:
            name = p.algorithm_name(value)
            ok, message = self.call(c.SET_EDF if name == c.EDF else c.SET_FCFS)
            if not ok:
                raise p.ProtocolError(503, message)
            return name
        now = self.snapshot.get(c.TIME)
        if topic.kind == p.FLOAT64:
            x = float(value)
            limit = _VELOCITY_LIMITS.get(topic.name)
            if limit is not None and abs(x) > limit:
                raise p.ProtocolError(400, f'{topic.name} must be within +-{limit:g}, got {x:g}')
            msg: Any = Float64(data=x)
            self.snapshot.set(topic.name, x)
        elif topic.name == c.PICKUP:
            msg = PickupRequest(id=p.report_id(value, topic.name),
                                time=p.report_time(value, now))
        elif topic.name == c.DELIVERED:
            msg = DeliveryReport(id=p.report_id(value, topic.name),
                                 time=p.report_time(value, now))
        elif topic.name == c.ADD_REQUEST:
            msg = self._package(value)
        else:
            raise p.ProtocolError(405, f'{topic.name} cannot be published to')
        if not self.outbox.put(Action('publish', topic.name, msg)):
            raise p.ProtocolError(503, 'the write queue is full; try again')
        return value

    def _package(self, value: dict[str, Any]) -> PackageRequest:
        """/addRequest's dictionary as a PackageRequest, checked by the simulator's own add
        rule first: an unknown house, a location off the track, a time out of range is
        refused in the reply itself, not only as a SimEvent the sender never sees. (Through
        the topic, not /ecs/submit_request: the package's source stays 'topic', the course's
        path.)"""
        f = p.add_request_fields(value)
        problem, _, _ = self._rules.request_problem(
            f['house_number'], f['delivery_time'], f['deadline'], f['location_x'],
            f['location_y'])
        if problem is not None:
            raise p.ProtocolError(400, f'the simulator would refuse the package: {problem}')
        if len(self.snapshot.get(c.REQUEST)) >= w.MAX_QUEUE:
            raise p.ProtocolError(503, f'the queue is full ({w.MAX_QUEUE} packages waiting); '
                                       f'try again after some are delivered')
        return PackageRequest(id=PackageRequest.ID_UNASSIGNED, arrival_time=math.nan, **f)

    def call(self, service: str) -> tuple[bool, str]:
        """Call a simulator Trigger service for an HTTP thread; (success, message)."""
        action = Action('call', service)
        if not self.outbox.put(action):
            return False, 'the write queue is full; try again'
        result = action.wait(SERVICE_TIMEOUT_S)
        if result is None:
            return False, f'the simulator did not answer {service} within {SERVICE_TIMEOUT_S} s'
        return result

    def ignored_write(self, topic: str) -> None:
        if topic not in self._warned:
            self._warned.add(topic)
            self.get_logger().warning(f'a client published to {topic}, which the simulator '
                                      f'publishes: ignored (answered 200, "ignored")')

    def http_refused(self, method: str, path: str, exc: p.ProtocolError) -> None:
        self._log_now_and_then('info', lambda: f'HTTP {exc.status} for {method[:20]} '
                                               f'{p.show(path)}: {exc.reason}')

    def http_error(self, text: str) -> None:
        self._log_now_and_then('error', lambda: f'HTTP: {text}')

    def _log_now_and_then(self, level: str, text: Callable[[], str]) -> None:
        """Log one line per LOG_EVERY_S per level, with the count of those left out. Not
        rclpy's throttle_duration_sec: it costs ~1.7 ms a call even when it prints nothing
        (it inspects the caller's frame), which a flood of bad requests pays on every one."""
        now = time.monotonic()
        with self._log_lock:
            if now < self._log_next.get(level, 0.0):
                self._log_skipped[level] = self._log_skipped.get(level, 0) + 1
                return
            self._log_next[level] = now + LOG_EVERY_S
            skipped = self._log_skipped.pop(level, 0)
        more = f' (and {skipped} more in the last {LOG_EVERY_S:g} s)' if skipped else ''
        getattr(self.get_logger(), level)(text() + more)

    # --- executor thread ----------------------------------------------------------------------
    def _on_queue(self, msg: PackageQueue) -> None:
        self.snapshot.set(c.REQUEST, [
            p.course_package(q.id, q.house_number, q.location_x, q.location_y,
                             q.delivery_time, q.deadline) for q in msg.packages])

    def _flush(self) -> None:
        waiting, self._waiting = self._waiting, []
        held, self._held = self._held, []
        sent: dict[str, int] = {}
        for action in held + waiting + self.outbox.drain():
            if action.kind != 'publish':
                self._call_async(action)
            elif action.target in _EVENT_TOPICS and sent.get(action.target, 0) >= \
                    MAX_EVENTS_PER_FLUSH:
                self._held.append(action)           # next flush, in order
            else:
                sent[action.target] = sent.get(action.target, 0) + 1
                self._pubs[action.target].publish(action.payload)
                self.writes += 1

    def _call_async(self, action: Action) -> None:
        client = self._sim_services[action.target]
        if not client.service_is_ready():
            if time.monotonic() - action.created < SERVICE_WAIT_S:
                self._waiting.append(action)        # DDS may not have found it yet
                return
            action.finish(False, f'the simulator\'s {action.target} service is not available '
                                 f'(is the simulator running?)')
            return
        future = client.call_async(Trigger.Request())

        def done(f: Any) -> None:
            try:
                r = f.result()
            except Exception as exc:   # the call failed on the ROS side: tell the client why
                action.finish(False, f'{action.target}: {type(exc).__name__}: {exc}')
                return
            if action.target == c.RESET and r.success:
                self.snapshot.reset()
            action.finish(bool(r.success), r.message)
        future.add_done_callback(done)


def table_json() -> str:
    """The topic table as text (for docs and the CLI)."""
    return json.dumps(p.topic_table(), indent=1)
