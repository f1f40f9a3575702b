"""The ros_shim protocol's routes: what each request means, as calls on the node's ``Endpoint``.

``GET /`` the topic table; ``GET /<topic>`` the latest value under every alias of its type;
``POST /<topic>?<type name>=<value>`` (or the same as a form body) publishes; ``/k/<topic>`` is
vehicle k's (``vehicles``; unprefixed: vehicle 1's); ``/ui/`` the web page
(``apds_ros2/shim/web/``) with ``/ui/state``, ``/ui/track`` and the buttons
``POST /ui/add|reset|edf|fifo``. Values are parsed and checked by ``protocol``; the transport
(``transport``) has read the request within its bounds. Everything answers JSON, errors
included. docs/course-compatibility.md has the details.
"""

from __future__ import annotations

import urllib.parse
from collections.abc import Callable
from pathlib import Path
from typing import Any, Protocol

from apds_ros2 import constants as c
from apds_ros2.shim import protocol as p
from apds_ros2.shim import vehicles as fleet
from apds_ros2.shim.exchange import Snapshot
from apds_ros2.shim.transport import HttpApp, HttpHandler
from apds_ros2.track.geometry import Track

WEB_DIR = Path(__file__).resolve().parent / 'web'
STATIC = {'/ui/': ('index.html', 'text/html; charset=utf-8'),
          '/ui/app.js': ('app.js', 'text/javascript; charset=utf-8'),
          '/ui/style.css': ('style.css', 'text/css; charset=utf-8')}
_BUTTONS = {'/ui/add': c.ADD_RANDOM, '/ui/reset': c.RESET, '/ui/edf': c.SET_EDF,
            '/ui/fifo': c.SET_FCFS}


class Endpoint(HttpApp, Protocol):
    """What the routes ask of the node (thread-safe: HTTP threads call it)."""

    snapshot: Snapshot
    vehicles: int          # the simulator's; /1/ .. /N/ are served
    table_body: bytes      # GET / (encoded once)
    track_body: bytes      # GET /ui/track (encoded once)

    def static(self, path: str) -> tuple[bytes, str]:
        """(bytes, content type) of a page file under STATIC."""
        ...

    def write(self, topic: p.Topic, value: Any, vehicle: int = 0) -> Any:
        """Apply a client's write to vehicle ``vehicle``'s ``topic`` (0: the path does not
        say); the value as applied, or ProtocolError with the reason."""
        ...

    def call(self, service: str) -> tuple[bool, str]:
        """Call a simulator Trigger service; (success, message)."""
        ...

    def ignored_write(self, topic: str) -> None:
        """A client wrote to a topic the simulator publishes (answered 200, not applied)."""
        ...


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


class ShimHandler(HttpHandler):
    """One connection: the course's protocol on /, the web page on /ui/."""

    @property
    def endpoint(self) -> Endpoint:
        return self.server.app  # type: ignore[return-value]  (the node serves as Endpoint)

    def dispatch(self) -> None:
        _METHODS.get(self.command or '', ShimHandler._not_allowed)(self)

    def _not_allowed(self) -> None:
        self._send(405, {'error': f'{p.show(self.command)} is not part of the protocol: GET /, '
                                  f'GET /<topic>, POST /<topic>?<type name>=<value>',
                         'status': 405}, extra={'Allow': 'GET, HEAD, POST'})

    # --- GET ---------------------------------------------------------------------------------
    def _get(self) -> None:
        path, _ = self.target()
        node = self.endpoint
        if path == '/':
            self._send(200, body=node.table_body)
        elif path == '/ui':
            self._send(301, {'location': '/ui/'}, extra={'Location': '/ui/'})
        elif path.startswith('/ui/'):
            self._get_ui(path)
        elif path == '/favicon.ico':
            self._send(204, body=b'')
        else:
            topic, vehicle = fleet.resolve(path, node.vehicles)
            self._send(200, body=node.snapshot.reply(topic, vehicle))

    def _get_ui(self, path: str) -> None:
        node = self.endpoint
        if path == '/ui/state':
            self._send(200, node.snapshot.ui_state())
        elif path == '/ui/track':
            self._send(200, body=node.track_body)
        elif path in STATIC:
            body, ctype = node.static(path)
            self._send(200, body=body, content_type=ctype)
        else:
            raise p.ProtocolError(404, f'no page {p.show(path)} (the page is /ui/)')

    # --- POST --------------------------------------------------------------------------------
    def _post(self) -> None:
        path, query = self.target()
        if not query and self.body:
            try:
                query = self.body.decode('utf-8')
            except UnicodeDecodeError:
                raise p.ProtocolError(400, 'the body is not UTF-8 form data '
                                           '(<type name>=<value>)') from None
        node = self.endpoint
        if path == '/':
            raise p.ProtocolError(405, 'POST /<topic>?<type name>=<value>; GET / lists topics')
        if path in _BUTTONS:
            ok, message = node.call(_BUTTONS[path])
            self._send(200 if ok else 409, {'ok': ok, 'message': message})
            return
        if path.startswith('/ui'):
            raise p.ProtocolError(404, f'no button {p.show(path)} '
                                       f'(buttons: {", ".join(_BUTTONS)})')
        topic, vehicle = fleet.resolve(path, node.vehicles)
        served = fleet.key(topic.name, vehicle)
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
            self._send(200, {name: node.snapshot.get(served), 'topic': served,
                             'ignored': f'{topic.name} is published by the simulator; '
                                        f'the value was not applied'})
            return
        name, value = p.parse_query(pairs, topic)
        echoed = node.write(topic, value, vehicle)
        self._send(200, {name: echoed, 'topic': served})


_METHODS: dict[str, Callable[[ShimHandler], None]] = {
    'GET': ShimHandler._get, 'HEAD': ShimHandler._get, 'POST': ShimHandler._post}
