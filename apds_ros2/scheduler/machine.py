"""The scheduling service (SS) machine: Fig. 4's server (idle/serving, pending) with a policy.

Inputs per tick: *request*, the ECS queue when a /request arrived (new ids are stamped with
this tick's time: the spec's inferred arrival time), and *available*, the DS's report that the
AGV waits empty at the pickup station. Output: the selected package. Non-preemptive: a
selection is made only when the AGV is available, and a selected package is never selected
again. Mode is *serving* while a selected package is out for delivery, *idle* otherwise;
*pending* counts the packages waiting.

Recovery (docs/reliability.md) is decided here too, from two more inputs: the DS's status
(``DsView``) and the latest ECS queue seen. While the DS says it is idle at the station, a
package this SS dispatched that is still queued was lost on the way (the DS was down) and is
sent again; and if nothing dispatched is queued but the SS thinks the AGV busy, the DS's
"available" came while this SS was down, and the AGV is taken as available. Both wait
``resend_after`` s (the DS's word may still be coming). Without those inputs (the offline
composition) neither ever happens.

The machine holds its own state (a heap would be costly to copy each tick) but does no I/O
and reads no clock: ``react(inputs) -> outputs`` is its whole interface, plus snapshots for
the hand-over between the FCFS and EDF nodes.

Cost of a reaction to a /request message (docs/scheduling.md, section 5): the message is the
whole ECS queue, so reading it is O(n): its ids into a set and diffed with the last ones
(``queue_change``: one comprehension, set differences in C), the previous message let go.
What the machine then decides and keeps is O(k log n) for k new or withdrawn ids: new ids
are found from the end of the queue (the ECS appends in arrival order) and pushed on the
heap, withdrawn ones removed, the id sets updated in place; the recovery checks read only
the dispatched packages still queued (usually one at most), kept from the same change. No
Python loop over the waiting packages, and no sort of them, per message.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from enum import StrEnum
from typing import NamedTuple

from apds_ros2 import constants as c
from apds_ros2.delivery.machine import Phase
from apds_ros2.package import NO_PACKAGE, Package, package_problem
from apds_ros2.scheduler.policies import KEYS, HeapOrder


class SsMode(StrEnum):
    IDLE = 'idle'
    SERVING = 'serving'


@dataclass(frozen=True)
class DsView:
    """What the SS reads of the DS's status (apds_interfaces/DeliveryStatus)."""

    phase: str                       # a delivery.machine.Phase value
    package_id: int = NO_PACKAGE     # on board
    waiting_id: int = NO_PACKAGE     # a selection the DS keeps
    announced: bool = False          # it said "available" since arriving at the station

    @property
    def idle_at_station(self) -> bool:
        return (self.phase == Phase.AT_STATION and self.package_id == NO_PACKAGE
                and self.waiting_id == NO_PACKAGE)


@dataclass(frozen=True)
class SsInputs:
    """One tick's inputs; None means the input is absent this tick."""

    t: float                                   # s, simulation time of the tick
    queue: Sequence[Package] | None = None     # the ECS queue, when /request arrived
    available: bool | None = None              # the DS's availability, when it arrived
    ds: DsView | None = None                   # the DS's status, when it arrived
    seen: Sequence[Package] | None = None      # the latest ECS queue, unchecked, when one came
    # A fleet's (scheduler/fleet.py; the one-vehicle machine reads ``available`` and ``ds``):
    fleet_available: tuple[tuple[int, bool], ...] = ()   # (vehicle, available) heard
    fleet_ds: tuple[tuple[int, DsView], ...] = ()        # (vehicle, its DS's status) heard


@dataclass(frozen=True)
class SsOutputs:
    selected: Package | None = None     # the package to deliver next (arrival_time stamped)
    arrived: tuple[Package, ...] = ()   # packages first seen this tick
    withdrawn: tuple[int, ...] = ()     # waiting packages that left the ECS queue unselected
    pending: int = 0
    mode: SsMode = SsMode.IDLE
    resent: Package | None = None       # a dispatched package the DS never took, sent again
    assumed_available: bool = False     # the AGV taken as available from the DS's status
    reacted: bool = True                # False: nothing to do, the state is as it was
    # A fleet's: every selection of the reaction, to its vehicle, and the resent one's vehicle.
    selections: tuple[tuple[int, Package], ...] = ()
    resent_to: int = 0


@dataclass(frozen=True)
class SsSnapshot:
    """What an SS knows, for the hand-over on an algorithm switch."""

    pending: tuple[Package, ...] = ()         # in arrival order
    dispatched_ids: tuple[int, ...] = ()      # sorted
    agv_available: bool = False
    free: tuple[int, ...] = ()                # a fleet's free vehicles, first free first
    dispatched_vehicles: tuple[int, ...] = ()  # a fleet's: the vehicle of each dispatched id


