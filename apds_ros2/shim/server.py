"""The ros_shim HTTP endpoint's ROS side: course programs (either ros_shim version) drive the
simulator through it.

``ShimServerNode`` is an ordinary ROS 2 node that also serves HTTP (``transport``, answering by
``routes``) on threads of its own. The two sides meet only in ``exchange``: the node's
subscriptions write the ``Snapshot`` HTTP threads read, and HTTP threads queue ``Action``s in
the ``Outbox`` that a node timer (``flush_period``, 2 ms) drains on the executor thread and
publishes or calls. (A guard condition would wake the executor at once, but rclpy's
EventsExecutor does not support guard conditions, so a short timer it is.) With ``vehicles``
N >= 2 vehicle k's topics are ``/k/<topic>`` over HTTP and ``/agv<k>/<topic>`` on ROS
(``vehicles``).

Bad input is refused with its reason in the reply (4xx; 5xx only for the endpoint's own
trouble), before anything reaches the simulator: values the simulator's own rules would refuse
(an unknown house, a location off the track, a velocity or time out of range) included, since a
refusal published as a SimEvent never reaches the HTTP client. One client's share is bounded
(``limits``): request line, headers and body sizes (414, 431, 413), a read deadline per request
(408), open connections (503) and a per-address token bucket (429 with Retry-After).
"""

from __future__ import annotations

import json
import math
import socket
import threading
import time
from collections.abc import Callable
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
from apds_ros2.messages import vehicle_of
from apds_ros2.node_support import declare
from apds_ros2.qos import qos_for
from apds_ros2.shim import protocol as p
from apds_ros2.shim import vehicles as fleet
from apds_ros2.shim.exchange import Action, Outbox, Snapshot
from apds_ros2.shim.limits import (
    MAX_CONNECTIONS,
    RATE_BURST,
    RATE_LIMIT,
    READ_TIMEOUT_S,
    RateLimiter,
)
from apds_ros2.shim.routes import STATIC, WEB_DIR, ShimHandler, track_json
from apds_ros2.shim.transport import HttpServer
from apds_ros2.track.geometry import Track, default_track, load_track

SERVICE_TIMEOUT_S = 3.0      # how long a button or /algorithm POST waits for the simulator
SERVICE_WAIT_S = 1.0         # a simulator service not discovered yet is waited for this long
                             # (at start-up DDS needs a moment to find it) before the refusal
LOG_EVERY_S = 5.0            # refused requests: one log line per this long (a flood is quiet)
# Topics where every message counts (qos EVENT: reliable, KEEP_LAST 100): a burst larger than
# the reader's history would lose the oldest, each one a request some client got 200 for. At
# most this many of each go out per flush; the rest wait for the next, in order.
_EVENT_TOPICS = frozenset((c.ADD_REQUEST, c.PICKUP, c.DELIVERED))
MAX_EVENTS_PER_FLUSH = 25
# The simulator's bounds on commanded velocities: refused here with the reason in the reply,
# not only as a SimEvent the sender never sees.
VELOCITY_LIMITS = {c.X_VELOCITY: w.MAX_SPEED_FTPS, c.Y_VELOCITY: w.MAX_SPEED_FTPS,
                   c.ANGULAR_VELOCITY: w.MAX_TURN_RATE_RADPS}
_SAMPLES = (c.X_POSITION, c.Y_POSITION, c.ANGLE_POSITION, c.ANGLE_POSITION_SPEC, c.DISPLACEMENT,
            c.X_VELOCITY, c.Y_VELOCITY, c.ANGULAR_VELOCITY)   # Float64s, one per vehicle
_VELOCITIES = (c.X_VELOCITY, c.Y_VELOCITY, c.ANGULAR_VELOCITY)


