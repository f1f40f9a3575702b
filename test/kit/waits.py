"""Waiting in tests: poll a condition until it holds, and a free loopback TCP port."""

from __future__ import annotations

import socket
import time
from collections.abc import Callable
from typing import Any


def wait_until(predicate: Callable[[], Any], timeout: float = 10.0, what: str = '',
               interval: float = 0.01) -> Any:
    """The first truthy value of ``predicate()`` within ``timeout`` seconds; AssertionError
    naming ``what`` if none came (a test fails on the wait, with the reason)."""
    end = time.monotonic() + timeout
    while True:
        value = predicate()
        if value:
            return value
        if time.monotonic() >= end:
            raise AssertionError(f'timed out ({timeout:g} s) waiting for {what or predicate}')
        time.sleep(interval)


def holds_within(predicate: Callable[[], Any], timeout: float = 10.0,
                 interval: float = 0.02) -> bool:
    """Whether ``predicate()`` comes true within ``timeout`` seconds (no failure: for a test
    that polls while it drives time on)."""
    end = time.monotonic() + timeout
    while True:
        if predicate():
            return True
        if time.monotonic() >= end:
            return False
        time.sleep(interval)


def free_port() -> int:
    """A TCP port on 127.0.0.1 nothing listens on now (the OS's pick)."""
    with socket.socket() as s:
        s.bind(('127.0.0.1', 0))
        return s.getsockname()[1]
