"""The course's ros_shim HTTP protocol, both known versions, as pure functions (no ROS, no I/O).

Course programs import ``rospy``/``std_msgs`` from ``ros_shim.py``, which turns every call into
HTTP against the simulator (docs/course-compatibility.md has the whole story):

* start-up probe: ``GET /`` must answer JSON (the topic table: topic -> type name);
* subscribe: a thread per subscriber polls ``GET /<topic>`` (every 50 ms in the older version,
  10 ms in the later) and hands ``reply[<type name>]`` to the callback, so a reply carries the
  value under *every* alias of the topic's type (``Float64`` and ``std_msgs/Float64``);
* publish: ``POST /<topic>?<type name>=<value>``; the value is raw (``3.5``, ``FCFS``) or, in the
  later version for type names outside ``std_msgs/``, JSON-encoded (``{"id": 3}``); a dict given
  un-encoded to the HTTP client arrives as its keys alone and is refused with a clear reason.

The endpoint (``apds_ros2.shim.server``) and the bridge (``apds_ros2.bridge``) share this module:
one side encodes what the other decodes.
"""

from __future__ import annotations

import json
import math
import re
from dataclasses import dataclass
from typing import Any

from apds_ros2 import constants as c
from apds_ros2.algorithm import parse_algorithm

# --- type kinds and their names ------------------------------------------------------------
FLOAT64 = 'Float64'
STRING = 'String'
LIST = 'List'            # the package queue: a list of Dictionary
DICTIONARY = 'Dictionary'

# Every name a GET reply carries the value under, per kind (older name first).
ALIASES: dict[str, tuple[str, ...]] = {
    FLOAT64: ('Float64', 'std_msgs/Float64'),
    STRING: ('String', 'std_msgs/String'),
    LIST: ('List', 'std_msgs/List', 'nav_msgs/Delivery'),
    DICTIONARY: ('Dictionary', 'std_msgs/Dictionary', 'nav_msgs/Delivery'),
}
# The name the topic table (GET /) gives each kind: the later version's spelling.
TABLE_NAME = {FLOAT64: 'std_msgs/Float64', STRING: 'std_msgs/String', LIST: 'std_msgs/List',
              DICTIONARY: 'std_msgs/Dictionary'}

_NUMBER_BASES = ('Float64', 'Float32', 'Int64', 'Int32', 'Int16', 'Int8', 'UInt64', 'UInt32',
                 'UInt16', 'UInt8', 'Uint64', 'Uint32', 'Uint16', 'Uint8')
NUMBER_NAMES = frozenset(n for b in _NUMBER_BASES for n in (b, f'std_msgs/{b}'))

# The course's keys of a package Dictionary (spec: /request, /addRequest).
COURSE_KEYS = ('delivery_time', 'deadline', 'locationX', 'locationY', 'houseNumber', 'id')
ADD_REQUIRED = ('houseNumber', 'delivery_time', 'deadline')


VEHICLE_PREFIX = '/1/'     # a later course variant namespaces vehicle 1's topics
MAX_ID = 2 ** 32 - 1       # ids and house numbers are uint32 in the ROS messages
MAX_REPORT_TIME_S = 1e7    # a /pickup or /delivered 'time' beyond this is a mistake (the
                           # simulator's own bound on times, ecs/world.py MAX_TIME_S)
SHOWN = 80                 # characters of a client's text quoted back in a reason


@dataclass(frozen=True)
class Topic:
    """One topic of the protocol: its kind and which way it flows."""

    name: str
    kind: str
    readable: bool = True        # GET serves its latest value
    writable: bool = False       # POST reaches the simulator
    vehicle: bool = False        # one per vehicle: also /1/<name> .. /N/<name> (vehicles.py)


