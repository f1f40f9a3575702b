"""The live view's Foxglove side: a foxglove-sdk WebSocket server (the Foxglove WebSocket
protocol), its channels, and one worker thread that builds and logs every message, so that
the node's ROS callbacks only hand values over (a put on a queue, well under a microsecond):
they share the executor with the control loop (bench/bench_live.py measures the cost).

No ROS here: the node (node.py) calls ``sample``, ``queue``, ... from its callbacks. A viewer
that subscribes late gets what is not repeated by itself (the static scene, the path so far,
the latest queue, algorithm and APDS state) again when it subscribes.
"""

from __future__ import annotations

import json
import queue as queues
import threading
import time
from typing import Any

import foxglove
from foxglove.channels import FrameTransformChannel, LogChannel, SceneUpdateChannel
from foxglove.messages import (
    ArrowPrimitive,
    Color,
    CubePrimitive,
    FrameTransform,
    LinePrimitive,
    LinePrimitiveLineType,
    Log,
    LogLevel,
    Point3,
    Pose,
    Quaternion,
    SceneEntity,
    SceneEntityDeletion,
    SceneEntityDeletionType,
    SceneUpdate,
    TextPrimitive,
    Timestamp,
    Vector3,
)
from foxglove.websocket import Capability, ServerListener

from apds_ros2 import constants as c
from apds_ros2.live import records as r
from apds_ros2.live import scene as s
from apds_ros2.track.geometry import Track

SERVER_NAME = 'APDS live view'
STOP = ('stop',)
# The worker's wait after the first value of a batch: the node hands a step's sample over as
# the control loop starts reacting to that step (/time), and building the messages holds the
# GIL, which the reaction needs; a few ms later the reaction is over (bench/bench_live.py).
DEFER_S = 0.004
FLUSH_S = 0.2                  # close(): the server's queues drained before it stops
MAX_BACKLOG = 10_000           # values waiting for the worker at most; samples beyond dropped
JSON_CHANNELS = {c.LIVE_POSE: r.POSE_SCHEMA, c.LIVE_DISPLACEMENT: r.DISPLACEMENT_SCHEMA,
                 c.LIVE_VELOCITY: r.VELOCITY_SCHEMA, c.LIVE_QUEUE: r.QUEUE_SCHEMA,
                 c.LIVE_ALGORITHM: r.ALGORITHM_SCHEMA, c.LIVE_APDS: r.APDS_SCHEMA}
LATCHED = (c.LIVE_QUEUE, c.LIVE_ALGORITHM, c.LIVE_APDS)   # re-sent to a late subscriber


class LiveViewError(OSError):
    """The server could not start (the port in use, say); the text says where and why."""


def _ns(t: float) -> int:
    return max(0, round(t * 1e9))


def _stamp(t: float) -> Timestamp:
    sec, nsec = divmod(_ns(t), 1_000_000_000)
    return Timestamp(sec=sec, nsec=nsec)


def _colour(rgba: s.RGBA) -> Color:
    return Color(r=rgba[0], g=rgba[1], b=rgba[2], a=rgba[3])


def _point(p: s.XYZ) -> Point3:
    return Point3(x=p[0], y=p[1], z=p[2])


def _at(p: s.XYZ) -> Pose:
    return Pose(position=Vector3(x=p[0], y=p[1], z=p[2]),
                orientation=Quaternion(x=0.0, y=0.0, z=0.0, w=1.0))


def scene_entity(e: s.Entity, t: float) -> SceneEntity:
    """A scene.Entity as foxglove's SceneEntity, stamped ``t`` (sim s), lasting until deleted."""
    return SceneEntity(
        timestamp=_stamp(t), frame_id=e.frame, id=e.id, frame_locked=e.frame_locked,
        lines=[LinePrimitive(
            type=LinePrimitiveLineType.LineLoop if ln.closed else LinePrimitiveLineType.LineStrip,
            points=[_point(p) for p in ln.points], thickness=ln.thickness_m,
            color=_colour(ln.colour)) for ln in e.lines],
        cubes=[CubePrimitive(pose=_at(b.centre), size=Vector3(x=b.size[0], y=b.size[1],
                                                               z=b.size[2]),
                             color=_colour(b.colour)) for b in e.boxes],
        texts=[TextPrimitive(pose=_at(lb.position), billboard=True, font_size=lb.size_px,
                             scale_invariant=True, color=Color(r=1.0, g=1.0, b=1.0, a=1.0),
                             text=lb.text) for lb in e.labels],
        arrows=[ArrowPrimitive(pose=_at(a.tail), shaft_length=a.length_m * 0.7,
                               shaft_diameter=a.length_m * 0.08, head_length=a.length_m * 0.3,
                               head_diameter=a.length_m * 0.2, color=_colour(a.colour))
                for a in e.arrows])


