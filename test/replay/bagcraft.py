"""Bags crafted for the reader's tests with rosbags' Writer (a writer independent of the
recorder's code), following docs/recording.md's contract: a simulator's record (an offline
run's results, which equal the lockstep simulator's) and the streams a recorder would have
heard beside it, which each test can spoil before the bag is written."""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from functools import cache
from pathlib import Path
from typing import Any

from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore

from apds_ros2 import constants as c
from apds_ros2.ecs.results import results_json
from apds_ros2.replay import topics as tp

ROOT = Path(__file__).resolve().parents[2]
# world event kinds -> SimEvent's KIND_* (apds_ros2/ecs/node.py _KINDS)
KINDS = {'arrived': 0, 'picked_up': 1, 'delivered': 2, 'refused': 3, 'off_track': 4,
         'back_on_track': 5, 'algorithm': 6, 'lost': 4}
REQUEST_EVERY = 10                  # steps: the queue is also sent every request_period


@cache
def typestore() -> Typestore:
    """Jazzy's types, and ours from the repository's .msg files."""
    store = get_typestore(Stores.ROS2_JAZZY)
    types: dict[str, Any] = {}
    for path in sorted((ROOT / 'apds_interfaces' / 'msg').glob('*.msg')):
        types.update(get_types_from_msg(path.read_text(), f'apds_interfaces/msg/{path.stem}'))
    store.register(types)
    return store


def make(msgtype: str, **fields: Any) -> Any:
    return typestore().types[msgtype](**fields)


def serialize(msg: Any, msgtype: str) -> bytes:
    return bytes(typestore().serialize_cdr(msg, msgtype))


@dataclass
class Recording:
    """What a bag will hold: per topic its type and (stamp ns, CDR bytes) in order."""

    record: dict[str, Any]
    types: dict[str, str] = field(default_factory=dict)
    messages: dict[str, list[tuple[int, Any]]] = field(default_factory=dict)
    custom: dict[str, str] = field(default_factory=dict)

    def add(self, topic: str, msgtype: str, stamp: int, msg: Any) -> None:
        self.types.setdefault(topic, msgtype)
        self.messages.setdefault(topic, []).append((stamp, serialize(msg, msgtype)))

    def copy(self) -> Recording:
        return Recording(json.loads(json.dumps(self.record)), dict(self.types),
                         {t: list(m) for t, m in self.messages.items()}, dict(self.custom))

    def drop(self, topic: str) -> None:
        del self.types[topic], self.messages[topic]


def _waiting(record: dict[str, Any], t: float) -> list[dict[str, Any]]:
    return [p for p in record['packages'] if p['arrival'] <= t
            and (p['dropped_off'] is None or p['dropped_off'] > t)]


def queue(time: float, packages: list[dict[str, Any]]) -> Any:
    """A /request message holding the record's ``packages``."""
    return make(tp.PACKAGE_QUEUE, time=time, packages=[make(
        'apds_interfaces/msg/PackageRequest', id=p['id'], house_number=p['house'],
        location_x=p['location_x'], location_y=p['location_y'],
        delivery_time=p['delivery_time'], deadline=p['deadline'], arrival_time=p['arrival'])
        for p in packages])


def recording_of(record: dict[str, Any], algorithm: str,
                 graph: dict[str, Any] | None = None) -> Recording:
    """The streams of a lockstep run whose record is ``record``, as heard from step 0, each
    stamped with the /clock of the step before (the simulator sends /clock after the poses)."""
    rec = Recording(record)
    ns = [round(row[0] * 1e9) for row in record['trace']]
    cols = record['trace_columns']
    sent = None
    for k, row in enumerate(record['trace']):
        stamp = ns[k - 1] if k else 0
        waiting = _waiting(record, row[0])
        if waiting != sent or k % REQUEST_EVERY == 0:
            sent = waiting
            rec.add(c.REQUEST, tp.PACKAGE_QUEUE, stamp, queue(row[0], waiting))
        for topic, column in tp.POSES.items():
            rec.add(topic, tp.FLOAT64, stamp, make(tp.FLOAT64, data=row[cols.index(column)]))
        sec, nsec = divmod(ns[k], 1_000_000_000)
        rec.add(c.CLOCK, tp.TYPES[c.CLOCK], stamp, make(
            tp.TYPES[c.CLOCK], clock=make('builtin_interfaces/msg/Time', sec=sec, nanosec=nsec)))
    rec.types.setdefault(c.EVENTS, tp.SIM_EVENT)
    rec.messages.setdefault(c.EVENTS, [])
    for e in record['events']:
        rec.add(c.EVENTS, tp.SIM_EVENT, round(e['time'] * 1e9), make(
            tp.SIM_EVENT, kind=KINDS[e['kind']], package_id=e['package_id'], topic=e['topic'],
            reason=e['reason'], detail=e['detail'], time=e['time'],
            vehicle=e.get('vehicle', 0)))
    end = record['end'] or {'reason': 'stopped', 'time': record['time']}
    rec.add(c.RESULTS, tp.RUN_RESULTS, ns[-1], make(
        tp.RUN_RESULTS, time=record['time'], reason=end['reason'],
        results_json=results_json(record)))
    rec.custom = {
        'apds.format': '1',
        'apds.graph': '' if graph is None else json.dumps(graph, indent=1, sort_keys=True),
        'apds.run': json.dumps({'mode': record['mode'], 'scenario': record['scenario'],
                                'algorithm': algorithm, 'controller': 'spec',
                                'direction_rule': 'expected_time', 'turn_clock': 'state',
                                'real_time_factor': 2.0}),
        'apds.recorder': json.dumps({'dropped': 0, 'stopped': None}),
    }
    return rec


def write(rec: Recording, path: Path) -> Path:
    """The recording as a rosbag2 v9 MCAP bag at ``path`` (messages in stamp order)."""
    store = typestore()
    writer = Writer(path, version=9, storage_plugin=StoragePlugin.MCAP)
    for key, value in rec.custom.items():
        writer.set_custom_data(key, value)
    order = []
    with writer:
        conns = {topic: writer.add_connection(topic, msgtype, typestore=store)
                 for topic, msgtype in rec.types.items()}
        for topic, items in rec.messages.items():
            order += [(stamp, i, topic, msg) for i, (stamp, msg) in enumerate(items)]
        for stamp, _, topic, msg in sorted(order, key=lambda m: (m[0], m[2], m[1])):
            writer.write(conns[topic], stamp, msg)
    return path
