"""A fake course simulator: a ros_shim HTTP server on loopback answering what a test sets.

Served on a thread while entered (or between ``start()`` and ``close()``).
GET /<topic> is answered from ``routes`` (status, body) and GET / with the topic table; a
subclass overrides ``answer`` to compute replies (an older dialect, nonsense now and then).
POSTs are recorded and echoed. Every GET is counted per path, so a test can wait for the
bridge to have polled a reply it set.
"""

from __future__ import annotations

import json
import threading
import urllib.parse
from collections.abc import Mapping
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from typing import Any

NOT_FOUND = (404, b'{"error": "no such topic"}')


class _Handler(BaseHTTPRequestHandler):
    server: CourseServer

    def setup(self) -> None:
        self.protocol_version = self.server.protocol_version
        super().setup()

    def log_message(self, *args: Any) -> None:
        pass

    def _reply(self, status: int, body: bytes) -> None:
        self.send_response(status)
        self.send_header('Content-Length', str(len(body)))
        self.end_headers()
        self.wfile.write(body)

    def do_GET(self) -> None:
        self._reply(*self.server.got(urllib.parse.urlsplit(self.path).path))

    def do_POST(self) -> None:
        split = urllib.parse.urlsplit(self.path)
        self._reply(*self.server.posted(split.path, dict(urllib.parse.parse_qsl(split.query))))


class CourseServer(ThreadingHTTPServer):
    """A ros_shim simulator on a free loopback port, served on a thread while entered.

    ``table``: the GET / topic table (topic -> type name); ``keep_alive``: HTTP/1.1
    persistent connections, or HTTP/1.0's one connection per request (the older servers').
    """

    daemon_threads = True
    allow_reuse_address = True

    def __init__(self, routes: Mapping[str, tuple[int, bytes]] | None = None, *,
                 table: Mapping[str, str] | None = None, keep_alive: bool = True) -> None:
        super().__init__(('127.0.0.1', 0), _Handler)
        self.protocol_version = 'HTTP/1.1' if keep_alive else 'HTTP/1.0'
        self.lock = threading.Lock()
        self.routes: dict[str, tuple[int, bytes]] = dict(routes or {})
        self.table = dict(table or {})
        self.gets: dict[str, int] = {}
        self.posts: list[tuple[str, dict[str, str]]] = []
        self._thread: threading.Thread | None = None

    @property
    def url(self) -> str:
        return f'http://127.0.0.1:{self.server_port}'

    def set(self, routes: Mapping[str, tuple[int, bytes]]) -> None:
        """Answer these paths so from now on."""
        with self.lock:
            self.routes.update(routes)

    def count(self, path: str) -> int:
        """GETs of ``path`` so far."""
        with self.lock:
            return self.gets.get(path, 0)

    def got(self, path: str) -> tuple[int, bytes]:
        with self.lock:
            self.gets[path] = self.gets.get(path, 0) + 1
        return self.answer(path)

    def answer(self, path: str) -> tuple[int, bytes]:
        """The reply to GET ``path``: the table at /, else the route set, else 404."""
        if path == '/':
            return 200, json.dumps(self.table).encode()
        with self.lock:
            return self.routes.get(path, NOT_FOUND)

    def posted(self, path: str, query: dict[str, str]) -> tuple[int, bytes]:
        """Record a POST; echo its fields, as the course's server does."""
        with self.lock:
            self.posts.append((path, query))
        return 200, json.dumps(query).encode()

    def start(self) -> CourseServer:
        """Serve on a thread (until ``close()``)."""
        self._thread = threading.Thread(target=self.serve_forever, kwargs={
            'poll_interval': 0.05}, name='course_server', daemon=True)
        self._thread.start()
        return self

    def close(self) -> None:
        """Stop serving, join the thread, close the socket."""
        if self._thread is not None:
            self.shutdown()
            self._thread.join(timeout=10)
        self.server_close()

    def __enter__(self) -> CourseServer:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()