# The topic table, in the course's direction of flow (course-environment.md, "Topics").
TOPICS: dict[str, Topic] = {t.name: t for t in (
    Topic(c.REQUEST, LIST),
    Topic(c.TIME, FLOAT64),
    Topic(c.X_POSITION, FLOAT64, vehicle=True),
    Topic(c.Y_POSITION, FLOAT64, vehicle=True),
    Topic(c.ANGLE_POSITION, FLOAT64, vehicle=True),
    Topic(c.ANGLE_POSITION_SPEC, FLOAT64, vehicle=True),
    Topic(c.DISPLACEMENT, FLOAT64, vehicle=True),
    Topic(c.ALGORITHM, STRING, writable=True),
    Topic(c.X_VELOCITY, FLOAT64, writable=True, vehicle=True),
    Topic(c.Y_VELOCITY, FLOAT64, writable=True, vehicle=True),
    Topic(c.ANGULAR_VELOCITY, FLOAT64, writable=True, vehicle=True),
    Topic(c.PICKUP, DICTIONARY, writable=True, vehicle=True),
    Topic(c.DELIVERED, DICTIONARY, writable=True, vehicle=True),
    Topic(c.ADD_REQUEST, DICTIONARY, writable=True),
)}

_TOPIC_RE = re.compile(r'^/[A-Za-z0-9_]+(/[A-Za-z0-9_]+)*$')


class ProtocolError(ValueError):
    """A request the endpoint refuses: the HTTP status and a reason a person can act on."""

    def __init__(self, status: int, reason: str) -> None:
        super().__init__(reason)
        self.status = status
        self.reason = reason


def show(value: Any) -> str:
    """A client's value quoted in a reason: repr (non-printables escaped), at most SHOWN
    characters, so that a 64 KiB value does not come back as a 64 KiB error."""
    text = repr(value)
    return text if len(text) <= SHOWN else f'{text[:SHOWN]}... ({len(text)} characters)'


def topic_table() -> dict[str, str]:
    """``GET /``: every topic served, with its type name (vehicle topics also under /1/)."""
    table = {name: TABLE_NAME[t.kind] for name, t in TOPICS.items()}
    for name, t in TOPICS.items():
        if t.vehicle:
            table[VEHICLE_PREFIX.rstrip('/') + name] = TABLE_NAME[t.kind]
    return table


def resolve_topic(path: str) -> Topic:
    """The topic a request path names: '/1/AGVxVelocity' is vehicle 1's '/AGVxVelocity'."""
    name = path.rstrip('/') or '/'
    if not _TOPIC_RE.match(name):
        raise ProtocolError(400, f'{show(path)} is not a topic name (/name or /1/name)')
    if name.startswith(VEHICLE_PREFIX):
        base = name[len(VEHICLE_PREFIX) - 1:]
        topic = TOPICS.get(base)
        if topic is None or not topic.vehicle:
            raise ProtocolError(404, f'no vehicle topic {base[:SHOWN]} (vehicle topics: '
                                     f'{", ".join(n for n, t in TOPICS.items() if t.vehicle)})')
        return topic
    if re.match(r'^/\d+/', name):
        raise ProtocolError(404, f'{name[:SHOWN]}: this simulator has one vehicle, /1/')
    topic = TOPICS.get(name)
    if topic is None:
        raise ProtocolError(404, f'no topic {name[:SHOWN]} (GET / lists them: '
                                 f'{", ".join(TOPICS)})')
    return topic


def accepted_names(topic: Topic) -> frozenset[str]:
    """The type names a POST to ``topic`` may use."""
    names = set(ALIASES[topic.kind])
    if topic.kind == FLOAT64:
        names |= NUMBER_NAMES
    elif topic.kind == DICTIONARY:
        names |= set(ALIASES[STRING])          # a JSON object sent as a String
        if topic.name in (c.PICKUP, c.DELIVERED):
            names |= NUMBER_NAMES              # the bare package id
    return frozenset(names)


# --- encoding (GET replies) -----------------------------------------------------------------
def plain(value: Any) -> Any:
    """A JSON-safe copy: non-finite floats -> None, integral floats in dicts kept as floats."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [plain(v) for v in value]
    return value


def _number(x: float) -> int | float | None:
    """A dictionary field as the course's simulator (JavaScript) writes it: 3, not 3.0."""
    if not math.isfinite(x):
        return None
    return int(x) if float(x).is_integer() and abs(x) < 2 ** 53 else float(x)


