"""The bag writer, the caller's side: the writing itself runs in a process of its own
(child.py, owning the rosbags Writer and the disk), so that it uses the machine's other core
and never takes the interpreter lock from the control loop.

``put`` only appends (topic index, stamp, bytes) to a list in the caller's thread (the
executor's: one thread, no lock). Every ``BATCH`` messages, and at each ``flush`` (the
recorder's timer), the list goes out as ONE packed buffer (child.pack_batch: no per-message
pickling) to a small sender thread, whose send_bytes on the pipe releases the interpreter lock
while it writes, so that a full pipe never blocks the caller. The child is started at
BagWriter(), so that its start-up overlaps the bring-up; it is a fresh interpreter
(``python -m``, no fork: it inherits no ROS state) in a session of its own, and it exits when
its pipe ends, so it never outlives the caller.

The recording stops, with ONE logged reason, when more than ``queue_limit`` messages wait in
this process (the child fell behind: a slow or blocked disk), a write fails (ENOSPC, EIO, ...,
reported by the child) or the child died; every message not yet written is dropped and counted,
and the run goes on. ``close`` then ends the bag consistently: the messages written so far,
indexed, with metadata.yaml saying in ``apds.recorder`` why it stopped early; or, when that
cannot be done (the disk refuses the index, the child is stuck or dead), the bag folder is
removed, so that no half-written bag claims to be whole (docs/recording.md).
"""

from __future__ import annotations

import contextlib
import os
import pickle
import queue
import shutil
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from multiprocessing.connection import Connection
from pathlib import Path
from typing import Any

from rosbags.interfaces import (
    Qos,
    QosDurability,
    QosHistory,
    QosLiveliness,
    QosReliability,
    QosTime,
)

from apds_ros2.record.child import CLOSE, TOPIC, pack_batch
from apds_ros2.record.definitions import Definition
from apds_ros2.record.target import bag_problem

