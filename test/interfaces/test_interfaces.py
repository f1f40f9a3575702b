"""apds_interfaces over real rclpy and DDS: every message type published and received with
every field set, every service type called with a full request and answered with a full
response, and every type (messages, requests, responses, service events) kept field for field
by CDR serialisation. Types are discovered from apds_interfaces/msg/*.msg and srv/*.srv, so a
new type is covered without touching this file."""

from __future__ import annotations

import array
import functools
import importlib
from pathlib import Path

import numpy as np
import pytest
import rclpy
from kit import waits as kit_waits
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message, serialize_message
from rosidl_parser.definition import (
    AbstractSequence,
    AbstractString,
    AbstractWString,
    Array,
    BasicType,
    BoundedSequence,
    NamespacedType,
)

import apds_interfaces.msg as msg_module
import apds_interfaces.srv as srv_module

ROOT = Path(__file__).resolve().parents[2]
MSG_NAMES = sorted(p.stem for p in (ROOT / 'apds_interfaces' / 'msg').glob('*.msg'))
SRV_NAMES = sorted(p.stem for p in (ROOT / 'apds_interfaces' / 'srv').glob('*.srv'))
WAIT_S = 5.0
QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=5,
                 reliability=ReliabilityPolicy.RELIABLE,
                 durability=DurabilityPolicy.TRANSIENT_LOCAL)


# --- building fully populated messages ------------------------------------------------------
def fields_of(msg_type) -> list[tuple[str, object]]:
    """(field name, rosidl type) pairs, in declaration order."""
    names = list(msg_type.get_fields_and_field_types())
    slots = list(msg_type.SLOT_TYPES)
    assert len(names) == len(slots), msg_type
    return list(zip(names, slots, strict=True))


def message_class(t: NamespacedType):
    module = importlib.import_module('.'.join(t.namespaces))
    return getattr(module, t.name)


_INTS = {
    'int8': lambda k: -1 - k % 100,
    'uint8': lambda k: 200 + k % 50,
    'int16': lambda k: -30_000 + k,
    'uint16': lambda k: 60_000 + k % 5000,
    'int32': lambda k: -2_000_000_000 + k,
    'uint32': lambda k: 4_000_000_000 + k,
    'int64': lambda k: -(2 ** 62) - k,
    'uint64': lambda k: 2 ** 63 + k,
    'short': lambda k: -30_000 + k,
    'unsigned short': lambda k: 60_000 + k % 5000,
    'long': lambda k: -2_000_000_000 + k,
    'unsigned long': lambda k: 4_000_000_000 + k,
    'long long': lambda k: -(2 ** 62) - k,
    'unsigned long long': lambda k: 2 ** 63 + k,
}


class Builder:
    """Non-default values, different for every field and element (a running counter)."""

    def __init__(self) -> None:
        self.k = 0

    def next(self) -> int:
        self.k += 1
        return self.k

    def value(self, t):
        if isinstance(t, BasicType):
            return self.basic(t.typename)
        if isinstance(t, AbstractWString | AbstractString):
            k = self.next()
            text = f'Zustellung ✓ 日本 🚚 ünïcødé #{k}'
            limit = getattr(t, 'maximum_size', None)
            return text[:limit] if limit else text
        if isinstance(t, NamespacedType):
            return self.message(message_class(t))
        if isinstance(t, Array):
            return [self.value(t.value_type) for _ in range(t.size)]
        if isinstance(t, AbstractSequence):
            n = 3
            if isinstance(t, BoundedSequence):
                n = min(n, t.maximum_size)
            return [self.value(t.value_type) for _ in range(n)]
        raise TypeError(f'no value for {t!r}')

    def basic(self, typename: str):
        k = self.next()
        if typename == 'boolean':
            return True
        if typename == 'octet':
            return bytes([1 + k % 255])
        if typename in ('char', 'wchar'):
            return chr(ord('A') + k % 26)
        if typename == 'float':
            return (-1) ** k * (k + 0.75)           # exact in float32
        if typename in ('double', 'long double'):
            return (-1) ** k * (k * 1234.5678 + 0.1)
        return _INTS[typename](k)

    def message(self, msg_type):
        msg = msg_type()
        for name, t in fields_of(msg_type):
            setattr(msg, name, self.value(t))
        return msg


def full(msg_type):
    return Builder().message(msg_type)


def normalised(v):
    """Plain lists for array.array (sequences) and numpy arrays (fixed-size arrays)."""
    return v.tolist() if isinstance(v, array.array | np.ndarray) else v


def assert_same_fields(got, sent) -> None:
    assert type(got) is type(sent)
    for name, _ in fields_of(type(sent)):
        assert normalised(getattr(got, name)) == normalised(getattr(sent, name)), name
    assert got == sent