def course_package(pid: int, house: int, location_x: float, location_y: float,
                   delivery_time: float, deadline: float) -> dict[str, Any]:
    """A package as the course's Dictionary, with exactly the course's keys."""
    return {'delivery_time': _number(delivery_time), 'deadline': _number(deadline),
            'locationX': _number(location_x), 'locationY': _number(location_y),
            'houseNumber': int(house), 'id': int(pid)}


def reply(kind: str, value: Any) -> dict[str, Any]:
    """A GET reply: the value under every alias of the kind."""
    v = plain(value)
    return {name: v for name in ALIASES[kind]}


def encode(obj: Any) -> bytes:
    return json.dumps(plain(obj), allow_nan=False, separators=(',', ':')).encode()


# --- decoding (POST values) -----------------------------------------------------------------
def parse_query(pairs: list[tuple[str, str]], topic: Topic) -> tuple[str, Any]:
    """The (type name, decoded value) of ``POST /<topic>?<type name>=<value>``.

    ``pairs`` is the parsed query string (``urllib.parse.parse_qsl(keep_blank_values=True)``).
    Raises ProtocolError (400) with a reason for anything else.
    """
    usage = f'POST {topic.name}?<type name>=<value>, e.g. {_example(topic)}'
    if not pairs:
        raise ProtocolError(400, f'no value: {usage}')
    names = list(dict.fromkeys(k for k, _ in pairs))
    if len(names) > 1:
        raise ProtocolError(400, f'one type name expected, got '
                                 f'{show(", ".join(names))}: {usage}')
    name = names[0]
    if name not in accepted_names(topic):
        raise ProtocolError(400, f'type {show(name)} does not fit {topic.name} '
                                 f'({TABLE_NAME[topic.kind]}; accepted: '
                                 f'{", ".join(sorted(accepted_names(topic)))})')
    values = [v for _, v in pairs]
    if len(values) > 1:
        raise ProtocolError(400, _keys_only(values, topic) if topic.kind == DICTIONARY else
                            f'one value expected, got {len(values)}: {usage}')
    return name, decode_value(topic, name, values[0])


def _example(topic: Topic) -> str:
    if topic.name == c.ADD_REQUEST:
        return (f'{topic.name}?Dictionary={{"houseNumber": 1, "delivery_time": 1, '
                f'"deadline": 500, "locationX": 575, "locationY": 265}}')
    return {FLOAT64: f'{topic.name}?Float64=3.5', STRING: f'{topic.name}?String=EDF',
            LIST: f'{topic.name}?List=[]',
            DICTIONARY: f'{topic.name}?Dictionary={{"id": 3}}'}[topic.kind]


def _keys_only(values: list[str], topic: Topic) -> str:
    return (f'{topic.name} got only the keys of a dictionary ({show(", ".join(values))}): the HTTP '
            f'client sends a dict given un-encoded as its keys alone. JSON-encode it first '
            f'(json.dumps), e.g. POST {_example(topic)}')


def _json(text: str, strict: bool = False) -> Any:
    """``text`` decoded as JSON, or _NOT_JSON. ``strict``: an object with a key twice is an
    error (which of the two did the sender mean?), raised as ProtocolError."""
    try:
        return json.loads(text, object_pairs_hook=_unique_keys if strict else None)
    except (ValueError, RecursionError):   # ValueError: also an integer of > 4300 digits
        return _NOT_JSON


