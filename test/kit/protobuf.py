"""A minimal protobuf reader for the tests, independent of the code that wrote the messages:
it decodes a message by the schema its sender advertised (a FileDescriptorSet, as the
Foxglove WebSocket protocol sends for a protobuf channel), field numbers from that schema and
the wire format from the protobuf encoding spec. Enough for foxglove.SceneUpdate: scalars,
strings, nested and repeated messages, packed repeated numbers."""

from __future__ import annotations

import struct
from typing import Any

# descriptor.proto's field numbers (FileDescriptorSet, FileDescriptorProto, DescriptorProto,
# FieldDescriptorProto) and its field types.
DOUBLE, FLOAT, INT64, UINT64, INT32, FIXED64, FIXED32, BOOL, STRING = range(1, 10)
MESSAGE, BYTES, UINT32, ENUM = 11, 12, 13, 14
REPEATED = 3


def _varint(buf: bytes, i: int) -> tuple[int, int]:
    value = shift = 0
    while True:
        b = buf[i]
        i += 1
        value |= (b & 0x7F) << shift
        shift += 7
        if not b & 0x80:
            return value, i


def wire_fields(buf: bytes) -> list[tuple[int, int, Any]]:
    """(field number, wire type, raw value) of every field of one message, in order."""
    out, i = [], 0
    while i < len(buf):
        key, i = _varint(buf, i)
        number, wire = key >> 3, key & 7
        if wire == 0:
            value, i = _varint(buf, i)
        elif wire == 1:
            value, i = buf[i:i + 8], i + 8
        elif wire == 2:
            n, i = _varint(buf, i)
            value, i = buf[i:i + n], i + n
        elif wire == 5:
            value, i = buf[i:i + 4], i + 4
        else:
            raise ValueError(f'unsupported wire type {wire}')
        out.append((number, wire, value))
    return out


def _strings(buf: bytes, number: int) -> list[bytes]:
    return [v for n, w, v in wire_fields(buf) if n == number and w == 2]


def _text(buf: bytes, number: int) -> str:
    values = [v for n, w, v in wire_fields(buf) if n == number]
    return values[-1].decode() if values and isinstance(values[-1], bytes) else ''


def _int(buf: bytes, number: int) -> int:
    values = [v for n, w, v in wire_fields(buf) if n == number and w == 0]
    return values[-1] if values else 0


def schema_messages(descriptor_set: bytes) -> dict[str, dict[int, tuple[str, int, int, str]]]:
    """Full message name -> {field number: (name, type, label, type name)} of every message
    in a serialized FileDescriptorSet."""
    messages: dict[str, dict[int, tuple[str, int, int, str]]] = {}

    def walk(desc: bytes, prefix: str) -> None:
        name = f'{prefix}.{_text(desc, 1)}'.lstrip('.')
        messages[name] = {_int(f, 3): (_text(f, 1), _int(f, 5), _int(f, 4),
                                       _text(f, 6).lstrip('.')) for f in _strings(desc, 2)}
        for nested in _strings(desc, 3):
            walk(nested, name)

    for file in _strings(descriptor_set, 1):
        for desc in _strings(file, 4):
            walk(desc, _text(file, 2))
    return messages


def _scalar(kind: int, wire: int, raw: Any) -> Any:
    if kind == DOUBLE:
        return struct.unpack('<d', raw)[0]
    if kind == FLOAT:
        return struct.unpack('<f', raw)[0]
    if kind == FIXED32:
        return struct.unpack('<I', raw)[0]
    if kind == FIXED64:
        return struct.unpack('<Q', raw)[0]
    if kind == BOOL:
        return bool(raw)
    if kind == STRING:
        return raw.decode()
    if kind == BYTES:
        return bytes(raw)
    return raw            # varints: ints and enums


def _packed(kind: int, raw: bytes) -> list[Any]:
    if kind in (DOUBLE, FIXED64):
        return [_scalar(kind, 1, raw[i:i + 8]) for i in range(0, len(raw), 8)]
    if kind in (FLOAT, FIXED32):
        return [_scalar(kind, 5, raw[i:i + 4]) for i in range(0, len(raw), 4)]
    out, i = [], 0
    while i < len(raw):
        v, i = _varint(raw, i)
        out.append(v)
    return out


def decode(messages: dict[str, dict], name: str, buf: bytes) -> dict[str, Any]:
    """Message ``name`` from ``buf`` as a dict of the fields present (repeated: lists)."""
    fields = messages[name]
    out: dict[str, Any] = {}
    for number, wire, raw in wire_fields(buf):
        if number not in fields:
            continue
        fname, kind, label, type_name = fields[number]
        if kind == MESSAGE:
            values = [decode(messages, type_name, raw)]
        elif wire == 2 and kind not in (STRING, BYTES):
            values = _packed(kind, raw)
        else:
            values = [_scalar(kind, wire, raw)]
        if label == REPEATED:
            out.setdefault(fname, []).extend(values)
        else:
            out[fname] = values[-1]
    return out
