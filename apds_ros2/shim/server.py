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
"""

from __future__ import annotations

import contextlib
import json
import math
import queue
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
from apds_ros2.node_support import declare
from apds_ros2.qos import qos_for
from apds_ros2.shim import protocol as p
from apds_ros2.track.geometry import Track, default_track, load_track

WEB_DIR = Path(__file__).resolve().parent / 'web'
MAX_TARGET = 8192            # bytes of request target (path + query)
MAX_BODY = 65536             # bytes of a POST body
SERVICE_TIMEOUT_S = 3.0      # how long a button or /algorithm POST waits for the simulator
EVENTS_KEPT = 20
SIM_SILENT_S = 1.0           # no /time for this long: the page says the simulator is silent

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
MAX_HEADERS = 100
MAX_HEADER_LINE = 8192


class _Headers(dict):
    """Request headers, names lower-cased; ``get`` takes any case."""

    def get(self, name: str, default: Any = None) -> Any:
        return super().get(name.lower(), default)


class ShimHttpServer(ThreadingHTTPServer):
    """A threaded HTTP server: a pool of connection threads (grown on demand, up to
    ``max_connections``; beyond that a connection is answered 503), and a clean, prompt stop.

    A thread per connection, as ThreadingHTTPServer does, costs ~0.1 ms to start, a large part
    of a request: course programs open a new connection for every poll. Pool threads stay.
    """

    daemon_threads = True
    block_on_close = False
    allow_reuse_address = True
    request_queue_size = 128

    def __init__(self, address: tuple[str, int], node: ShimServerNode,
                 max_connections: int) -> None:
        self.node = node
        self._max = max(1, int(max_connections))
        self._open: set[socket.socket] = set()
        self._lock = threading.Lock()
        self._jobs: queue.SimpleQueue[tuple[Any, Any] | None] = queue.SimpleQueue()
        self._workers = 0
        self._idle = 0
        self.refused = 0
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
                body = p.encode({'error': 'too many open connections', 'status': 503})
                request.sendall(b'HTTP/1.1 503 Service Unavailable\r\nContent-Type: '
                                b'application/json\r\nConnection: close\r\nContent-Length: '
                                + str(len(body)).encode() + b'\r\n\r\n' + body)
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
                    self._idle += 1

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
    timeout = 10.0                     # seconds an idle keep-alive connection is kept
    server_version = 'apds-ros-shim/1'
    sys_version = ''

    def parse_request(self) -> bool:
        """Request line and headers, parsed by hand: http.server's email-based header parser
        costs ~70 us a request, a large share of one at 800 requests/s."""
        self.command = None
        self.request_version = 'HTTP/1.1'          # so that errors get a status line
        self.close_connection = True
        line = str(self.raw_requestline, 'iso-8859-1').rstrip('\r\n')
        self.requestline = line
        words = line.split()
        if len(words) != 3:
            self.send_error(400, f'bad request line {line[:80]!r}: METHOD /path HTTP/1.1')
            return False
        command, path, version = words
        if version not in ('HTTP/1.0', 'HTTP/1.1'):
            self.send_error(505, f'{version[:20]!r} is not HTTP/1.0 or HTTP/1.1')
            return False
        self.command, self.path, self.request_version = command, path, version
        headers = _Headers()
        for _ in range(MAX_HEADERS + 1):
            raw = self.rfile.readline(MAX_HEADER_LINE + 1)
            if len(raw) > MAX_HEADER_LINE:
                self.send_error(431, f'a header line is longer than {MAX_HEADER_LINE} bytes')
                return False
            if raw in (b'\r\n', b'\n', b''):
                break
            name, sep, value = raw.decode('iso-8859-1').partition(':')
            if not sep or not name.strip():
                self.send_error(400, f'malformed header line {raw[:60]!r}')
                return False
            headers[name.strip().lower()] = value.strip()
        else:
            self.send_error(431, f'more than {MAX_HEADERS} header lines')
            return False
        self.headers = headers  # type: ignore[assignment]
        conn = headers.get('connection', '').lower()
        self.close_connection = conn == 'close' if version == 'HTTP/1.1' else \
            conn != 'keep-alive'
        if headers.get('expect', '').lower() == '100-continue':
            with contextlib.suppress(OSError):
                self.wfile.write(b'HTTP/1.1 100 Continue\r\n\r\n')
        return True

    # http.server answers malformed request lines itself (400, 414, 431, 501): in JSON too.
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
            if hasattr(self, '_headers_buffer'):
                self._headers_buffer.append(payload)
                self.flush_headers()
            else:                                  # HTTP/0.9: no headers at all
                self.wfile.write(payload[2:])
        except OSError:
            self.close_connection = True
        self.server.node.snapshot.count(status)

    def _fail(self, exc: p.ProtocolError) -> None:
        self.server.node.http_refused(self.command, self.path, exc)
        self._send(exc.status, {'error': exc.reason, 'status': exc.status})

    def _route(self) -> tuple[str, str]:
        if len(self.path) > MAX_TARGET:
            raise p.ProtocolError(414, f'request target longer than {MAX_TARGET} bytes')
        split = urllib.parse.urlsplit(self.path)
        return urllib.parse.unquote(split.path), split.query

    def _guarded(self, method: Callable[[], None]) -> None:
        try:
            method()
        except p.ProtocolError as exc:
            self._fail(exc)
        except Exception as exc:   # never let one request take the server down
            self.server.node.http_error(f'{self.command} {self.path[:200]}: '
                                        f'{type(exc).__name__}: {exc}')
            self.close_connection = True
            self._send(500, {'error': f'internal error: {type(exc).__name__}', 'status': 500})

    def do_GET(self) -> None:
        self._guarded(self._get)

    def do_HEAD(self) -> None:
        self._guarded(self._get)

    def do_POST(self) -> None:
        self._guarded(self._post)

    def _not_allowed(self) -> None:
        self._discard_body()
        self._send(405, {'error': f'{self.command} is not part of the protocol: GET /, '
                                  f'GET /<topic>, POST /<topic>?<type name>=<value>',
                         'status': 405}, extra={'Allow': 'GET, HEAD, POST'})

    def do_PUT(self) -> None:
        self._guarded(self._not_allowed)

    def do_DELETE(self) -> None:
        self._guarded(self._not_allowed)

    def do_PATCH(self) -> None:
        self._guarded(self._not_allowed)

    def do_OPTIONS(self) -> None:
        self._guarded(self._not_allowed)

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
            raise p.ProtocolError(404, f'no page {path} (the page is /ui/)')

    # --- POST --------------------------------------------------------------------------------
    def _discard_body(self) -> bytes:
        if self.headers.get('Transfer-Encoding', '').lower() == 'chunked':
            self.close_connection = True
            raise p.ProtocolError(411, 'chunked bodies are not accepted: send Content-Length')
        try:
            length = int(self.headers.get('Content-Length') or 0)
        except ValueError:
            self.close_connection = True
            raise p.ProtocolError(400, 'Content-Length is not a number') from None
        if length < 0 or length > MAX_BODY:
            self.close_connection = True
            raise p.ProtocolError(413, f'body of {length} bytes; at most {MAX_BODY}')
        return self.rfile.read(length) if length else b''

    def _post(self) -> None:
        path, query = self._route()
        body = self._discard_body()
        if not query and body:
            query = body.decode('utf-8', errors='replace')
        node = self.server.node
        if path == '/':
            raise p.ProtocolError(405, 'POST /<topic>?<type name>=<value>; GET / lists topics')
        if path in _BUTTONS:
            ok, message = node.call(_BUTTONS[path])
            self._send(200 if ok else 409, {'ok': ok, 'message': message})
            return
        if path.startswith('/ui'):
            raise p.ProtocolError(404, f'no button {path} (buttons: {", ".join(_BUTTONS)})')
        topic = p.resolve_topic(path)
        try:
            pairs = urllib.parse.parse_qsl(query, keep_blank_values=True, max_num_fields=64,
                                           errors='strict')
        except (ValueError, UnicodeDecodeError) as exc:
            raise p.ProtocolError(400, f'malformed query string: {exc}') from None
        if not topic.writable:
            name = pairs[0][0] if pairs else p.TABLE_NAME[topic.kind]
            node.ignored_write(topic.name)
            self._send(200, {name: node.snapshot.get(topic.name), 'topic': topic.name,
                             'ignored': f'{topic.name} is published by the simulator; '
                                        f'the value was not applied'})
            return
        name, value = p.parse_query(pairs, topic)
        echoed = node.write(topic, value)
        self._send(200, {name: echoed, 'topic': topic.name})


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
        max_conn = declare(self, 'max_connections', 256,
                           'Open HTTP connections at most; more are answered 503.')
        track_file = declare(self, 'track_file', '', "Track YAML for the page; '' = the course.")
        self.track = track or (load_track(track_file) if track_file else default_track())
        self.snapshot = Snapshot()
        self.outbox = Outbox()
        self.table_body = p.encode(p.topic_table())
        self.track_body = p.encode(track_json(self.track))
        self._static: dict[str, tuple[bytes, str]] = {}
        self._warned: set[str] = set()
        self.writes = 0
        try:   # bind first: a port in use must not leave a half-built node behind
            self._http: ShimHttpServer | None = ShimHttpServer(
                (self.host, self.requested_port), self, int(max_conn))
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
        self._triggers = {name: self.create_client(Trigger, name)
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
        self._http = ShimHttpServer((self.host, self.port), self, self._max_connections)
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
        """Queue a client's write to ``topic``; the value as applied (echoed in the reply)."""
        if topic.name == c.ALGORITHM:
            name = p.algorithm_name(value)
            ok, message = self.call(c.SET_EDF if name == c.EDF else c.SET_FCFS)
            if not ok:
                raise p.ProtocolError(503, message)
            return name
        now = self.snapshot.get(c.TIME)
        if topic.kind == p.FLOAT64:
            msg: Any = Float64(data=float(value))
            self.snapshot.set(topic.name, float(value))
        elif topic.name == c.PICKUP:
            msg = PickupRequest(id=p.report_id(value, topic.name),
                                time=p.report_time(value, now))
        elif topic.name == c.DELIVERED:
            msg = DeliveryReport(id=p.report_id(value, topic.name),
                                 time=p.report_time(value, now))
        elif topic.name == c.ADD_REQUEST:
            msg = PackageRequest(id=PackageRequest.ID_UNASSIGNED, arrival_time=math.nan,
                                 **p.add_request_fields(value))
        else:
            raise p.ProtocolError(405, f'{topic.name} cannot be published to')
        if not self.outbox.put(Action('publish', topic.name, msg)):
            raise p.ProtocolError(503, 'the write queue is full; try again')
        return value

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
        self.get_logger().info(f'HTTP {exc.status} for {method} {path[:160]}: {exc.reason}',
                               throttle_duration_sec=5.0)

    def http_error(self, text: str) -> None:
        self.get_logger().error(f'HTTP: {text}', throttle_duration_sec=5.0)

    # --- executor thread ----------------------------------------------------------------------
    def _on_queue(self, msg: PackageQueue) -> None:
        self.snapshot.set(c.REQUEST, [
            p.course_package(q.id, q.house_number, q.location_x, q.location_y,
                             q.delivery_time, q.deadline) for q in msg.packages])

    def _flush(self) -> None:
        for action in self.outbox.drain():
            if action.kind == 'publish':
                self._pubs[action.target].publish(action.payload)
                self.writes += 1
            else:
                self._call_async(action)

    def _call_async(self, action: Action) -> None:
        client = self._triggers[action.target]
        if not client.service_is_ready():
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