def assert_fully_populated(msg) -> None:
    default = type(msg)()
    for name, t in fields_of(type(msg)):
        value = getattr(msg, name)
        assert normalised(value) != normalised(getattr(default, name)), f'{name} left default'
        if isinstance(t, AbstractSequence):
            expected = min(3, t.maximum_size) if isinstance(t, BoundedSequence) else 3
            assert len(value) == expected, name
        if isinstance(t, NamespacedType):
            assert_fully_populated(value)


def msg_type(name: str):
    return getattr(msg_module, name)


def srv_type(name: str):
    return getattr(srv_module, name)


# --- discovery --------------------------------------------------------------------------------
@pytest.mark.unit
def test_every_interface_file_is_built_and_discovered():
    assert len(MSG_NAMES) >= 13
    assert len(SRV_NAMES) >= 4
    exported_msgs = {n for n in dir(msg_module) if not n.startswith('_')
                     and hasattr(getattr(msg_module, n), 'get_fields_and_field_types')}
    assert exported_msgs == set(MSG_NAMES)
    exported_srvs = {n for n in dir(srv_module) if not n.startswith('_')
                     and hasattr(getattr(srv_module, n), 'Request')}
    assert exported_srvs == set(SRV_NAMES)


ALL_SERIALISABLE = (
    [(n, lambda n=n: msg_type(n)) for n in MSG_NAMES]
    + [(f'{n}.{part}', lambda n=n, part=part: getattr(srv_type(n), part))
       for n in SRV_NAMES for part in ('Request', 'Response', 'Event')])


@pytest.mark.unit
@pytest.mark.parametrize('get_type', [g for _, g in ALL_SERIALISABLE],
                         ids=[n for n, _ in ALL_SERIALISABLE])
def test_builder_populates_every_field(get_type):
    assert_fully_populated(full(get_type()))


# --- serialisation without DDS ---------------------------------------------------------------
@pytest.mark.unit
@pytest.mark.parametrize('get_type', [g for _, g in ALL_SERIALISABLE],
                         ids=[n for n, _ in ALL_SERIALISABLE])
def test_serialisation_round_trip_keeps_every_field(get_type):
    t = get_type()
    sent = full(t)
    data = serialize_message(sent)
    assert isinstance(data, bytes)
    got = deserialize_message(data, t)
    assert_same_fields(got, sent)
    if fields_of(t):
        assert data != serialize_message(t())
        assert got != t()


# --- publish / subscribe over DDS ------------------------------------------------------------
wait_until = functools.partial(kit_waits.wait_until, timeout=WAIT_S)


@pytest.mark.graph
@pytest.mark.parametrize('name', MSG_NAMES)
def test_message_over_dds(name, context, spinning):
    t = msg_type(name)
    topic = f'/test_interfaces/{name.lower()}'
    pub_node = rclpy.create_node(f'iface_pub_{name.lower()}', context=context)
    sub_node = rclpy.create_node(f'iface_sub_{name.lower()}', context=context)
    received = []
    pub = pub_node.create_publisher(t, topic, QOS)
    sub_node.create_subscription(t, topic, received.append, QOS)
    spinning.add(pub_node, sub_node)
    try:
        assert wait_until(lambda: pub.get_subscription_count() >= 1), 'no match'
        sent = full(t)
        pub.publish(sent)
        assert wait_until(lambda: len(received) >= 1), f'{name} not received in {WAIT_S} s'
        assert len(received) == 1
        assert_same_fields(received[0], sent)
    finally:
        pub_node.destroy_node()
        sub_node.destroy_node()


# --- services over DDS ------------------------------------------------------------------------
@pytest.mark.graph
@pytest.mark.parametrize('name', SRV_NAMES)
def test_service_over_dds(name, context, spinning):
    t = srv_type(name)
    service = f'/test_interfaces/{name.lower()}'
    server = rclpy.create_node(f'iface_server_{name.lower()}', context=context)
    client_node = rclpy.create_node(f'iface_client_{name.lower()}', context=context)
    request, response = full(t.Request), full(t.Response)
    seen = []

    def serve(req, resp):
        seen.append(req)
        return response

    server.create_service(t, service, serve)
    client = client_node.create_client(t, service)
    spinning.add(server, client_node)
    try:
        assert client.wait_for_service(timeout_sec=WAIT_S), f'{service} not found'
        future = client.call_async(request)
        assert wait_until(future.done), f'{name}: no response in {WAIT_S} s'
        assert len(seen) == 1
        assert_same_fields(seen[0], request)
        assert_same_fields(future.result(), response)
    finally:
        server.destroy_node()
        client_node.destroy_node()
