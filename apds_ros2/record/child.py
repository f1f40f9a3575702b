"""The bag writer's process (``python -m apds_ros2.record.child DATA_FD REPORT_FD``): owns the
rosbags rosbag2 Writer (MCAP storage) and the disk, so that the writing runs on a core of its
own and never takes the interpreter lock from the control loop (writer.py is the caller's
side).

It imports rosbags and nothing of ROS. It reads framed messages from DATA_FD (writer.py's
wire format: a topic, a batch of messages, the close) and answers on REPORT_FD: a write that
failed (the recording stops there, what follows is dropped and counted), then its final
counts when the bag is closed. It exits when DATA_FD reaches its end without a close (the
caller died: no orphan; the MCAP is left without its summary and without metadata.yaml,
nothing that claims to be a whole bag).
"""

from __future__ import annotations

import contextlib
import json
import pickle
import sys
from array import array
from multiprocessing.connection import Connection
from pathlib import Path
from typing import Any

from rosbags.rosbag2 import StoragePlugin, Writer

ROS_DISTRO = 'jazzy'              # metadata.yaml ros_distro, as ros2 bag on Jazzy writes it
ROSBAGS_DISTRO = 'rosbags'        # ... where rosbags writes its own name
# MCAP chunk size: rosbags buffers 1 MiB before it writes a chunk; a chunk is written from
# 256 KiB on, so that a crash loses less and a full disk shows during the run (rosbag2's
# MCAP default is 768 KiB).
CHUNK_BYTES = 256 * 1024

# The wire (both sides): one tag byte, then a pickle (TOPIC, CLOSE) or a packed batch.
TOPIC, BATCH, CLOSE = b'T', b'B', b'C'


def pack_batch(items: list[tuple[int, int, bytes]]) -> bytes:
    """(topic index, stamp ns, CDR bytes) records as one buffer, column by column (no
    per-message Python work beyond the C loops): count, indices, stamps, lengths, data."""
    indices, stamps, datas = zip(*items, strict=True)
    return b''.join((BATCH, array('I', (len(items),)).tobytes(), array('I', indices).tobytes(),
                     array('q', stamps).tobytes(), array('I', map(len, datas)).tobytes(),
                     *datas))


def unpack_batch(buf: bytes) -> tuple[array, array, array, memoryview, int]:
    """pack_batch's columns back: indices, stamps, lengths, the buffer, the data's offset."""
    view = memoryview(buf)
    n = int.from_bytes(view[1:5], sys.byteorder)
    at = 5
    columns = []
    for code in 'IqI':
        column = array(code)
        size = n * column.itemsize
        column.frombytes(view[at:at + size])
        columns.append(column)
        at += size
    return columns[0], columns[1], columns[2], view, at


