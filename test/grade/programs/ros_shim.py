"""A ros_shim client of the project's own, written from the course's HTTP protocol
(docs/course-compatibility.md), so the grader's test programs import what course programs
import without shipping the course's file. Both API styles:

- later: ``rospy.init_node``, ``rospy.Publisher(topic, std_msgs.Float64).publish(v)``,
  ``rospy.Subscriber(topic, std_msgs.Float64, cb)`` (10 ms polls, stops for good on its
  first error), ``rospy.Rate(hz).sleep()``, ``rospy.spin()``, ``rospy.is_shutdown()``;
  values of types outside ``std_msgs/`` are JSON-encoded.
- older: ``rospy.publisher(topic, 'Float64')``, ``rospy.subscriber(topic, 'Float64', cb)``,
  plain type names, raw values, 50 ms polls (a dict must be json.dumps-ed by the program).

The simulator is http://localhost:3000 as course programs expect; ROS_SHIM_PORT overrides
the port for this project's own tests only. HTTP is the stdlib's http.client on one kept-alive
connection per thread: the course's shim uses requests, which costs ~1.3 ms of CPU a request
here against ~0.25 ms, and a program polling 7 topics every 10 ms makes 700 requests a second.
"""

from __future__ import annotations

import http.client
import json
import os
import sys
import threading
import time
import urllib.parse
from collections.abc import Callable
from typing import Any

HOST = 'localhost'
PORT = int(os.environ.get('ROS_SHIM_PORT', '3000'))
TIMEOUT = 5.0                 # s per request: a dead simulator must not hang a thread forever
IDLE = 5.0                    # s: a connection idle longer is replaced (the server drops idle ones)
LATER_PERIOD = 0.01           # s between a later-style subscriber's polls
OLDER_PERIOD = 0.05           # s between an older-style subscriber's polls

_shutdown = threading.Event()
_probe_lock = threading.Lock()
_probed = False
_local = threading.local()     # per thread: conn, last (its last use, monotonic s)


class std_msgs:              # noqa: N801 - named as the course's API names it
    """The later style's type names."""
    Float64 = 'std_msgs/Float64'
    Int64 = 'std_msgs/Int64'
    Bool = 'std_msgs/Bool'
    String = 'std_msgs/String'
    Dictionary = 'std_msgs/Dictionary'
    List = 'std_msgs/List'


class nav_msgs:              # noqa: N801
    """A later-style type outside std_msgs/: its values travel JSON-encoded."""
    Delivery = 'nav_msgs/Delivery'


class ShimError(Exception):
    """A request that got no JSON answer."""


def _request(method: str, path: str, params: dict[str, Any] | None = None) -> Any:
    """One request on this thread's kept-alive connection; the reply's JSON.

    A reused connection the server has closed meanwhile is retried once on a new one.
    """
    if params:
        path += '?' + urllib.parse.urlencode(params, doseq=True)
    for attempt in (0, 1):
        conn, last = getattr(_local, 'conn', None), getattr(_local, 'last', 0.0)
        reused = conn is not None
        if conn is not None and (time.monotonic() - last > IDLE or
                                 (conn.host, conn.port) != (HOST, PORT)):
            conn.close()
            conn, reused = None, False
        if conn is None:
            conn = _local.conn = http.client.HTTPConnection(HOST, PORT, timeout=TIMEOUT)
        try:
            conn.request(method, path)
            reply = conn.getresponse()
            body = reply.read()
        except (http.client.RemoteDisconnected, ConnectionResetError, BrokenPipeError):
            conn.close()
            _local.conn = None
            if reused and attempt == 0:
                continue
            raise
        except (OSError, http.client.HTTPException):
            conn.close()
            _local.conn = None
            raise
        _local.last = time.monotonic()
        if reply.getheader('Connection', '').lower() == 'close':
            conn.close()
            _local.conn = None
        try:
            return json.loads(body)
        except ValueError:
            raise ShimError(f'{method} {path}: HTTP {reply.status}, not JSON: '
                            f'{body[:80]!r}') from None
    raise AssertionError('unreachable')


