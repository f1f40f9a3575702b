"""A rosbag2 bag folder opened for reading: its metadata.yaml (rosbag2 bagfile information,
version 9, PyYAML) and its one MCAP file (the ``mcap`` library's reader, every message decoded
by ``mcap_ros2`` with the definition stored in the bag, so that no ROS install is needed).

Everything that makes a folder not a readable bag is a ``BagError`` naming the bag and the
problem: no metadata.yaml, metadata that does not parse or is another version or storage, a
missing MCAP file, one cut short (the reader raises, its summary is missing), or message counts
that differ from what metadata.yaml says the recording wrote.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

VERSION = 9                          # rosbag2 bagfile information of Jazzy
STORAGE = 'mcap'
PROFILE = 'ros2'                     # the MCAP header's profile rosbag2 writes
SCHEMA_ENCODING = 'ros2msg'
MESSAGE_ENCODING = 'cdr'


class BagError(ValueError):
    """A bag the report refuses; the text names the bag and what is wrong with it."""


@dataclass(frozen=True)
class Message:
    """One recorded message: its timestamp (ns of simulation time) and the decoded message."""

    stamp: int
    msg: Any


@dataclass
class Bag:
    """A bag whose metadata and MCAP summary were read and found consistent."""

    path: Path
    info: dict[str, Any]              # rosbag2_bagfile_information
    types: dict[str, str]             # topic -> 'pkg/msg/Type'
    counts: dict[str, int]            # topic -> messages, as metadata.yaml says
    custom: dict[str, str]            # custom_data
    storage: Path                     # the MCAP file

    def fail(self, problem: str) -> BagError:
        return BagError(f'{self.path}: {problem}')

    def read(self, topics: Iterable[str]) -> dict[str, list[Message]]:
        """The messages of ``topics``, decoded, each topic's in the order they were written.
        Every message of the file is read (and counted): a count short of metadata.yaml's,
        or a chunk that does not read, is a BagError."""
        from mcap.reader import make_reader
        from mcap_ros2.decoder import DecoderFactory
        wanted = set(topics)
        out: dict[str, list[Message]] = {t: [] for t in wanted}
        seen: dict[str, int] = {}
        factory = DecoderFactory()
        try:
            with self.storage.open('rb') as f:
                reader = make_reader(f, validate_crcs=True)
                for schema, channel, record in reader.iter_messages(log_time_order=False):
                    topic = channel.topic
                    seen[topic] = seen.get(topic, 0) + 1
                    if topic in wanted:
                        decode = factory.decoder_for(channel.message_encoding, schema)
                        if decode is None:
                            raise self.fail(f'{topic} has no ROS 2 message definition in the '
                                            'bag (schema encoding, message encoding)')
                        out[topic].append(Message(record.log_time, decode(record.data)))
        except BagError:
            raise
        except Exception as exc:   # whatever a damaged file makes the reader raise
            raise self.fail(f'the MCAP file {self.storage.name} does not read to its end '
                            f'(truncated or damaged: {type(exc).__name__}: {exc})') from exc
        _compare_counts(self, seen, 'reading it through')
        return out


def _compare_counts(bag: Bag, found: Mapping[str, int], how: str) -> None:
    for topic, expected in sorted(bag.counts.items()):
        got = found.get(topic, 0)
        if got != expected:
            short = 'fewer' if got < expected else 'more'
            raise bag.fail(f'{topic} has {got} messages in {bag.storage.name} ({how}), '
                           f'{short} than the {expected} metadata.yaml says were recorded'
                           + (': the file is truncated' if got < expected else ''))
    extra = sorted(set(found) - set(bag.counts))
    if extra:
        raise bag.fail(f'{bag.storage.name} holds {", ".join(extra)}, which metadata.yaml '
                       'does not list')


def _field(bag: Path, mapping: Any, key: str, kind: type | tuple[type, ...],
           where: str = 'rosbag2_bagfile_information') -> Any:
    value = mapping.get(key) if isinstance(mapping, dict) else None
    if not isinstance(value, kind) or (isinstance(value, bool) and kind is int):
        raise BagError(f'{bag}: metadata.yaml: {where}.{key} is missing or not '
                       f'{getattr(kind, "__name__", kind)}')
    return value


def _metadata(path: Path) -> dict[str, Any]:
    meta = path / 'metadata.yaml'
    if not path.is_dir():
        raise BagError(f'{path}: not a bag (a bag is a folder with metadata.yaml and an MCAP '
                       'file)' if path.exists() else f'{path}: no such folder')
    if not meta.is_file():
        raise BagError(f'{path}: not a rosbag2 bag: it has no metadata.yaml')
    try:
        doc = yaml.safe_load(meta.read_text())
    except (OSError, UnicodeDecodeError, yaml.YAMLError) as exc:
        raise BagError(f'{path}: metadata.yaml does not parse: '
                       f'{" ".join(str(exc).split())}') from exc
    info = doc.get('rosbag2_bagfile_information') if isinstance(doc, dict) else None
    if not isinstance(info, dict):
        raise BagError(f'{path}: metadata.yaml is not rosbag2 bagfile information (no '
                       'rosbag2_bagfile_information)')
    version = info.get('version')
    if version != VERSION:
        raise BagError(f'{path}: metadata.yaml is rosbag2 version {version!r}; this reader '
                       f'reads version {VERSION} (Jazzy)')
    storage = info.get('storage_identifier')
    if storage != STORAGE:
        raise BagError(f'{path}: the bag\'s storage is {storage!r}, not {STORAGE!r}')
    if info.get('compression_mode') or info.get('compression_format'):
        raise BagError(f'{path}: the bag is compressed file by file or message by message '
                       f'({info.get("compression_mode")!r}); this reader reads plain MCAP')
    return info


def open_bag(path: str | Path) -> Bag:
    """The bag folder ``path``, its metadata.yaml and its MCAP summary checked."""
    path = Path(path)
    info = _metadata(path)
    files = _field(path, info, 'relative_file_paths', list)
    if len(files) != 1 or not isinstance(files[0], str):
        raise BagError(f'{path}: metadata.yaml names {len(files)} storage files; a bag of a '
                       'run has one MCAP file')
    name = files[0]
    if Path(name).name != name or name in ('', '.', '..'):
        raise BagError(f'{path}: metadata.yaml names the storage file {name!r}, not a file '
                       'in the bag folder')
    types: dict[str, str] = {}
    counts: dict[str, int] = {}
    for i, entry in enumerate(_field(path, info, 'topics_with_message_count', list)):
        where = f'topics_with_message_count[{i}]'
        topic = _field(path, entry, 'topic_metadata', dict, where)
        topic_name = _field(path, topic, 'name', str, where + '.topic_metadata')
        types[topic_name] = _field(path, topic, 'type', str, where + '.topic_metadata')
        fmt = topic.get('serialization_format')
        if fmt != MESSAGE_ENCODING:
            raise BagError(f'{path}: {topic_name} is serialised as {fmt!r}, not '
                           f'{MESSAGE_ENCODING!r}')
        counts[topic_name] = _field(path, entry, 'message_count', int, where)
    custom = info.get('custom_data') or {}
    if not isinstance(custom, dict) or not all(
            isinstance(k, str) and isinstance(v, str) for k, v in custom.items()):
        raise BagError(f'{path}: metadata.yaml: custom_data is not a map of strings')
    bag = Bag(path, info, types, counts, dict(custom), path / name)
    _check_storage(bag)
    return bag


def _check_storage(bag: Bag) -> None:
    """The MCAP file is there, starts as rosbag2's does and ends in a summary whose counts
    are metadata.yaml's (a file cut short has no footer, or no summary)."""
    from mcap.reader import make_reader
    if not bag.storage.is_file():
        raise bag.fail(f'the MCAP file {bag.storage.name} named by metadata.yaml is missing')
    try:
        with bag.storage.open('rb') as f:
            reader = make_reader(f)
            header = reader.get_header()
            summary = reader.get_summary()
    except Exception as exc:   # whatever a damaged file makes the reader raise
        raise bag.fail(f'the MCAP file {bag.storage.name} is truncated or damaged '
                       f'({type(exc).__name__}: {" ".join(str(exc).split())})') from exc
    if header.profile != PROFILE:
        raise bag.fail(f'{bag.storage.name} has the MCAP profile {header.profile!r}, not '
                       f'{PROFILE!r} (not written as rosbag2 writes it)')
    if summary is None or summary.statistics is None:
        raise bag.fail(f'the MCAP file {bag.storage.name} has no summary (the recording did '
                       'not close it: truncated)')
    for schema in summary.schemas.values():
        if schema.encoding != SCHEMA_ENCODING:
            raise bag.fail(f'{schema.name} is defined as {schema.encoding!r}, not '
                           f'{SCHEMA_ENCODING!r}')
    found: dict[str, int] = {}
    for cid, n in summary.statistics.channel_message_counts.items():
        channel = summary.channels.get(cid)
        if channel is None:
            raise bag.fail(f'{bag.storage.name}: its summary counts channel {cid}, which it '
                           'does not define')
        found[channel.topic] = found.get(channel.topic, 0) + n
    for channel in summary.channels.values():
        found.setdefault(channel.topic, 0)
    _compare_counts(bag, {t: n for t, n in found.items() if n or t in bag.counts},
                    "its summary's statistics")