class _Bag:
    """The Writer and its counts; ``error`` once a write failed."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.writer = Writer(path, version=9, storage_plugin=StoragePlugin.MCAP)
        self.writer.open()
        self.connections: dict[int, Any] = {}
        self.written = 0
        self.dropped = 0
        self.error: str | None = None

    def add(self, index: int, topic: str, msgtype: str, msgdef: str, rihs01: str,
            qos: Any) -> None:
        self.connections[index] = self.writer.add_connection(
            topic, msgtype, msgdef=msgdef, rihs01=rihs01, offered_qos_profiles=[qos])

    def write_batch(self, buf: bytes) -> None:
        indices, stamps, lengths, view, at = unpack_batch(buf)
        if self.error is not None:
            self.dropped += len(indices)
            return
        writer, connections = self.writer, self.connections
        storage, counts = writer.storage, writer.counts
        lo, hi = writer.min_timestamp, writer.max_timestamp
        done = 0
        try:
            for index, stamp, length in zip(indices, stamps, lengths, strict=True):
                # Writer.write's bookkeeping without its check that the connection is one of
                # its own (a scan of them all, field by field, per message).
                connection = connections[index]
                storage.write(connection, stamp, bytes(view[at:at + length]))
                at += length
                counts[connection.id] += 1
                lo = min(stamp, lo)
                hi = max(stamp, hi)
                done += 1
                if storage.chunk.bio.tell() >= CHUNK_BYTES:
                    storage.close_chunk()
        except Exception as exc:         # ENOSPC, EIO, ...: the recording ends here
            self.error = f'write failed: {exc}'
        finally:
            writer.min_timestamp, writer.max_timestamp = lo, hi
            self.written += done
            self.dropped += len(indices) - done

    def close(self, custom_data: dict[str, str], dropped: int, stopped: str | None) -> str:
        """Close the bag with apds.recorder; '' when whole, else why it could not be."""
        stopped = stopped or self.error
        custom = dict(custom_data, **{'apds.recorder': json.dumps(
            {'dropped': dropped + self.dropped, 'stopped': stopped}, sort_keys=True)})
        try:
            for key, value in custom.items():
                self.writer.set_custom_data(key, value)
            self.writer.close()
            _set_ros_distro(self.path / 'metadata.yaml')
        except Exception as exc:
            with contextlib.suppress(Exception):   # the caller removes the bag
                self.writer.abort()
            return f'the bag could not be closed: {exc}'
        return ''


def _set_ros_distro(metadata: Path) -> None:
    """metadata.yaml's ros_distro as a Jazzy recorder writes it (rosbags writes its own name
    there, the file's last top-level key of rosbag2_bagfile_information), replaced
    atomically."""
    text = metadata.read_text()
    ours = f'\n  ros_distro: {ROSBAGS_DISTRO}\n'
    if ours not in text:
        raise ValueError(f'{metadata}: no ros_distro line to set')
    head, _, tail = text.rpartition(ours)
    tmp = metadata.with_suffix('.yaml.tmp')
    tmp.write_text(f'{head}\n  ros_distro: {ROS_DISTRO}\n{tail}')
    tmp.replace(metadata)


def serve(path: Path, data: Connection, report: Connection) -> None:
    """Write what ``data`` brings until its close (answered with the counts) or its end."""
    try:
        bag = _Bag(path)
    except Exception as exc:
        report.send_bytes(pickle.dumps(('error', f'the bag could not be opened: {exc}', 0)))
        bag = None
    while True:
        try:
            buf = data.recv_bytes()
        except (EOFError, OSError):      # the caller is gone
            return
        tag = buf[:1]
        if bag is None:
            if tag == CLOSE:
                report.send_bytes(pickle.dumps(('closed', 'the bag was never opened', 0, 0)))
                return
            continue
        if tag == BATCH:
            failed_before = bag.error is not None
            bag.write_batch(buf)
            if bag.error is not None and not failed_before:
                report.send_bytes(pickle.dumps(('error', bag.error, bag.written)))
        elif tag == TOPIC and bag.error is None:
            try:
                bag.add(*pickle.loads(buf[1:]))
            except Exception as exc:
                bag.error = f'adding a topic failed: {exc}'
                report.send_bytes(pickle.dumps(('error', bag.error, bag.written)))
        elif tag == CLOSE:
            custom_data, dropped, stopped = pickle.loads(buf[1:])
            problem = bag.close(custom_data, dropped, stopped)
            report.send_bytes(pickle.dumps(('closed', problem, bag.written, bag.dropped)))
            return


def main(argv: list[str]) -> int:
    """DATA_FD REPORT_FD BAG: the pipes writer.py made, the bag folder to write."""
    data_fd, report_fd, bag = argv
    data = Connection(int(data_fd), writable=False)
    report = Connection(int(report_fd), readable=False)
    try:
        serve(Path(bag), data, report)
    except (BrokenPipeError, EOFError):
        return 1
    return 0


if __name__ == '__main__':
    sys.exit(main(sys.argv[1:]))
