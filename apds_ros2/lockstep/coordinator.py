"""The simulator's side of the lockstep barrier (the protocol is in docs/lockstep.md).

The coordinator keeps the member list (nodes that sent KIND_JOIN), each member's cumulative
publish counts from its latest ack, and the simulator's own counts. Step k is complete when
every member has acked k and the simulator holds, on each topic it consumes, as many messages
as were published; only then are exactly those messages handed to the simulator's callbacks,
so the world's step k+1 sees the same inputs in every run.

A member that does not ack within ``ack_timeout_s`` of wall time is dropped (reported by
``on_dropped``) so that a dead node cannot freeze the world; it may join again.

The totals run: every own publish and every ack adds its difference to one list of counts, in
the order topics were first counted (the *layout*). A tick carries that list by position; the
topic names go out only when the layout has grown or a member's ack shows it holds an older
one (it joined, or restarted), because the names are most of a tick's deserialisation.

A member whose latest ack says it is idle (it promises to publish and hold nothing until a
step brings it input) is waited for only in the steps that bring it input: those in which
the totals of the topics it consumes have moved since the previous tick, and every
``IDLE_ACK_PERIOD``-th step (a dead member is still dropped). It acks exactly those (it
delivers a message in the first, and only in them: exact-count release).
"""

from __future__ import annotations

import time
from array import array
from collections import deque
from collections.abc import Callable, Iterable
from typing import Any

from rclpy.node import Node
from rclpy.publisher import Publisher
from rclpy.subscription import Subscription

from apds_interfaces.msg import LockstepAck, LockstepTick
from apds_ros2 import constants as c
from apds_ros2.lockstep.participant import (
    DONE,
    IDLE_ACK_PERIOD,
    JOIN,
    LEAVE,
    WAKE,
    publish_now,
)
from apds_ros2.qos import qos_for