class _Listener(ServerListener):
    """A subscription is handed to the worker (re-sends); the rest are the SDK's no-ops."""

    def __init__(self, inbox: queues.SimpleQueue) -> None:
        self._inbox = inbox

    def on_subscribe(self, client: Any, channel: Any) -> None:
        self._inbox.put(('subscribed', channel.topic))


class LiveOutlet:
    """The server and its channels on (``host``, ``port``); ``close()`` stops both."""

    def __init__(self, track: Track, *, host: str, port: int, arrival_radius_ft: float,
                 eps1_ft: float, eps2_ft: float) -> None:
        self.track = track
        self._bands = (eps1_ft, eps2_ft, track.half_width)
        self._static = [*s.static_scene(track, arrival_radius_ft), s.agv_entity()]
        self._path = s.PathTrail()
        self._latest: dict[str, dict[str, Any]] = {}
        self._t = 0.0
        self._inbox: queues.SimpleQueue = queues.SimpleQueue()
        self._context = foxglove.Context()
        self._json = {topic: foxglove.Channel(topic, schema=schema, context=self._context)
                      for topic, schema in JSON_CHANNELS.items()}
        self._scene = SceneUpdateChannel(c.LIVE_SCENE, context=self._context)
        self._tf = FrameTransformChannel(c.LIVE_TF, context=self._context)
        self._log = LogChannel(c.LIVE_EVENTS, context=self._context)
        try:
            self._server = foxglove.start_server(
                name=SERVER_NAME, host=host, port=port, context=self._context,
                capabilities=[Capability.Time], server_listener=_Listener(self._inbox))
        except RuntimeError as exc:
            self._close_channels()
            raise LiveViewError(f'cannot serve the Foxglove live view on {host}:{port}: '
                                f'{str(exc).removeprefix("FoxgloveError: ")}') from exc
        self.host, self.port = host, int(self._server.port)
        self.errors = 0                # messages the worker failed to build or log
        self.last_error = ''
        self.dropped = 0               # samples dropped with the worker MAX_BACKLOG behind
        self._thread = threading.Thread(target=self._work, name='apds_live_view', daemon=True)
        self._thread.start()

    @property
    def url(self) -> str:
        host = f'[{self.host}]' if ':' in self.host else self.host
        return f'ws://{host}:{self.port}'

    # --- what the node hands over (called on the executor's thread: a put, nothing else) ----
    def sample(self, t: float, x: float, y: float, theta: float, e: float, vx: float,
               vy: float, omega: float) -> None:
        if self._inbox.qsize() >= MAX_BACKLOG:     # the worker far behind: drop, counted
            self.dropped += 1
            return
        self._inbox.put(('sample', t, x, y, theta, e, vx, vy, omega))

    def queue(self, t: float, packages: list[tuple[int, int, float, float, float]]) -> None:
        self._inbox.put(('queue', t, packages))

    def algorithm(self, name: str) -> None:
        self._inbox.put(('algorithm', name))

    def event(self, kind: int, package_id: int, topic: str, reason: str, detail: str,
              t: float) -> None:
        self._inbox.put(('event', kind, package_id, topic, reason, detail, t))

    def apds(self, agv_state: str | None = None, ds: tuple[str, int, int] | None = None
             ) -> None:
        self._inbox.put(('apds', agv_state, ds))

    def close(self) -> None:
        """Stop the worker (what it holds is dropped) and the server; idempotent."""
        if self._thread.is_alive():
            self._inbox.put(STOP)
            self._thread.join(timeout=5)
        if self._server is not None:
            time.sleep(FLUSH_S)                  # what was logged last, out to the clients
            self._server.stop()
            self._server = None
            self._close_channels()

    # --- the worker ---------------------------------------------------------------------------
    def _work(self) -> None:
        """Wait for a value, then DEFER_S more (the GIL free for the control loop's reaction
        to the same step), then build and log everything handed over meanwhile."""
        inbox = self._inbox
        while True:
            batch = [inbox.get()]
            time.sleep(DEFER_S)
            while not inbox.empty():
                batch.append(inbox.get_nowait())
            for item in batch:
                if item is STOP:
                    return
                try:
                    getattr(self, f'_on_{item[0]}')(*item[1:])
                except Exception as exc:   # one bad message must not end the view; counted
                    self.errors += 1
                    self.last_error = f'{type(exc).__name__}: {exc}'

    def _send(self, topic: str, record: dict[str, Any], t: float) -> None:
        channel = self._json[topic]
        if channel.has_sinks():
            channel.log(json.dumps(record, allow_nan=False).encode(), log_time=_ns(t))

    def _on_sample(self, t: float, x: float, y: float, theta: float, e: float, vx: float,
                   vy: float, omega: float) -> None:
        self._t = t
        ns = _ns(t)
        self._send(c.LIVE_POSE, r.pose(t, x, y, theta, e), t)
        self._send(c.LIVE_DISPLACEMENT, r.displacement(t, e, *self._bands), t)
        self._send(c.LIVE_VELOCITY, r.velocity(t, vx, vy, omega), t)
        if self._tf.has_sinks():
            wx, wy = s.to_world(x, y)
            qx, qy, qz, qw = s.yaw_quaternion(s.yaw_of(theta))
            self._tf.log(FrameTransform(
                timestamp=_stamp(t), parent_frame_id=s.WORLD_FRAME, child_frame_id=s.AGV_FRAME,
                translation=Vector3(x=wx, y=wy, z=0.0),
                rotation=Quaternion(x=qx, y=qy, z=qz, w=qw)), log_time=ns)
        send, deleted = self._path.add(x, y)
        if (send or deleted) and self._scene.has_sinks():
            self._scene.log(SceneUpdate(
                deletions=[SceneEntityDeletion(timestamp=_stamp(t), id=i,
                                               type=SceneEntityDeletionType.MatchingId)
                           for i in deleted],
                entities=[scene_entity(en, t) for en in send]), log_time=ns)
        self._server.broadcast_time(ns)

    def _latched(self, topic: str, record: dict[str, Any]) -> None:
        self._latest[topic] = record
        self._send(topic, record, self._t)

    def _on_queue(self, t: float, packages: list[tuple[int, int, float, float, float]]
                  ) -> None:
        self._latched(c.LIVE_QUEUE, r.queue(t, packages))

    def _on_algorithm(self, name: str) -> None:
        self._latched(c.LIVE_ALGORITHM, r.algorithm(self._t, name))

    def _on_apds(self, agv_state: str | None, ds: tuple[str, int, int] | None) -> None:
        old = self._latest.get(c.LIVE_APDS) or r.apds_state(self._t, '', '', 0, 0)
        phase, carried, delivered = ds or (old['ds_phase'], old['carried'], old['delivered'])
        record = r.apds_state(self._t, agv_state or old['agv_state'], phase, carried, delivered)
        if record != {**old, 't_s': self._t}:        # the AGV's state comes every step
            self._latched(c.LIVE_APDS, record)

    def _on_event(self, kind: int, package_id: int, topic: str, reason: str, detail: str,
                  t: float) -> None:
        warning, text = r.event_line(kind, package_id, topic, reason, detail, t)
        self._log.log(Log(timestamp=_stamp(t), level=LogLevel.Warning if warning
                          else LogLevel.Info, message=text, name='ecs_sim'), log_time=_ns(t))

    def _on_subscribed(self, topic: str) -> None:
        if topic == c.LIVE_SCENE:
            self._scene.log(SceneUpdate(entities=[
                scene_entity(en, self._t) for en in (*self._static, *self._path.entities())]),
                log_time=_ns(self._t))
        elif topic in self._latest:
            self._send(topic, self._latest[topic], self._t)

    def _close_channels(self) -> None:
        for channel in (*self._json.values(), self._scene, self._tf, self._log):
            channel.close()