class QueueChange(NamedTuple):
    """What a queue message changed against the last one's ids (a tuple: made per message)."""

    new: set[int]                     # in the message, not in the last one
    gone: set[int]                    # in the last one, not in the message
    repeated: bool                    # an id occurs twice in the message


def queue_change(last: set[int], queue: Sequence[Package]) -> QueueChange:
    """Read a queue message against the last one's ids. O(n) for the n packages of the
    message (the message is the whole queue): one comprehension and one or two set
    differences in C (the second only when the counts say an id is gone). The caller brings
    ``last`` up to date from the change in O(k)."""
    ids = {p.id for p in queue}
    new = ids - last
    gone = last - ids if len(last) > len(ids) - len(new) else set()
    return QueueChange(new, gone, len(ids) != len(queue))


def _in_queue_order(queue: Sequence[Package], wanted: set[int], repeated: bool) -> list[Package]:
    """The packages of ``queue`` whose ids are ``wanted``, in queue order, the first of a
    repeated id. Searched from the end, where the ECS appends arrivals: O(k) for k wanted ids
    at the tail, O(n) at worst (and for a message with a repeated id, scanned whole)."""
    if not wanted:
        return []
    if repeated:
        found: dict[int, Package] = {}
        for p in queue:
            if p.id in wanted and p.id not in found:
                found[p.id] = p
        return list(found.values())
    out = []
    for p in reversed(queue):
        if p.id in wanted:
            out.append(p)
            if len(out) == len(wanted):
                break
    out.reverse()
    return out