class LockstepCoordinator:
    """Runs the barrier for the simulator node; see the module docstring."""

    def __init__(self, node: Node, *, expected: Iterable[str], ack_timeout_s: float,
                 on_dropped: Callable[[str, str], None],
                 on_progress: Callable[[], None], callback_group: Any = None) -> None:
        self._node = node
        self._expected = {self._qualify(n) for n in expected}
        self._timeout = ack_timeout_s
        self._on_dropped = on_dropped
        self._on_progress = on_progress
        self._group = callback_group
        self.members: dict[str, set[str]] = {}        # node -> gated topics it consumes
        # The layout: every topic counted so far, in the order first counted, and the totals.
        self._topics: list[str] = []
        self._slot_of: dict[str, int] = {}
        self._totals: list[int] = []
        self._layout = 1                              # the layout's number, as ticks carry it
        self._grown = False                           # topics added since the last tick
        self._announced = 0                           # the layout the last tick carried
        self._stale: set[str] = set()                 # acked with an older layout: announce
        # Per node that joined: the slot of each of its topics, and its counts as last acked.
        # A node joining again (restarted) counts from zero; its old counts stay in the totals.
        self._member_slots: dict[str, list[int]] = {}
        self._member_counts: dict[str, array] = {}
        self._own_slot: dict[Publisher, int] = {}
        self._own: set[str] = set()
        self._declared_own: set[str] = set()
        self._waiting: set[str] = set()               # members yet to ack the open step
        self._idle: set[str] = set()                  # members whose latest ack said idle
        self._input_slots: dict[str, list[int]] = {}  # slots of the topics each consumes
        self._input_mark: dict[str, int] = {}         # their total at the last tick
        self._input_now: set[str] = set()             # members the open step brings input
        self._welcome: list[str] = []                 # joined since the last tick
        self._welcomed_at: dict[str, int] = {}        # the tick that answered each join
        self.acks_received = 0                        # every ack taken (for the benchmarks)
        self._step = -1
        self._step_started = time.monotonic()
        self._gated: dict[str, Callable[[Any], None]] = {}
        self._gated_order: list[str] = []             # released in name order
        self._buffer: dict[str, deque[Any]] = {}
        self._delivered: dict[str, int] = {}
        self._tick = LockstepTick(check_fields=False)  # reused: publish() serialises at once
        self._tick_pub = node.create_publisher(LockstepTick, c.TICK, qos_for(c.TICK))
        self._ack_sub = node.create_subscription(
            LockstepAck, c.ACK, self._on_ack, qos_for(c.ACK), callback_group=callback_group)

    @staticmethod
    def _qualify(name: str) -> str:
        return name if name.startswith('/') else '/' + name

    def _slot(self, topic: str) -> int:
        """The topic's position in the layout, which grows by it if it is new."""
        slot = self._slot_of.get(topic)
        if slot is None:
            slot = self._slot_of[topic] = len(self._topics)
            self._topics.append(topic)
            self._totals.append(0)
            self._grown = True
        return slot

    # --- the simulator's own traffic -----------------------------------------------------
    def subscribe(self, msg_type: Any, topic: str, callback: Callable[[Any], None]) -> Subscription:
        """A topic the simulator consumes: buffered, released only at step boundaries."""
        self._gated[topic] = callback
        self._gated_order = sorted(self._gated)
        self._buffer[topic] = deque()
        self._delivered[topic] = 0

        def buffered(msg: Any, topic: str = topic) -> None:
            self._buffer[topic].append(msg)
            self._on_progress()
        return self._node.create_subscription(
            msg_type, topic, buffered, qos_for(topic), callback_group=self._group)

    def publish(self, publisher: Publisher, msg: Any) -> None:
        publish_now(publisher, msg)
        slot = self._own_slot.get(publisher)
        if slot is None:
            topic = publisher.topic_name
            self._own.add(topic)
            slot = self._own_slot[publisher] = self._slot(topic)
        self._totals[slot] += 1

    # --- barrier ----------------------------------------------------------------------------
    def totals(self) -> dict[str, int]:
        """Cumulative messages per topic from the simulator and every member, ever."""
        return dict(zip(self._topics, self._totals, strict=True))

    def ready_to_start(self) -> bool:
        """Every expected node has joined and the simulator's topics reach each member."""
        if not self._expected <= set(self.members):
            return False
        for topic in {t for topics in self.members.values() for t in topics}:
            readers = sum(topic in topics for topics in self.members.values())
            if topic in self._own_topics() and self._node.count_subscribers(topic) < readers:
                return False
        return True

    def missing(self) -> list[str]:
        """Expected nodes that have not joined yet (for start-up progress lines)."""
        return sorted(self._expected - set(self.members))

    def _own_topics(self) -> set[str]:
        return self._own | self._declared_own

    def declare_own_topics(self, topics: Iterable[str]) -> None:
        """Topics the simulator publishes, so the start-up check knows them before step 0."""
        self._declared_own = set(topics)

    def publish_tick(self, step: int, sim_time: float) -> None:
        """Open step ``step``: every member must ack it before the next one."""
        self._step = step
        self._step_started = time.monotonic()
        totals, marks, idle = self._totals, self._input_mark, self._idle
        inputs = set()
        for name in self.members:
            mark = sum(map(totals.__getitem__, self._input_slots[name]))
            if marks.get(name) != mark:
                marks[name] = mark
                inputs.add(name)
        self._input_now = inputs
        if step % IDLE_ACK_PERIOD == 0:
            self._waiting = set(self.members)
        else:
            self._waiting = {name for name in self.members if name not in idle or name in inputs}
        if self._grown:
            self._grown = False
            self._layout += 1
        tick = self._tick
        tick.step, tick.time, tick.layout = step, float(sim_time), self._layout
        announce = self._layout != self._announced or bool(self._stale)
        tick.topics = list(self._topics) if announce else []
        tick.counts = array('Q', self._totals)
        tick.joined, self._welcome = self._welcome, []
        for name in tick.joined:
            self._welcomed_at[name] = step
        self._announced = self._layout
        publish_now(self._tick_pub, tick)

    def step_complete(self) -> bool:
        """All members acked and all their messages to us arrived; if so, hand them over."""
        if self._waiting:
            return False
        totals, slot_of, buffer, delivered = self._totals, self._slot_of, self._buffer, \
            self._delivered
        due = []
        for topic in self._gated_order:
            slot = slot_of.get(topic)
            want = (0 if slot is None else totals[slot]) - delivered[topic]
            if want > len(buffer[topic]):
                return False
            if want > 0:
                due.append((topic, want))
        for topic, n in due:
            buf, callback = buffer[topic], self._gated[topic]
            for _ in range(n):
                delivered[topic] += 1
                callback(buf.popleft())
        return True

    def check_timeouts(self) -> None:
        """Drop members that have not acked the open step within the timeout."""
        if self._step < 0 or time.monotonic() - self._step_started < self._timeout:
            return
        for name in sorted(self._waiting):
            self.members.pop(name, None)
            self._stale.discard(name)
            self._idle.discard(name)
            self._on_dropped(name, f'no ack for step {self._step} within {self._timeout:.1f} s')
        self._waiting.clear()
        self._on_progress()

    @property
    def step(self) -> int:
        return self._step

    def stall_report(self) -> str:
        """Why the open step does not close: members yet to ack, messages counted not here."""
        waiting = sorted(self._waiting)
        totals = self.totals()
        short = {t: totals.get(t, 0) - self._delivered[t] - len(self._buffer[t])
                 for t in self._gated}
        short = {t: n for t, n in short.items() if n > 0}
        return (f'no ack yet from {", ".join(waiting) or "no one"}; messages counted but not '
                f'received: {short or "none"}')

    def _on_ack(self, ack: LockstepAck) -> None:
        self.acks_received += 1
        name, kind = ack.node, ack.kind
        if kind == JOIN:
            self.members[name] = set(ack.subscribed)
            self._input_slots[name] = [self._slot(t) for t in ack.subscribed]
            self._input_mark.pop(name, None)     # its first tick counts as bringing input
            self._idle.discard(name)
            self._welcomed_at.pop(name, None)
            if name not in self._welcome:
                self._welcome.append(name)
            self._member_slots[name] = [self._slot(t) for t in ack.topics]
            self._member_counts[name] = array('Q', [0]) * len(ack.topics)
            self._count(name, ack)
            # It never saw the open step's tick: wait for it from the next step on.
            self._waiting.discard(name)
        elif name in self._member_slots:
            if ack.topics:                       # its list grew: new topics at the end
                self._member_slots[name] = [self._slot(t) for t in ack.topics]
                counts = self._member_counts[name]
                counts.extend([0] * (len(ack.topics) - len(counts)))
            if kind == LEAVE:
                self._count(name, ack)
                self.members.pop(name, None)
                self._waiting.discard(name)
                self._stale.discard(name)
                self._idle.discard(name)
                self._on_progress()
                return
            if name in self.members:             # a dropped node's publishes no longer count
                self._count(name, ack)
                if (kind == WAKE or not ack.idle
                        or int(ack.step) < self._welcomed_at.get(name, self._step + 1)):
                    self._idle.discard(name)
                else:
                    self._idle.add(name)
                    if name not in self._input_now and self._step % IDLE_ACK_PERIOD:
                        # Idle since a step before the open one, which brings it nothing: an
                        # ack that came after this step opened; do not wait for it here.
                        self._waiting.discard(name)
                if kind == DONE and int(ack.step) == self._step:
                    self._waiting.discard(name)
        else:
            return
        if ack.layout != self._announced:
            self._stale.add(name)
        else:
            self._stale.discard(name)
        self._on_progress()

    def _count(self, name: str, ack: LockstepAck) -> None:
        """Add what the member published since its last ack to the totals."""
        old, new = self._member_counts[name], ack.counts
        if old == new:
            return
        if len(new) != len(old):
            self._node.get_logger().error(
                f'lockstep: {name} acked {len(new)} counts for {len(old)} topics; ignored')
            return
        totals, slots = self._totals, self._member_slots[name]
        for i, n in enumerate(new):
            if n != old[i]:
                totals[slots[i]] += n - old[i]
                old[i] = n