def probe() -> None:
    """The start-up check both course versions make: GET / must answer JSON."""
    global _probed
    with _probe_lock:
        if _probed:
            return
        try:
            _request('GET', '/')
        except (OSError, http.client.HTTPException, ShimError):
            print('No simulation program found running!', flush=True)
            sys.exit(1)
        _probed = True


class _Publisher:
    def __init__(self, topic: str, type_name: str, encode: bool) -> None:
        probe()
        self.topic, self.type_name, self.encode = topic, type_name, encode

    def publish(self, value: Any) -> dict[str, Any] | None:
        """POST /<topic>?<type name>=<value>; the reply (JSON), or None after printing why."""
        if self.encode and not self.type_name.startswith('std_msgs/'):
            value = json.dumps(value)
        try:
            data = _request('POST', self.topic, {self.type_name: value})
        except (OSError, http.client.HTTPException, ShimError) as exc:
            print(f'ERROR PUBLISHING {self.topic}: {exc}', flush=True)
            return None
        if not isinstance(data, dict) or self.type_name not in data:
            print(f'ERROR PUBLISHING {self.topic}: {data}', flush=True)
            return None
        return data


class _Subscriber:
    """A daemon thread polling GET /<topic>, handing reply[type name] to the callback."""

    def __init__(self, topic: str, type_name: str, callback: Callable[[Any], Any],
                 period: float, decode: bool) -> None:
        probe()
        self.topic, self.type_name, self.callback = topic, type_name, callback
        self.period, self.decode = period, decode
        self.thread = threading.Thread(target=self._poll, name=f'sub{topic}', daemon=True)
        self.thread.start()

    def _poll(self) -> None:
        while not _shutdown.is_set():
            try:
                value = _request('GET', self.topic)[self.type_name]
                if self.decode and isinstance(value, str) and \
                        not self.type_name.startswith('std_msgs/'):
                    value = json.loads(value)
                self.callback(value)
            except Exception:        # as the later course shim: any error ends the subscriber
                print('ERROR PROCESSING REQUEST', flush=True)
                return
            _shutdown.wait(self.period)


class Rate:
    """Sleeps so that successive sleep() calls are 1/hz wall seconds apart."""

    def __init__(self, hz: float) -> None:
        self.period = 1.0 / hz
        self.next = time.monotonic() + self.period

    def sleep(self) -> None:
        now = time.monotonic()
        if self.next > now:
            time.sleep(self.next - now)
        self.next = max(self.next + self.period, time.monotonic())


class rospy:                 # noqa: N801
    """The course's ``rospy``, both styles."""
    Rate = Rate

    @staticmethod
    def init_node(name: str, anonymous: bool = False, port: int | None = None) -> None:
        global PORT
        if port is not None:
            PORT = int(port)
        probe()

    # later style
    @staticmethod
    def Publisher(topic: str, type_name: str, queue_size: int | None = None) -> _Publisher:  # noqa: N802
        return _Publisher(topic, type_name, encode=True)

    @staticmethod
    def Subscriber(topic: str, type_name: str, callback: Callable[[Any], Any],  # noqa: N802
                   queue_size: int | None = None) -> _Subscriber:
        return _Subscriber(topic, type_name, callback, LATER_PERIOD, decode=True)

    # older style
    @staticmethod
    def publisher(topic: str, type_name: str) -> _Publisher:
        return _Publisher(topic, type_name, encode=False)

    @staticmethod
    def subscriber(topic: str, type_name: str, callback: Callable[[Any], Any]) -> _Subscriber:
        return _Subscriber(topic, type_name, callback, OLDER_PERIOD, decode=False)

    @staticmethod
    def is_shutdown() -> bool:
        return _shutdown.is_set()

    @staticmethod
    def signal_shutdown(reason: str = '') -> None:
        _shutdown.set()

    @staticmethod
    def spin() -> None:
        """Block until shutdown (Ctrl-C ends it too)."""
        while not _shutdown.wait(0.1):
            pass
