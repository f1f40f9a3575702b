"""Waiting-package orders for the scheduling service: FCFS and EDF, O(log n) per operation.

Both are binary heaps keyed on a total order (ties broken by arrival, then id, so a choice
never depends on insertion accidents) with lazy deletion for packages withdrawn from the
ECS queue. The tests check them against a linear scan (test/scheduler).
"""

from __future__ import annotations

import heapq
from collections.abc import Callable, Iterator

from apds_ros2 import constants as c
from apds_ros2.package import Package

Key = Callable[[Package], tuple]


def fcfs_key(p: Package) -> tuple:
    """First come, first served: arrival order."""
    return (p.arrival_time, p.id)


def edf_key(p: Package) -> tuple:
    """Earliest deadline first (Horn's algorithm); equal deadlines in arrival order."""
    return (p.deadline, p.arrival_time, p.id)


KEYS: dict[str, Key] = {c.FCFS: fcfs_key, c.EDF: edf_key}


class HeapOrder:
    """A priority queue of packages under ``key`` with O(log n) push/pop and lazy removal."""

    def __init__(self, key: Key) -> None:
        self._key = key
        self._heap: list[tuple[tuple, int, int]] = []    # (key, generation, id)
        self._live: dict[int, Package] = {}
        self._gen: dict[int, int] = {}                   # id -> generation of its live entry
        self._next_gen = 0

    def __len__(self) -> int:
        return len(self._live)

    def __contains__(self, package_id: int) -> bool:
        return package_id in self._live

    def ids(self) -> list[int]:
        """The waiting ids, in no particular order (O(n), no sort)."""
        return list(self._live)

    def push(self, p: Package) -> None:
        if p.id in self._live:
            raise ValueError(f'package {p.id} is already waiting')
        self._live[p.id] = p
        self._next_gen += 1
        self._gen[p.id] = self._next_gen
        heapq.heappush(self._heap, (self._key(p), self._next_gen, p.id))

    def remove(self, package_id: int) -> None:
        """Withdraw a package (lazily: its heap entry is skipped when it surfaces)."""
        self._live.pop(package_id, None)
        self._gen.pop(package_id, None)

    def _settle(self) -> None:
        """Drop stale heap tops: removed ids, and entries of an id pushed again since."""
        heap, gen = self._heap, self._gen
        while heap and gen.get(heap[0][2]) != heap[0][1]:
            heapq.heappop(heap)
        if len(heap) > 64 and len(heap) > 2 * len(self._live):   # mostly stale: rebuild
            self._heap = [(self._key(p), gen[p.id], p.id) for p in self._live.values()]
            heapq.heapify(self._heap)

    def peek(self) -> Package | None:
        self._settle()
        return self._live[self._heap[0][2]] if self._heap else None

    def pop(self) -> Package | None:
        self._settle()
        if not self._heap:
            return None
        _, _, pid = heapq.heappop(self._heap)
        del self._gen[pid]
        return self._live.pop(pid)

    def __iter__(self) -> Iterator[Package]:
        """The waiting packages in arrival order (for snapshots and displays)."""
        return iter(sorted(self._live.values(), key=fcfs_key))