@dataclass
class SchedulerMachine:
    """The SS machine under one policy (``constants.FCFS`` or ``constants.EDF``)."""

    algorithm: str
    resend_after: float = 1.0           # s: recovery waits this long for the DS's word
    agv_available: bool = False
    dispatched: set[int] = field(default_factory=set)
    order: HeapOrder = field(init=False)
    ds: DsView | None = None            # the DS's latest status
    seen: Sequence[Package] = ()        # the latest ECS queue, unchecked (as received)
    sent_at: dict[int, float] = field(default_factory=dict)   # id -> t this SS (re)sent it
    active_since: float | None = None   # t of the first reaction since activation
    # Indexes kept as the queue changes, so no reaction scans the waiting packages:
    queue_ids: set[int] = field(default_factory=set)      # ids of the last queue taken
    seen_ids: set[int] = field(default_factory=set)       # ids of ``seen``
    queued_dispatched: set[int] = field(default_factory=set)   # dispatched & seen_ids
    paired: bool = True                 # queue_ids == seen_ids: one message brought both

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
        return self._observe(inp.t, inp.queue, inp.available, None)

    def _observe(self, t: float, queue: Sequence[Package] | None, available: bool | None,
                 seen: QueueChange | None) -> tuple[list[Package], list[int]]:
        """``observe``; ``seen``: this tick's read of ``inp.seen`` when it is ``inp.queue``."""
        arrived: list[Package] = []
        withdrawn: list[int] = []
        if queue is not None:
            arrived, withdrawn = self._take_queue(queue, t, seen)
        if available is not None:
            self.agv_available = available
        return arrived, withdrawn

    def activated(self) -> None:
        """Activation starts the recovery clocks afresh: what was sent before counts as sent
        at the first reaction from now on."""
        self.sent_at, self.active_since = {}, None

    def react(self, inp: SsInputs) -> SsOutputs:
        t = inp.t
        if inp.ds is not None:
            self.ds = inp.ds
        share = inp.seen is not None and inp.seen is inp.queue and self.paired
        seen = None if inp.seen is None else self._see(inp.seen)
        if self.active_since is None:
            self.active_since = t
        lost = self._lost_selection(t)
        available = inp.available
        assumed = lost is None and self._availability_lost(t, available)
        if assumed:
            available = True
        if lost is None and inp.queue is None and available is None and not (
                self.agv_available and self.pending):
            return SsOutputs(pending=self.pending, mode=self.mode, reacted=False)
        # Sending a lost selection again is this tick's selection: none is made.
        arrived, withdrawn = self._observe(t, inp.queue, False if lost is not None else available,
                                           seen if share else None)
        if inp.queue is not None and inp.queue is inp.seen:
            self.paired = True
        selected = None
        if self.agv_available and self.pending:
            selected = self.order.pop()
            self._dispatch(selected.id)
            self.agv_available = False
        for p in (lost, selected):
            if p is not None:
                self.sent_at[p.id] = t
        return SsOutputs(selected=selected, arrived=tuple(arrived), withdrawn=tuple(withdrawn),
                         pending=self.pending, mode=self.mode, resent=lost,
                         assumed_available=assumed)

    # --- recovery -------------------------------------------------------------------------
    def _waited(self, since: float, t: float) -> bool:
        return t - since >= self.resend_after - 1e-9

    def _lost_selection(self, t: float) -> Package | None:
        """A package this SS dispatched that the DS never took, or None.

        Only while the DS says it is idle at the station (nothing on board, nothing kept):
        then a dispatched package still in the ECS queue cannot be on its way, unless it was
        sent less than ``resend_after`` ago (the DS's word about it may still be coming; a
        package dispatched before this SS was active counts as sent when it became active).
        The lowest such id; only the dispatched packages still queued are read.
        """
        if self.ds is None or not self.ds.idle_at_station:
            return None
        for pid in sorted(self.queued_dispatched):
            if self._waited(self.sent_at.get(pid, self.active_since), t):
                p = next((p for p in self.seen if p.id == pid and package_problem(p) is None),
                         None)     # a scan only for a package lost on its way
                if p is not None:
                    return p
        return None

    def _availability_lost(self, t: float, available: bool | None) -> bool:
        """The DS waits at the station, has said so, and nothing this SS dispatched is still
        queued, yet this SS thinks the AGV busy: the DS's word came while this SS was down
        (a restarted SS loads a checkpoint taken before it)."""
        ds = self.ds
        if (self.agv_available or available is not None or ds is None or not ds.announced
                or not ds.idle_at_station or not self._waited(self.active_since, t)):
            return False
        return not self.queued_dispatched

    # --- the indexes ------------------------------------------------------------------------
    def _see(self, seen: Sequence[Package]) -> QueueChange:
        """The latest ECS queue (kept as received: the caller hands a fresh one each time)."""
        change = self._read_seen(seen)
        self.paired = False
        self.seen_ids -= change.gone
        self.seen_ids |= change.new
        self.queued_dispatched -= change.gone
        self.queued_dispatched |= change.new & self.dispatched
        return change

    def _read_seen(self, seen: Sequence[Package]) -> QueueChange:
        """The O(n) part of taking a queue seen in: the one before it is let go (its n
        references dropped) and its ids are read (``queue_change``)."""
        self.seen = seen
        return queue_change(self.seen_ids, seen)

    def _read_queue(self, queue: Sequence[Package]) -> QueueChange:
        """The O(n) part of taking a queue in (not kept: nothing to let go)."""
        return queue_change(self.queue_ids, queue)

    def _dispatch(self, package_id: int) -> None:
        self.dispatched.add(package_id)
        if package_id in self.seen_ids:
            self.queued_dispatched.add(package_id)

    def _take_queue(self, queue: Sequence[Package], t: float,
                    seen: QueueChange | None = None) -> tuple[list[Package], list[int]]:
        """Arrivals stamped and pushed, withdrawals removed, from the change in ids alone.

        Kept true between messages: every waiting id is in ``queue_ids``, and every id there
        is waiting or dispatched. So a new arrival is a new id not dispatched, and a
        withdrawal a gone id still waiting. ``seen``: this tick's read of the same message as
        ``seen`` against the same ids (``paired``: the node's usual case), reused."""
        change = seen if seen is not None else self._read_queue(queue)
        self.paired = False
        self.queue_ids -= change.gone
        self.queue_ids |= change.new
        arrived = []
        for p in _in_queue_order(queue, change.new - self.dispatched, change.repeated):
            stamped = replace(p, arrival_time=t)
            self.order.push(stamped)
            arrived.append(stamped)
        withdrawn = sorted(pid for pid in change.gone if pid in self.order)
        for pid in withdrawn:
            self.order.remove(pid)
        return arrived, withdrawn

    # --- hand-over ----------------------------------------------------------------------------
    def snapshot(self) -> SsSnapshot:
        return SsSnapshot(pending=tuple(self.order), dispatched_ids=tuple(sorted(self.dispatched)),
                          agv_available=self.agv_available)

    def load(self, snap: SsSnapshot) -> None:
        """Replace this machine's state by ``snap`` (the outgoing SS's); ValueError, and the
        state left as it was, if no SS could have been in it."""
        bad = [p.id for p in snap.pending if package_problem(p) is not None]
        if bad:
            raise ValueError(f'waiting package(s) {bad[:5]} cannot be scheduled')
        both = {p.id for p in snap.pending} & set(snap.dispatched_ids)
        if both:   # selected again, they could be delivered twice
            raise ValueError(f'package(s) {sorted(both)[:5]} both waiting and dispatched')
        order = HeapOrder(KEYS[self.algorithm])
        for p in snap.pending:
            order.push(p)          # ValueError on an id twice
        self.order = order
        self.dispatched = set(snap.dispatched_ids)
        self.agv_available = snap.agv_available
        self.queue_ids = {p.id for p in snap.pending}   # as if the queue held just those
        self.queued_dispatched = self.dispatched & self.seen_ids
        self.paired = False
