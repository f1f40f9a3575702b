"""The scheduling service (SS) machine: Fig. 4's server (idle/serving, pending) with a policy.

Inputs per tick: *request*, the ECS queue when a /request arrived (new ids are stamped with
this tick's time: the spec's inferred arrival time), and *available*, the DS's report that the
AGV waits empty at the pickup station. Output: the selected package. Non-preemptive: a
selection is made only when the AGV is available, and a selected package is never selected
again. Mode is *serving* while a selected package is out for delivery, *idle* otherwise;
*pending* counts the packages waiting.

The machine holds its own state (a heap would be costly to copy each tick) but does no I/O
and reads no clock: ``react(inputs) -> outputs`` is its whole interface, plus snapshots for
the hand-over between the FCFS and EDF nodes.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field, replace
from enum import StrEnum

from apds_ros2 import constants as c
from apds_ros2.package import Package
from apds_ros2.scheduler.policies import KEYS, HeapOrder


class SsMode(StrEnum):
    IDLE = 'idle'
    SERVING = 'serving'


@dataclass(frozen=True)
class SsInputs:
    """One tick's inputs; None means the input is absent this tick."""

    t: float                                   # s, simulation time of the tick
    queue: Sequence[Package] | None = None     # the ECS queue, when /request arrived
    available: bool | None = None              # the DS's availability, when it arrived


@dataclass(frozen=True)
class SsOutputs:
    selected: Package | None = None     # the package to deliver next (arrival_time stamped)
    arrived: tuple[Package, ...] = ()   # packages first seen this tick
    withdrawn: tuple[int, ...] = ()     # waiting packages that left the ECS queue unselected
    pending: int = 0
    mode: SsMode = SsMode.IDLE


@dataclass(frozen=True)
class SsSnapshot:
    """What an SS knows, for the hand-over on an algorithm switch."""

    pending: tuple[Package, ...] = ()         # in arrival order
    dispatched_ids: tuple[int, ...] = ()      # sorted
    agv_available: bool = False


@dataclass
class SchedulerMachine:
    """The SS machine under one policy (``constants.FCFS`` or ``constants.EDF``)."""

    algorithm: str
    agv_available: bool = False
    dispatched: set[int] = field(default_factory=set)
    order: HeapOrder = field(init=False)

    def __post_init__(self) -> None:
        if self.algorithm not in KEYS:
            raise ValueError(f'unknown algorithm {self.algorithm!r}; use one of {c.ALGORITHMS}')
        self.order = HeapOrder(KEYS[self.algorithm])

    @property
    def pending(self) -> int:
        return len(self.order)

    @property
    def mode(self) -> SsMode:
        serving = not self.agv_available and bool(self.dispatched)
        return SsMode.SERVING if serving else SsMode.IDLE

    def observe(self, inp: SsInputs) -> tuple[list[Package], list[int]]:
        """Take the inputs in without selecting (arrivals stamped, withdrawals dropped): what
        an outgoing SS does with inputs it received but had no tick to react to before the
        hand-over, so the snapshot carries them. Returns (arrived, withdrawn)."""
        arrived: list[Package] = []
        withdrawn: list[int] = []
        if inp.queue is not None:
            arrived, withdrawn = self._take_queue(inp.queue, inp.t)
        if inp.available is not None:
            self.agv_available = inp.available
        return arrived, withdrawn

    def react(self, inp: SsInputs) -> SsOutputs:
        arrived, withdrawn = self.observe(inp)
        selected = None
        if self.agv_available and self.pending:
            selected = self.order.pop()
            self.dispatched.add(selected.id)
            self.agv_available = False
        return SsOutputs(selected=selected, arrived=tuple(arrived), withdrawn=tuple(withdrawn),
                         pending=self.pending, mode=self.mode)

    def _take_queue(self, queue: Iterable[Package], t: float) -> tuple[list[Package], list[int]]:
        present: set[int] = set()
        arrived = []
        for p in queue:
            present.add(p.id)
            if p.id in self.dispatched or p.id in self.order:
                continue
            stamped = replace(p, arrival_time=t)
            self.order.push(stamped)
            arrived.append(stamped)
        withdrawn = sorted(pid for pid in self.order.ids() if pid not in present)
        for pid in withdrawn:
            self.order.remove(pid)
        return arrived, withdrawn

    # --- hand-over ----------------------------------------------------------------------------
    def snapshot(self) -> SsSnapshot:
        return SsSnapshot(pending=tuple(self.order), dispatched_ids=tuple(sorted(self.dispatched)),
                          agv_available=self.agv_available)

    def load(self, snap: SsSnapshot) -> None:
        """Replace this machine's state by ``snap`` (the outgoing SS's)."""
        self.order = HeapOrder(KEYS[self.algorithm])
        for p in snap.pending:
            self.order.push(p)
        self.dispatched = set(snap.dispatched_ids)
        self.agv_available = snap.agv_available
