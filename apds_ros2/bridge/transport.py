"""The bridge's HTTP client: one keep-alive connection to a ros_shim simulator.

No ROS and no protocol knowledge beyond ``GET /`` (the start-up probe every ros_shim client
makes): a request gives the status and the body, or raises ``LinkError`` when the transport
failed (refused, reset, timed out), which is what the worker (``bridge.link``) counts as a
lost link. A reply is read up to ``MAX_REPLY`` bytes, so a runaway server cannot exhaust it.
"""

from __future__ import annotations

import http.client
import json
import socket
import urllib.parse
from typing import Any

MAX_REPLY = 1 << 20            # bytes of one reply at most


class LinkError(Exception):
    """The transport failed: the simulator is not there (any more)."""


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


class Channel:
    """Requests to one simulator on a keep-alive connection (re-opened per request if the
    server closes it)."""

    def __init__(self, url: str, timeout: float) -> None:
        self.host, self.port, self.base = parse_url(url)
        self.timeout = timeout
        self._conn: http.client.HTTPConnection | None = None

    def close(self) -> None:
        if self._conn is not None:
            self._conn.close()
            self._conn = None

    def probe(self) -> dict[str, Any]:
        """``GET /``: the simulator's topic table; LinkError if it is not a ros_shim one."""
        status, body = self.request('GET', '/')
        if status != 200:
            raise LinkError(f'GET / answered HTTP {status}')
        try:
            table = json.loads(body)
        except (ValueError, RecursionError):
            raise LinkError(f'GET / is not JSON ({body[:60]!r}): not a ros_shim '
                            f'simulator') from None
        return table if isinstance(table, dict) else {}

    def request(self, method: str, target: str) -> tuple[int, bytes]:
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
                    self.close()
                return resp.status, body[:MAX_REPLY]
            except (http.client.RemoteDisconnected, BrokenPipeError,
                    ConnectionResetError) as exc:
                self.close()
                if attempt:
                    raise LinkError(f'{type(exc).__name__}: {exc}') from None
            except (OSError, http.client.HTTPException) as exc:
                self.close()
                reason = ('timed out' if isinstance(exc, socket.timeout) else
                          f'{type(exc).__name__}: {exc}')
                raise LinkError(reason) from None
        raise LinkError('unreachable')