def _unique_keys(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in pairs:
        if k in out:
            raise _DuplicateKeyError(k)
        out[k] = v
    return out


class _DuplicateKeyError(ValueError):
    pass


_NOT_JSON = object()


def _posted_json(text: str) -> Any:
    try:
        return _json(text, strict=True)
    except _DuplicateKeyError as exc:
        raise ProtocolError(400, f'the dictionary has the key {show(exc.args[0])} more than '
                                 f'once') from None


def _finite(v: Any) -> float | None:
    """``v`` as a finite float, or None (bools, non-numbers, NaN, infinities, and integers
    too large for a float are all None)."""
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        return None
    try:
        x = float(v)
    except OverflowError:
        return None
    return x if math.isfinite(x) else None


def decode_value(topic: Topic, name: str, text: str) -> Any:
    """One posted value, raw or JSON-encoded, as the topic's kind wants it."""
    if topic.kind == FLOAT64:
        return _float(topic, text)
    if topic.kind == STRING:
        data = _json(text)
        s = data if isinstance(data, str) else text
        return s
    if topic.kind == DICTIONARY:
        data = _posted_json(text)
        if isinstance(data, dict):
            return data
        numeric = isinstance(data, (int, float)) and not isinstance(data, bool)
        if (name in NUMBER_NAMES or numeric) and topic.name in (c.PICKUP, c.DELIVERED):
            return {'id': package_id(data if data is not _NOT_JSON else text)}
        if data is _NOT_JSON and re.match(r'^[A-Za-z_][A-Za-z0-9_]*$', text.strip()):
            raise ProtocolError(400, _keys_only([text], topic))
        raise ProtocolError(400, f'{topic.name} takes a JSON-encoded dictionary, got '
                                 f'{show(text)}: POST {_example(topic)}')
    raise ProtocolError(405, f'{topic.name} cannot be published to')


def _float(topic: Topic, text: str) -> float:
    data = _json(text)
    if isinstance(data, str):
        data = _json(data)           # a JSON-encoded string holding the number
    if isinstance(data, bool) or not isinstance(data, (int, float)):
        raise ProtocolError(400, f'{topic.name} takes a number, got {show(text)}')
    x = _finite(data)
    if x is None:
        raise ProtocolError(400, f'{topic.name} takes a finite number, got {show(text)}')
    return x


def package_id(value: Any) -> int:
    """A package id from a posted value: an integer 0..2^32-1 (3, 3.0 or "3"; ASCII digits
    only: '٣'.isdigit() and '²'.isdigit() are true too)."""
    if isinstance(value, str) and _DIGITS.match(value.strip()):
        value = int(value.strip())
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ProtocolError(400, f'a package id is an integer, got {show(value)}')
    if isinstance(value, float) and not value.is_integer():
        raise ProtocolError(400, f'a package id is an integer, got {show(value)}')
    pid = int(value)
    if not 0 <= pid <= MAX_ID:
        raise ProtocolError(400, f'package id {show(pid)} is out of range 0..{MAX_ID}')
    return pid


_DIGITS = re.compile(r'^[0-9]{1,20}$')


def algorithm_name(value: str) -> str:
    """FCFS or EDF from a posted /algorithm value ('FIFO' means FCFS)."""
    name, problem = parse_algorithm(str(value))
    if problem is not None:
        raise ProtocolError(400, f'unknown algorithm {show(value)} ({problem})')
    return name


def _field(d: dict[str, Any], key: str, default: float | None = None) -> float:
    if key not in d or d[key] is None:
        if default is None:
            raise ProtocolError(400, f'the dictionary has no {key!r} (keys: '
                                     f'{", ".join(ADD_REQUIRED)} required, locationX, '
                                     f'locationY optional)')
        return default
    v = d[key]
    if isinstance(v, str):
        parsed = _json(v)
        v = parsed if parsed is not _NOT_JSON else v
    x = _finite(v)
    if x is None:
        raise ProtocolError(400, f'{key!r} must be a finite number, got {show(d[key])}')
    return x


def add_request_fields(d: dict[str, Any]) -> dict[str, Any]:
    """/addRequest's Dictionary as PackageRequest fields (the simulator assigns the id)."""
    house = _field(d, 'houseNumber')
    if not house.is_integer() or not 0 <= house <= MAX_ID:
        raise ProtocolError(400, f"'houseNumber' must be a house number, "
                                 f"got {show(d['houseNumber'])}")
    return {'house_number': int(house), 'delivery_time': _field(d, 'delivery_time'),
            'deadline': _field(d, 'deadline'), 'location_x': _field(d, 'locationX', 0.0),
            'location_y': _field(d, 'locationY', 0.0)}


def report_id(d: dict[str, Any], topic: str) -> int:
    """The package id of a /pickup or /delivered Dictionary (a whole queue entry will do)."""
    if 'id' not in d:
        raise ProtocolError(400, f'{topic} needs the package id: {{"id": 3}} (got keys '
                                 f'{show(", ".join(map(str, d))) if d else "none"})')
    return package_id(d['id'])


def report_time(d: dict[str, Any], default: float) -> float:
    """The optional 'time' of a /pickup or /delivered Dictionary: absent or null means
    ``default`` (now); otherwise seconds in 0..MAX_REPORT_TIME_S (a raw or JSON-encoded
    number), anything else is refused rather than silently replaced."""
    if d.get('time') is None:
        return default
    t = d['time']
    if isinstance(t, str):
        parsed = _json(t)
        t = parsed if parsed is not _NOT_JSON else t
    x = _finite(t)
    if x is None or not 0.0 <= x <= MAX_REPORT_TIME_S:
        raise ProtocolError(400, f"'time' must be a number of seconds in "
                                 f"0..{MAX_REPORT_TIME_S:g} (or left out: now), "
                                 f"got {show(d['time'])}")
    return x


# --- decoding GET replies (the bridge's side) ---------------------------------------------
def value_of(reply_json: Any, kind: str, preferred: str | None = None) -> Any:
    """The value in a GET reply: under ``preferred`` (the table's name) or any alias.

    Raises ValueError when the reply holds no known key.
    """
    if not isinstance(reply_json, dict):
        raise ValueError(f'the reply is not a JSON object: {str(reply_json)[:80]!r}')
    for name in ((preferred,) if preferred else ()) + ALIASES[kind]:
        if name in reply_json:
            return reply_json[name]
    if kind == FLOAT64:
        for name in NUMBER_NAMES:
            if name in reply_json:
                return reply_json[name]
    raise ValueError(f'no {"/".join(ALIASES[kind])} key in the reply (keys: '
                     f'{", ".join(map(str, list(reply_json)[:8]))})')


def float_value(value: Any) -> float:
    """A Float64 reading: a finite number (a numeric string will do)."""
    if isinstance(value, str):
        # float() also reads '３.５', '٣' and '1_000': a number on the wire is ASCII.
        if not value.isascii() or '_' in value:
            raise ValueError(f'not a number: {value[:40]!r}')
        try:
            value = float(value)
        except ValueError:
            raise ValueError(f'not a number: {value[:40]!r}') from None
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ValueError(f'not a number: {str(value)[:40]!r}')
    try:
        x = float(value)
    except OverflowError:
        raise ValueError('not finite: an integer too large for a float') from None
    if not math.isfinite(x):
        raise ValueError(f'not finite: {x!r}')
    return x


def queue_value(value: Any, houses: dict[int, tuple[float, float]]) -> list[dict[str, Any]]:
    """A /request reading: each entry as PackageRequest fields; any bad entry fails it all.

    A missing location is filled in from ``houses`` (house number -> (x, y)).
    """
    if isinstance(value, str):
        parsed = _json(value)
        value = parsed if parsed is not _NOT_JSON else value
    if not isinstance(value, list):
        raise ValueError(f'the queue is not a list: {str(value)[:60]!r}')
    out = []
    for i, entry in enumerate(value):
        if isinstance(entry, str):
            parsed = _json(entry)
            entry = parsed if parsed is not _NOT_JSON else entry
        if not isinstance(entry, dict):
            raise ValueError(f'queue entry {i} is not a dictionary: {str(entry)[:60]!r}')
        try:
            pid = package_id(entry.get('id'))
            fields = add_request_fields(entry)
        except ProtocolError as exc:
            raise ValueError(f'queue entry {i}: {exc.reason}') from None
        if fields['location_x'] == 0.0 and fields['location_y'] == 0.0 and \
                fields['house_number'] in houses:
            fields['location_x'], fields['location_y'] = houses[fields['house_number']]
        out.append({'id': pid, **fields})
    return out


def algorithm_value(value: Any) -> str:
    """An /algorithm reading: FCFS or EDF."""
    if not isinstance(value, str):
        raise ValueError(f'not a string: {str(value)[:40]!r}')
    try:
        return algorithm_name(value)
    except ProtocolError as exc:
        raise ValueError(exc.reason) from None


def post_value(kind: str, value: Any) -> str:
    """The text a client posts for a value of ``kind`` (dictionaries JSON-encoded)."""
    if kind == FLOAT64:
        return repr(float(value))
    if kind == DICTIONARY:
        return json.dumps(plain(value), allow_nan=False, separators=(',', ':'))
    return str(value)
