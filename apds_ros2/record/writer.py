"""The bag writer: a background thread owning a rosbags rosbag2 Writer (MCAP storage), fed
through a bounded queue, so that whoever records (the subscription callbacks) never waits on
the disk.

``put`` only appends (topic, stamp, bytes) to the queue. The recording stops, with ONE logged
reason, when the queue is full (the writer fell behind: a slow or blocked disk) or a write
fails (ENOSPC, EIO, ...); every message not yet written is dropped and counted, and the run goes
on. ``close`` then ends the bag consistently: the messages written so far, indexed, with
metadata.yaml saying in ``apds.recorder`` why it stopped early; or, when that cannot be done
(the disk refuses the index, the writer thread is stuck), the bag folder is removed, so that
no half-written bag claims to be whole (docs/recording.md).
"""

from __future__ import annotations

import contextlib
import json
import shutil
import threading
import time
from collections import deque
from collections.abc import Callable
from pathlib import Path
from typing import Any

from rosbags.interfaces import (
    Connection,
    Qos,
    QosDurability,
    QosHistory,
    QosLiveliness,
    QosReliability,
    QosTime,
)
from rosbags.rosbag2 import StoragePlugin, Writer

from apds_ros2.record.definitions import Definition
from apds_ros2.record.target import bag_problem

FORMAT = '1'                      # custom_data apds.format
ROS_DISTRO = 'jazzy'              # metadata.yaml ros_distro, as ros2 bag on Jazzy writes it
ROSBAGS_DISTRO = 'rosbags'        # ... where rosbags writes its own name
IDLE_WAIT_S = 0.02                # the writer thread's nap when the queue is empty
CLOSE_WAIT_S = 10.0               # wall s close() waits for the writer to finish at most
# MCAP chunk size: rosbags buffers 1 MiB before it writes a chunk; a chunk is written from
# 256 KiB on, so that a crash loses less and a full disk shows during the run (rosbag2's
# MCAP default is 768 KiB).
CHUNK_BYTES = 256 * 1024
_STOP = object()                  # the queue's last item


def qos_of(profile: Any) -> Qos:
    """An rclpy QoSProfile as rosbags' Qos (metadata.yaml's offered_qos_profiles)."""
    def duration(d: Any) -> QosTime:
        sec, nsec = divmod(int(d.nanoseconds), 1_000_000_000)
        return QosTime(sec, nsec)
    return Qos(QosHistory(int(profile.history)), int(profile.depth),
               QosReliability(int(profile.reliability)), QosDurability(int(profile.durability)),
               duration(profile.deadline), duration(profile.lifespan),
               QosLiveliness(int(profile.liveliness)),
               duration(profile.liveliness_lease_duration),
               bool(profile.avoid_ros_namespace_conventions))


