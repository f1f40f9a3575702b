"""Several vehicles on the ros_shim endpoint, as pure functions (no ROS, no I/O).

The course's later shim names vehicle k's topics ``/k/<topic>``; the unprefixed ones are
vehicle 1's. With one vehicle everything is ``protocol``'s (``/1/`` only, ``/2/`` refused), so
the endpoint of the course's one AGV is unchanged; with N vehicles ``/1/`` to ``/N/`` are
served and anything else under a number is refused naming the vehicles there are.

A request's vehicle is ``0`` when its path does not say (a shared topic, or an unprefixed
vehicle topic: vehicle 1's), as a PickupRequest's ``vehicle`` 0 means the course's one AGV.
"""

from __future__ import annotations

import re
from typing import Any

from apds_ros2 import constants as c
from apds_ros2.shim import protocol as p

_PREFIXED = re.compile(r'^/([0-9]+)(/.*)$')
_NAME = re.compile(r'^/[A-Za-z0-9_]+(/[A-Za-z0-9_]+)*$')     # protocol's topic name rule
VEHICLE_TOPICS = tuple(name for name, t in p.TOPICS.items() if t.vehicle)


def key(name: str, vehicle: int) -> str:
    """Where vehicle ``vehicle``'s value of topic ``name`` is kept and served: the name itself
    for vehicle 1 and for a path that does not say (0), ``/k<name>`` for vehicle k >= 2."""
    return name if vehicle <= 1 else f'/{vehicle}{name}'


def served(count: int) -> list[tuple[str, p.Topic, int]]:
    """(key, topic, vehicle) of every value the endpoint keeps for ``count`` vehicles: the
    shared topics and vehicle 1's under their names, the others' under /k/."""
    out = [(name, t, 0) for name, t in p.TOPICS.items()]
    out += [(key(name, k), p.TOPICS[name], k) for k in range(2, count + 1)
            for name in VEHICLE_TOPICS]
    return out


def ros_topic(name: str, vehicle: int, count: int) -> str:
    """The ROS name of vehicle ``vehicle``'s topic ``name``: the course's names with one
    vehicle, ``/agv<k>/<name>`` for a fleet's per-vehicle topics (``constants.VEHICLE_TOPICS``;
    /pickup and /delivered are shared and carry the vehicle in the message)."""
    if count <= 1 or name not in c.VEHICLE_TOPICS:
        return name
    return c.for_vehicle(name, max(1, vehicle))


def topic_table(count: int) -> dict[str, str]:
    """``GET /``: protocol's table (vehicle topics also under /1/), and /2/ .. /N/ too."""
    table = p.topic_table()
    for k in range(2, count + 1):
        for name in VEHICLE_TOPICS:
            table[f'/{k}{name}'] = p.TABLE_NAME[p.TOPICS[name].kind]
    return table


def _vehicles(count: int) -> str:
    return 'one vehicle, /1/' if count <= 1 else f'{count} vehicles, /1/ to /{count}/'


def resolve(path: str, count: int) -> tuple[p.Topic, int]:
    """(topic, vehicle) a request path names among ``count`` vehicles: '/2/AGVxVelocity' is
    vehicle 2's '/AGVxVelocity', '/AGVxVelocity' vehicle 1's (vehicle 0: the path does not
    say). Raises ProtocolError: 400 for what is no topic name, 404 for an unknown topic or
    a vehicle this simulator does not have (the reason naming those it has)."""
    name = path.rstrip('/') or '/'
    m = _PREFIXED.match(name)
    if count <= 1 or m is None or not _NAME.match(name):
        topic = p.resolve_topic(path)             # one vehicle: exactly protocol's rules
        k = int(m.group(1)) if m is not None and topic.vehicle else 0
        return topic, k
    digits, base = m.groups()
    k = int(digits) if len(digits) <= 3 and digits[0] != '0' else 0
    if not 1 <= k <= count:
        raise p.ProtocolError(404, f'{name[:p.SHOWN]}: this simulator has {_vehicles(count)}')
    return p.resolve_topic(p.VEHICLE_PREFIX.rstrip('/') + base), k


def report_vehicle(d: dict[str, Any], said: int, count: int, topic: str) -> int:
    """The vehicle (1..count) a /pickup or /delivered Dictionary is for: the path's
    (``said``, /k/pickup), else its optional 'vehicle' key (absent or null: vehicle 1). A
    'vehicle' that is no integer 1..count, or that contradicts the path, is refused (400)."""
    if d.get('vehicle') is None:
        return said or 1
    v = d['vehicle']
    if isinstance(v, str) and re.match(r'^[0-9]{1,3}$', v.strip()):
        v = int(v.strip())
    if isinstance(v, float) and v.is_integer() and abs(v) < 1e3:
        v = int(v)
    if isinstance(v, bool) or not isinstance(v, int) or not 1 <= v <= count:
        raise p.ProtocolError(400, f"'vehicle' must be an integer 1..{count} (this simulator "
                                   f'has {_vehicles(count)}), got {p.show(d["vehicle"])}')
    if said and v != said:
        raise p.ProtocolError(400, f"/{said}{topic} is vehicle {said}'s, but the "
                                   f"dictionary says 'vehicle': {v}")
    return v