# --- the node ------------------------------------------------------------------------------
class ShimServerNode(Node):
    """The simulator's ros_shim HTTP endpoint and web page, as a ROS 2 node."""

    def __init__(self, *, host: str | None = None, port: int | None = None,
                 track: Track | None = None, listen_socket: socket.socket | None = None,
                 **kwargs: Any) -> None:
        """``listen_socket``: serve on this listening socket instead of binding one (the
        grader makes it inside a course program's network namespace, so the endpoint is the
        program's only reachable peer while this node stays in the host's)."""
        super().__init__(c.SHIM_NODE, **kwargs)
        self._given_socket = listen_socket
        self.vehicles = int(declare(
            self, 'vehicles', 1, "The simulator's vehicles (its own parameter 'vehicles'); 2 "
            'or more: vehicle k is served as /k/<topic>, on ROS under /agv<k>.'))
        if not 1 <= self.vehicles <= w.MAX_VEHICLES:
            super().destroy_node()
            raise ValueError(f'vehicles: 1 to {w.MAX_VEHICLES}, got {self.vehicles}')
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
        self.snapshot = Snapshot(self.vehicles)
        self.outbox = Outbox()
        self.table_body = p.encode(fleet.topic_table(self.vehicles))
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
            self._http: HttpServer | None = self._bind(self.requested_port, int(max_conn))
        except OSError:
            super().destroy_node()
            raise

        self.create_subscription(Float64, c.TIME,
                                 lambda m: self.snapshot.set(c.TIME, float(m.data)),
                                 qos_for(c.TIME))
        for k in range(1, self.vehicles + 1):
            for topic in _SAMPLES:
                served = fleet.key(topic, k)
                self.create_subscription(
                    Float64, self._ros(topic, k),
                    lambda m, t=served: self.snapshot.set(t, float(m.data)), qos_for(topic))
        self.create_subscription(PackageQueue, c.REQUEST, self._on_queue, qos_for(c.REQUEST))
        self.create_subscription(String, c.ALGORITHM,
                                 lambda m: self.snapshot.set(c.ALGORITHM, m.data),
                                 qos_for(c.ALGORITHM))
        self.create_subscription(SimEvent, c.EVENTS, self.snapshot.event, qos_for(c.EVENTS))
        self.create_subscription(PickupRequest, c.PICKUP,
                                 lambda m: self._on_report(c.PICKUP, m), qos_for(c.PICKUP))
        self.create_subscription(DeliveryReport, c.DELIVERED,
                                 lambda m: self._on_report(c.DELIVERED, m), qos_for(c.DELIVERED))

        self._pubs = {self._ros(t, k): self.create_publisher(Float64, self._ros(t, k), qos_for(t))
                      for k in range(1, self.vehicles + 1) for t in _VELOCITIES}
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

    def _bind(self, port: int, max_connections: int) -> HttpServer:
        given, self._given_socket = self._given_socket, None
        return HttpServer((self.host, port), self, ShimHandler, max_connections,
                          read_timeout=self.read_timeout, limiter=self.limiter,
                          listen_socket=given)

    @staticmethod
    def _serve(http: HttpServer) -> threading.Thread:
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
            name, ctype = STATIC[path]
            try:
                cached = ((WEB_DIR / name).read_bytes(), ctype)
            except OSError as exc:
                raise p.ProtocolError(404, f'the web page file {name} is missing: {exc}') from None
            self._static[path] = cached
        return cached

    def _ros(self, topic: str, vehicle: int) -> str:
        return fleet.ros_topic(topic, vehicle, self.vehicles)

    def write(self, topic: p.Topic, value: Any, vehicle: int = 0) -> Any:
        """Queue a client's write to vehicle ``vehicle``'s ``topic`` (0: the path does not
        say); the value as applied (echoed in the reply). Raises ProtocolError with the
        reason for what the simulator would refuse."""
        if topic.name == c.ALGORITHM:
            name = p.algorithm_name(value)
            ok, message = self.call(c.SET_EDF if name == c.EDF else c.SET_FCFS)
            if not ok:
                raise p.ProtocolError(503, message)
            return name
        now = self.snapshot.get(c.TIME)
        if topic.kind == p.FLOAT64:
            x = float(value)
            limit = VELOCITY_LIMITS.get(topic.name)
            if limit is not None and abs(x) > limit:
                raise p.ProtocolError(400, f'{topic.name} must be within +-{limit:g}, got {x:g}')
            msg: Any = Float64(data=x)
            self.snapshot.set(fleet.key(topic.name, vehicle), x)
        elif topic.name in (c.PICKUP, c.DELIVERED):
            msg = (PickupRequest if topic.name == c.PICKUP else DeliveryReport)(
                id=p.report_id(value, topic.name), time=p.report_time(value, now),
                vehicle=self._report_vehicle(value, vehicle, topic.name))
        elif topic.name == c.ADD_REQUEST:
            msg = self._package(value)
        else:
            raise p.ProtocolError(405, f'{topic.name} cannot be published to')
        if not self.outbox.put(Action('publish', self._ros(topic.name, vehicle), msg)):
            raise p.ProtocolError(503, 'the write queue is full; try again')
        return value

    def _report_vehicle(self, value: dict[str, Any], said: int, topic: str) -> int:
        """A report's ``vehicle`` field: 1..N in a fleet; 0 with one vehicle, as the
        course's programs send it (the simulator reads 0 as vehicle 1)."""
        k = fleet.report_vehicle(value, said, self.vehicles, topic)
        return k if self.vehicles > 1 else 0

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

    def count(self, status: int) -> None:
        self.snapshot.count(status)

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
    def _on_report(self, topic: str, msg: PickupRequest | DeliveryReport) -> None:
        """A pickup or delivery on ROS (from HTTP or an APDS): the latest of its vehicle's."""
        k = vehicle_of(msg.vehicle)
        if k <= self.vehicles:
            self.snapshot.set(fleet.key(topic, k), {'id': int(msg.id), 'time': msg.time})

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
