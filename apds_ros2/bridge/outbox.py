"""What the APDS published, waiting for the bridge's worker to post it to the simulator."""

from __future__ import annotations

import threading
from collections import deque
from typing import Any

EVENT_LIMIT = 1000             # pickups/deliveries kept while the simulator is away


class Outbox:
    """What the APDS published, waiting to be posted, in order. Thread-safe.

    A stream value (a velocity) replaces the one of its topic still waiting (keeping its
    place); an event (a pickup, a delivery) is always kept. The latest value of each stream
    is remembered: the APDS's AGV sends a velocity only when it changes (the simulator holds
    the last one), so after a lost link the simulator (a restarted one above all, which holds
    none) must be given the latest again, or it would drive on the old value for good.
    """

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._items: deque[list[Any]] = deque()     # [topic, value, is_stream]
        self.latest: dict[str, Any] = {}            # stream topic -> its latest value
        self.dropped = 0

    def put(self, topic: str, value: Any, *, stream: bool) -> None:
        with self._lock:
            if stream:
                self.latest[topic] = value
                for item in self._items:
                    if item[0] == topic and item[2]:
                        item[1] = value
                        return
            elif len(self._items) >= EVENT_LIMIT:
                self._items.popleft()
                self.dropped += 1
            self._items.append([topic, value, stream])

    def pop(self) -> tuple[str, Any] | None:
        with self._lock:
            if not self._items:
                return None
            topic, value, _ = self._items.popleft()
            return topic, value

    def push_front(self, topic: str, value: Any, stream: bool) -> None:
        with self._lock:
            self._items.appendleft([topic, value, stream])

    def resend_streams(self) -> None:
        """Queue the latest value of every stream again, ahead of the events (on a new
        connection: the simulator may hold another value, or none)."""
        with self._lock:
            events = [i for i in self._items if not i[2]]
            self._items = deque([[t, v, True] for t, v in self.latest.items()] + events)

    def __len__(self) -> int:
        with self._lock:
            return len(self._items)