class BagWriter:
    """One bag being written; see the module docstring. ``log(level, text)`` says why the
    recording stopped or was lost (called from the writer thread or the caller's)."""

    def __init__(self, path: str | Path, *, queue_limit: int,
                 log: Callable[[str, str], None]) -> None:
        problem = bag_problem(path)
        if problem is not None:
            raise ValueError(f'bag: {problem}')
        self.path = Path(path)
        self.queue_limit = queue_limit
        self._log = log
        self._writer = Writer(self.path, version=9, storage_plugin=StoragePlugin.MCAP)
        self._writer.open()
        self._queue: deque[Any] = deque()
        self._connections: dict[str, Connection] = {}
        self.custom_data: dict[str, str] = {'apds.format': FORMAT, 'apds.graph': '',
                                            'apds.run': '{}'}
        self.stopped: str | None = None      # why the recording stopped early
        self._dropped_here = 0               # messages refused by put() once stopped ...
        self._dropped_there = 0              # ... and queued ones the writer threw away
        self.written = 0
        self.closed = False
        self._abandoned = False
        self._thread = threading.Thread(target=self._run, name='bag-writer', daemon=True)
        self._thread.start()

    # --- the caller's side (never blocks) --------------------------------------------------
    def add_topic(self, topic: str, definition: Definition, qos: Any) -> None:
        """A topic to record from now on (its connection is made on the writer thread)."""
        self._queue.append((None, topic, (definition, qos_of(qos))))

    @property
    def dropped(self) -> int:
        """Messages received but not written since the recording stopped."""
        return self._dropped_here + self._dropped_there

    def put(self, topic: str, stamp_ns: int, data: bytes) -> None:
        """One message, as received: queued, or dropped and counted once stopped."""
        if self.stopped is not None or self.closed:
            self._dropped_here += 1
            return
        queue = self._queue
        if len(queue) >= self.queue_limit:
            self._dropped_here += 1
            self.stop(f'the writer fell behind: {len(queue)} messages waiting '
                      f'(queue_limit {self.queue_limit}); the disk is too slow or blocked')
            return
        queue.append((topic, stamp_ns, data))

    def stop(self, reason: str) -> None:
        """Stop recording (once): what is written stays; what is not yet is dropped."""
        if self.stopped is None:
            self.stopped = reason
            self._log('error', f'recording stopped at {self.written} messages: {reason}; '
                               'the run goes on')

    # --- the writer thread ----------------------------------------------------------------
    def _run(self) -> None:
        queue, writer = self._queue, self._writer
        connections = self._connections
        while True:
            try:
                item = queue.popleft()
            except IndexError:
                time.sleep(IDLE_WAIT_S)
                continue
            if item is _STOP or self._abandoned:
                return
            topic, stamp, data = item
            if self.stopped is not None and topic is not None:
                self._dropped_there += 1
                continue
            try:
                if topic is None:            # a new connection
                    definition, qos = data
                    connections[stamp] = writer.add_connection(
                        stamp, definition.msgtype, msgdef=definition.msgdef,
                        rihs01=definition.rihs01, offered_qos_profiles=[qos])
                else:
                    # Writer.write's bookkeeping without its check that the connection is
                    # one of its own (a scan of them all, field by field, per message); the
                    # storage writes the record.
                    connection = connections[topic]
                    storage = writer.storage
                    storage.write(connection, stamp, data)
                    writer.counts[connection.id] += 1
                    writer.min_timestamp = min(stamp, writer.min_timestamp)
                    writer.max_timestamp = max(stamp, writer.max_timestamp)
                    self.written += 1
                    if storage.chunk.bio.tell() >= CHUNK_BYTES:
                        storage.close_chunk()
            except Exception as exc:         # ENOSPC, EIO, ...: the recording ends here
                if topic is not None:
                    self._dropped_there += 1
                self.stop(f'write failed: {exc}')

    # --- the end ---------------------------------------------------------------------------
    def close(self, wait_s: float | None = None) -> bool:
        """Finish the bag: True when it is whole (up to where it stopped), False when it had
        to be removed. Waits ``wait_s`` (default ``CLOSE_WAIT_S``) wall s for the writer
        thread at most."""
        wait_s = CLOSE_WAIT_S if wait_s is None else wait_s
        if self.closed:
            return self.path.is_dir()
        self.closed = True
        self._queue.append(_STOP)
        self._thread.join(wait_s)
        if self._thread.is_alive():
            self._abandoned = True
            return self._remove(f'the writer did not finish within {wait_s:g} s '
                                f'({len(self._queue)} messages still queued)')
        self.custom_data['apds.recorder'] = json.dumps(
            {'dropped': self.dropped, 'stopped': self.stopped}, sort_keys=True)
        try:
            for key, value in self.custom_data.items():
                self._writer.set_custom_data(key, value)
            self._writer.close()
            _set_ros_distro(self.path / 'metadata.yaml')
        except Exception as exc:
            self.stop(f'closing the bag failed: {exc}')
            with contextlib.suppress(Exception):   # the bag is removed either way
                self._writer.abort()
            return self._remove(f'the bag could not be closed: {exc}')
        return True

    def _remove(self, reason: str) -> bool:
        shutil.rmtree(self.path, ignore_errors=True)
        self._log('error', f'bag {self.path} removed: {reason}'
                  + (f' (recording had stopped: {self.stopped})' if self.stopped else ''))
        return False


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
