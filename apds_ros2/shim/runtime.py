"""Spinning a one-process tool until Ctrl-C, cleanly (``./apds sim``, ``./apds bridge``).

rclpy's own SIGINT handling raises KeyboardInterrupt wherever Python happens to run, often
inside a timer callback, which the executor then reports as a FATAL callback failure. Here
Ctrl-C (and SIGTERM) only set an event; the executor spins in short slices and the tool
shuts down in order once the event is set.
"""

from __future__ import annotations

import signal
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any

SLICE_S = 0.25


@contextmanager
def stop_on_signals() -> Iterator[threading.Event]:
    """An event set by SIGINT/SIGTERM while the block runs; the old handlers come back after."""
    stop = threading.Event()
    if threading.current_thread() is not threading.main_thread():
        yield stop                      # signals reach the main thread only
        return
    old = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    for s in old:
        signal.signal(s, lambda *_: stop.set())
    try:
        yield stop
    finally:
        for s, h in old.items():
            signal.signal(s, h)


def spin_until(executor: Any, stop: threading.Event, duration: float = float('inf'),
               every: Callable[[], None] | None = None) -> None:
    """Spin ``executor`` until ``stop`` is set or ``duration`` wall seconds pass.

    ``every`` runs between slices (on this thread, not inside the executor).
    """
    from rclpy.task import Future
    end = time.monotonic() + duration
    never = Future()
    while not stop.is_set() and executor.context.ok() and time.monotonic() < end:
        executor.spin_until_future_complete(never, timeout_sec=SLICE_S)
        if every is not None:
            every()