FORMAT = '1'                      # custom_data apds.format
BATCH = 1024                      # messages per buffer sent to the child (besides flushes)
CLOSE_WAIT_S = 10.0               # wall s close() waits for the child to finish at most
# The child's command line (a test replaces it to make the disk block).
CHILD = [sys.executable, '-m', 'apds_ros2.record.child']
_END = None                       # the sender's last item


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
    recording stopped or was lost (called from the caller's thread or the writer's threads)."""

    def __init__(self, path: str | Path, *, queue_limit: int,
                 log: Callable[[str, str], None]) -> None:
        problem = bag_problem(path)
        if problem is not None:
            raise ValueError(f'bag: {problem}')
        self.path = Path(path)
        self.queue_limit = queue_limit
        self._batch = max(1, min(BATCH, queue_limit // 4))   # a batch never fills the limit
        self._log = log
        self.custom_data: dict[str, str] = {'apds.format': FORMAT, 'apds.graph': '',
                                            'apds.run': '{}'}
        self.stopped: str | None = None      # why the recording stopped early
        self.written = 0                     # as the child last said
        self.closed = False
        self._items: list[tuple[int, int, bytes]] = []
        self._index: dict[str, int] = {}
        # Counted per thread, never a shared +=: refused by put() once stopped, thrown away
        # by the sender once stopped, thrown away by the child after its write failed.
        self._dropped_here = self._dropped_sender = self._dropped_child = 0
        self._handed = 0                     # messages given to the sender (caller's thread)
        self._sent = 0                       # ... and sent by it (sender's thread)
        self._stop_lock = threading.Lock()
        self._closed_report: tuple | None = None
        self._finished = threading.Event()   # the child's last word (or its end) is in
        self._outbox: queue.SimpleQueue[Any] = queue.SimpleQueue()
        data_r, data_w = os.pipe()
        report_r, report_w = os.pipe()
        try:
            self._child = subprocess.Popen(
                [*CHILD, str(data_r), str(report_w), str(self.path)], pass_fds=(data_r, report_w),
                stdin=subprocess.DEVNULL, start_new_session=True)
        finally:
            os.close(data_r)
            os.close(report_w)
        self._data = Connection(data_w, readable=False)
        self._report = Connection(report_r, writable=False)
        self._sender = threading.Thread(target=self._send, name='bag-sender', daemon=True)
        self._reader = threading.Thread(target=self._read, name='bag-reports', daemon=True)
        self._sender.start()
        self._reader.start()

    # --- the caller's side (never blocks) --------------------------------------------------
    def add_topic(self, topic: str, definition: Definition, qos: Any) -> None:
        """A topic to record from now on (the child makes its connection)."""
        index = self._index[topic] = len(self._index)
        self._flush()                        # its messages come after its connection
        self._outbox.put((TOPIC + pickle.dumps((index, topic, definition.msgtype,
                                                definition.msgdef, definition.rihs01,
                                                qos_of(qos))), 0))

    @property
    def dropped(self) -> int:
        """Messages received but not written since the recording stopped."""
        return self._dropped_here + self._dropped_sender + self._dropped_child

    def put(self, topic: str, stamp_ns: int, data: bytes) -> None:
        """One message, as received: queued, or dropped and counted once stopped."""
        if self.stopped is not None or self.closed:
            self._dropped_here += 1
            return
        items = self._items
        items.append((self._index[topic], stamp_ns, data))
        if len(items) >= self._batch:
            self._flush()

    def flush(self) -> None:
        """Send what waits in the list now (the recorder's timer: a quiet topic's messages
        are not held back)."""
        if self.stopped is None and not self.closed:
            self._flush()

    def _flush(self) -> None:
        items = self._items
        if not items:
            return
        self._items = []
        waiting = self._handed - self._sent + len(items)
        if waiting > self.queue_limit:
            self._dropped_here += len(items)
            self.stop(f'the writer fell behind: {waiting} messages waiting '
                      f'(queue_limit {self.queue_limit}); the disk is too slow or blocked')
            return
        self._handed += len(items)
        self._outbox.put((pack_batch(items), len(items)))

    def stop(self, reason: str, written: int | None = None) -> None:
        """Stop recording (once): what is written stays; what is not yet is dropped."""
        with self._stop_lock:
            if self.stopped is not None:
                return
            self.stopped = reason
        where = (f'at {written} messages written' if written is not None
                 else f'after {self._sent} messages sent to the writer')
        self._log('error', f'recording stopped {where}: {reason}; the run goes on')

    # --- the writer's threads ----------------------------------------------------------------
    def _send(self) -> None:
        """The outbox into the pipe, in order; once stopped, messages are thrown away."""
        while True:
            item = self._outbox.get()
            if item is _END:
                return
            buf, n = item
            if n and self.stopped is not None:
                self._dropped_sender += n
                self._sent += n
                continue
            try:
                self._data.send_bytes(buf)
            except OSError:                  # the child is gone: _read says why
                self._dropped_sender += n
                self._sent += n
                return
            self._sent += n

    def _read(self) -> None:
        """The child's reports: a failed write stops the recording; the last one ends it."""
        while True:
            try:
                report = pickle.loads(self._report.recv_bytes())
            except (EOFError, OSError):
                if self._closed_report is None and not self.closed:
                    code = self._child.wait()
                    self.stop(f'the writer process died (exit code {code})')
                self._finished.set()
                return
            if report[0] == 'error':
                _, reason, self.written = report
                self.stop(reason, self.written)
            else:
                self._closed_report = report
                self._finished.set()
                return

    # --- the end ---------------------------------------------------------------------------
    def close(self, wait_s: float | None = None) -> bool:
        """Finish the bag: True when it is whole (up to where it stopped), False when it had
        to be removed. Waits ``wait_s`` (default ``CLOSE_WAIT_S``) wall s for the child at
        most."""
        wait_s = CLOSE_WAIT_S if wait_s is None else wait_s
        if self.closed:
            return self.path.is_dir()
        if self.stopped is None:
            self._flush()
        else:
            self._dropped_here += len(self._items)
        self._items = []
        self.closed = True
        self._outbox.put(_END)               # after every batch before it
        deadline = time.monotonic() + wait_s
        self._sender.join(wait_s)
        if not self._sender.is_alive():
            # Every batch is out: what this process dropped is final; the close carries it.
            self._last_word()
        finished = self._finished.wait(max(0.0, deadline - time.monotonic()))
        report = self._closed_report
        if not finished or report is None:
            waiting = self._handed - self._sent
            self._end()
            return self._remove('the writer did not finish within '
                                f'{wait_s:g} s ({waiting} messages not yet sent to it)'
                                if not finished else 'the writer process died')
        self._end()
        _, problem, self.written, self._dropped_child = report
        if problem:
            self.stop(problem)
            return self._remove(problem)
        return True

    def _last_word(self) -> None:
        custom = dict(self.custom_data)
        with contextlib.suppress(OSError):   # the child is gone: _read says so
            self._data.send_bytes(CLOSE + pickle.dumps(
                (custom, self._dropped_here + self._dropped_sender, self.stopped)))

    def _end(self) -> None:
        """The child gone (killed if it is still there), its threads ended, the pipes closed."""
        if self._child.poll() is None and not self._finished.is_set():
            self._child.kill()
        self._child.wait()
        self._sender.join(1.0)               # a send into the dead child fails at once
        self._reader.join(1.0)
        for conn in (self._data, self._report):
            conn.close()

    def _remove(self, reason: str) -> bool:
        shutil.rmtree(self.path, ignore_errors=True)
        self._log('error', f'bag {self.path} removed: {reason}'
                  + (f' (recording had stopped: {self.stopped})' if self.stopped else ''))
        return False
