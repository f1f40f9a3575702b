"""The ros_shim endpoint's HTTP/1.1 transport: a bounded, threaded server that never gives way.

On the standard library's http.server, with its parsing of the request head done by hand: the
course's protocol needs only GET/POST with a query or a form body, and every bound of
``limits`` (request line, headers, body, read deadline, connections, rate) is enforced here,
each refusal a JSON ``{"error": reason, "status": code}`` (4xx; 5xx only for the endpoint's own
trouble). No HTTP server library is used: the only one in requirements/lock.txt is h11
(pulled in by selenium), a parser that serves nothing, so the deadlines, the connection cap and
the rate limit would stay hand-made on top of it; adding aiohttp or uvicorn would add a
dependency and an event loop beside the executor for the same figures.
What a request means is the routes' business (``routes.ShimHandler.dispatch``).
"""

from __future__ import annotations

import contextlib
import math
import queue
import re
import socket
import threading
import time
import urllib.parse
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from typing import Any, Protocol

from apds_ros2.shim import protocol as p
from apds_ros2.shim.limits import (
    LINGER_BYTES,
    LINGER_S,
    MAX_BODY,
    MAX_HEADER_BYTES,
    MAX_HEADER_LINE,
    MAX_HEADERS,
    MAX_REQUEST_LINE,
    MAX_TARGET,
    READ_TIMEOUT_S,
    REAP_PERIOD_S,
    RateLimiter,
)


class HttpApp(Protocol):
    """What the transport tells the application it serves (the node): counts and trouble."""

    def count(self, status: int) -> None: ...

    def http_refused(self, method: str, path: str, exc: p.ProtocolError) -> None: ...

    def http_error(self, text: str) -> None: ...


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


class HttpServer(ThreadingHTTPServer):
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

    def __init__(self, address: tuple[str, int], app: HttpApp, handler: type[HttpHandler],
                 max_connections: int, *, read_timeout: float = READ_TIMEOUT_S,
                 limiter: RateLimiter | None = None,
                 listen_socket: socket.socket | None = None) -> None:
        self.app = app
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
        if listen_socket is None:
            super().__init__(address, handler)
            return
        # A socket made (bound, listening) elsewhere, e.g. in another network namespace.
        super().__init__(address, handler, bind_and_activate=False)
        self.socket.close()
        self.socket = listen_socket
        self.server_address = listen_socket.getsockname()[:2]
        self.server_name, self.server_port = str(self.server_address[0]), self.server_address[1]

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
        for request, client_address in iter(self._jobs.get, None):   # None: the pool ends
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
        self.app.http_error(f'unexpected error serving {client_address}')


class HttpHandler(BaseHTTPRequestHandler):
    """One connection, read within the bounds; each request is answered by ``dispatch()``
    (a subclass: the routes), or refused here with its reason in JSON."""

    server: HttpServer
    protocol_version = 'HTTP/1.1'      # keep-alive for clients that reuse connections
    server_version = 'apds-ros-shim/1'
    sys_version = ''

    def setup(self) -> None:
        self.timeout = self.server.read_timeout    # each read and write; the reaper, their sum
        super().setup()
        self._unread = False          # part of the request may still be in the socket
        self.body = b''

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
        self._unread, self.body, self.command = False, b'', None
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
            self._guarded()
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
        self.body = body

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
        self.server.app.count(status)

    def _fail(self, exc: p.ProtocolError) -> None:
        if self._unread:
            self.close_connection = True        # the rest of the request is not read
        self.server.app.http_refused(self.command or '-', self.path, exc)
        self._send(exc.status, {'error': exc.reason, 'status': exc.status})

    def target(self) -> tuple[str, str]:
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

    def dispatch(self) -> None:
        """Answer the request (its body is read: ``self.body``); raise ProtocolError to refuse."""
        raise NotImplementedError

    def _guarded(self) -> None:
        try:
            self._read_body()
            self.dispatch()
        except p.ProtocolError as exc:
            self._fail(exc)
        except (_Incomplete, OSError):
            raise
        except Exception as exc:   # never let one request take the server down
            self.server.app.http_error(f'{self.command} {self.path[:200]}: '
                                        f'{type(exc).__name__}: {exc}')
            self.close_connection = True
            self._send(500, {'error': f'internal error: {type(exc).__name__}', 'status': 500})
