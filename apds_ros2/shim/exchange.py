"""Where the endpoint's HTTP threads and its ROS node meet: the only shared, locked state.

* ``Snapshot``: the node's subscription callbacks (executor thread) write the latest value of
  every course topic under a lock; HTTP threads read it under the same lock (and cache each
  topic's encoded reply until the value changes).
* ``Outbox``: HTTP threads queue what a client wrote (an ``Action``: a message to publish, a
  service to call); the node's timer drains it on the executor thread. No rclpy object is
  touched by an HTTP thread.
"""

from __future__ import annotations

import threading
import time
from collections import deque
from typing import Any

from apds_interfaces.msg import SimEvent
from apds_ros2 import constants as c
from apds_ros2.messages import vehicle_of
from apds_ros2.shim import protocol as p
from apds_ros2.shim import vehicles as fleet

EVENTS_KEPT = 20
SIM_SILENT_S = 1.0           # no /time for this long: the page says the simulator is silent

_EVENT_NAMES = {SimEvent.KIND_ARRIVED: 'arrived', SimEvent.KIND_PICKED_UP: 'picked_up',
                SimEvent.KIND_DELIVERED: 'delivered', SimEvent.KIND_REFUSED: 'refused',
                SimEvent.KIND_OFF_TRACK: 'off_track', SimEvent.KIND_BACK_ON_TRACK: 'on_track',
                SimEvent.KIND_ALGORITHM: 'algorithm', SimEvent.KIND_RUN_COMPLETE: 'complete',
                SimEvent.KIND_SAFETY: 'safety', SimEvent.KIND_STALL: 'stall'}
_DEFAULTS = {p.FLOAT64: 0.0, p.STRING: '', p.LIST: [], p.DICTIONARY: None}
_POSE = {'x': c.X_POSITION, 'y': c.Y_POSITION, 'theta': c.ANGLE_POSITION, 'e': c.DISPLACEMENT,
         'vx': c.X_VELOCITY, 'vy': c.Y_VELOCITY, 'omega': c.ANGULAR_VELOCITY}


class Snapshot:
    """The latest value of every course topic, plus what the web page shows. Thread-safe.

    Values are kept by ``vehicles.key``: a topic's name, or /k/<name> for vehicle k >= 2."""

    def __init__(self, vehicles: int = 1) -> None:
        self._lock = threading.Lock()
        self.vehicles = vehicles
        self._values: dict[str, Any] = {k: _DEFAULTS[t.kind] for k, t, _ in fleet.served(vehicles)}
        self._cache: dict[str, bytes] = {}
        self._events: deque[dict[str, Any]] = deque(maxlen=EVENTS_KEPT)
        self._carried: dict[int, int] = {}       # vehicle -> the package it carries
        self._last_time_wall: float | None = None
        self.requests = 0
        self.errors = 0

    def set(self, topic: str, value: Any) -> None:
        with self._lock:
            self._values[topic] = value
            self._cache.pop(topic, None)
            if topic == c.TIME:
                self._last_time_wall = time.monotonic()
            elif topic == c.REQUEST and self._carried:
                ids = {d['id'] for d in value}
                self._carried = {k: i for k, i in self._carried.items() if i in ids}

    @property
    def carried(self) -> int | None:
        """Vehicle 1's package, if it carries one (the page's Picked Pkg)."""
        with self._lock:
            return self._carried.get(1)

    def get(self, topic: str) -> Any:
        with self._lock:
            return self._values[topic]

    def reply(self, topic: p.Topic, vehicle: int = 0) -> bytes:
        """The encoded GET reply of vehicle ``vehicle``'s ``topic`` (cached until its value
        changes)."""
        name = fleet.key(topic.name, vehicle)
        with self._lock:
            body = self._cache.get(name)
            if body is None:
                body = p.encode(p.reply(topic.kind, self._values[name]))
                self._cache[name] = body
            return body

    def event(self, ev: SimEvent) -> None:
        vehicle = vehicle_of(ev.vehicle)
        with self._lock:
            if ev.kind == SimEvent.KIND_PICKED_UP:
                self._carried[vehicle] = int(ev.package_id)
            elif ev.kind == SimEvent.KIND_DELIVERED and \
                    self._carried.get(vehicle) == ev.package_id:
                del self._carried[vehicle]
            if ev.kind in (SimEvent.KIND_BACK_ON_TRACK,):
                return
            self._events.append({'time': ev.time, 'kind': _EVENT_NAMES.get(ev.kind, '?'),
                                 'id': int(ev.package_id), 'topic': ev.topic,
                                 'text': ev.reason or ev.detail, 'vehicle': int(ev.vehicle)})

    def reset(self) -> None:
        with self._lock:
            self._carried = {}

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
                'queue': list(v[c.REQUEST]), 'carried': self._carried.get(1),
                'vehicles': [{'vehicle': k, 'carried': self._carried.get(k),
                              **{f: v[fleet.key(t, k)] for f, t in _POSE.items()}}
                             for k in range(1, self.vehicles + 1)],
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
