"""The simulator's side of the lockstep barrier (the protocol is in docs/lockstep.md).

The coordinator keeps the member list (nodes that sent KIND_JOIN), each member's cumulative
publish counts from its latest ack, and the simulator's own counts. Step k is complete when
every member has acked k and the simulator holds, on each topic it consumes, as many messages
as were published; only then are exactly those messages handed to the simulator's callbacks,
so the world's step k+1 sees the same inputs in every run.

A member that does not ack within ``ack_timeout_s`` of wall time is dropped (reported by
``on_dropped``) so that a dead node cannot freeze the world; it may join again.
"""

from __future__ import annotations

import time
from collections import deque
from collections.abc import Callable, Iterable
from typing import Any

from rclpy.node import Node
from rclpy.publisher import Publisher
from rclpy.subscription import Subscription

from apds_interfaces.msg import LockstepAck, LockstepTick
from apds_ros2 import constants as c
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
        self._member_counts: dict[str, dict[str, int]] = {}
        self._own: dict[str, int] = {}
        self._retired: dict[str, int] = {}            # counts of members that joined again
        self._declared_own: set[str] = set()
        self._acked: set[str] = set()
        self._step = -1
        self._step_started = time.monotonic()
        self._gated: dict[str, Callable[[Any], None]] = {}
        self._buffer: dict[str, deque[Any]] = {}
        self._delivered: dict[str, int] = {}
        self._tick_pub = node.create_publisher(LockstepTick, c.TICK, qos_for(c.TICK))
        self._ack_sub = node.create_subscription(
            LockstepAck, c.ACK, self._on_ack, qos_for(c.ACK), callback_group=callback_group)

    @staticmethod
    def _qualify(name: str) -> str:
        return name if name.startswith('/') else '/' + name

    # --- the simulator's own traffic -----------------------------------------------------
    def subscribe(self, msg_type: Any, topic: str, callback: Callable[[Any], None]) -> Subscription:
        """A topic the simulator consumes: buffered, released only at step boundaries."""
        self._gated[topic] = callback
        self._buffer[topic] = deque()
        self._delivered[topic] = 0

        def buffered(msg: Any, topic: str = topic) -> None:
            self._buffer[topic].append(msg)
            self._on_progress()
        return self._node.create_subscription(
            msg_type, topic, buffered, qos_for(topic), callback_group=self._group)

    def publish(self, publisher: Publisher, msg: Any) -> None:
        publisher.publish(msg)
        topic = publisher.topic_name
        self._own[topic] = self._own.get(topic, 0) + 1

    # --- barrier ----------------------------------------------------------------------------
    def totals(self) -> dict[str, int]:
        """Cumulative messages per topic from the simulator and every member, ever."""
        out = dict(self._own)
        for counts in (self._retired, *self._member_counts.values()):
            for topic, n in counts.items():
                out[topic] = out.get(topic, 0) + n
        return out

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
        return set(self._own) | self._declared_own

    def declare_own_topics(self, topics: Iterable[str]) -> None:
        """Topics the simulator publishes, so the start-up check knows them before step 0."""
        self._declared_own = set(topics)

    def publish_tick(self, step: int, sim_time: float) -> None:
        """Open step ``step``: every member must ack it before the next one."""
        self._step = step
        self._acked = set()
        self._step_started = time.monotonic()
        tick = LockstepTick(step=step, time=sim_time)
        totals = self.totals()
        tick.topics = sorted(totals)
        tick.counts = [totals[t] for t in tick.topics]
        self._tick_pub.publish(tick)

    def step_complete(self) -> bool:
        """All members acked and all their messages to us arrived; if so, hand them over."""
        if not set(self.members) <= self._acked:
            return False
        totals = self.totals()
        due = {}
        for topic in self._gated:
            want = totals.get(topic, 0) - self._delivered[topic]
            if want > len(self._buffer[topic]):
                return False
            due[topic] = max(0, want)
        for topic in sorted(due):
            buf, callback = self._buffer[topic], self._gated[topic]
            for _ in range(due[topic]):
                self._delivered[topic] += 1
                callback(buf.popleft())
        return True

    def check_timeouts(self) -> None:
        """Drop members that have not acked the open step within the timeout."""
        if self._step < 0 or time.monotonic() - self._step_started < self._timeout:
            return
        for name in sorted(set(self.members) - self._acked):
            self.members.pop(name, None)
            self._on_dropped(name, f'no ack for step {self._step} within {self._timeout:.1f} s')
        self._on_progress()

    @property
    def step(self) -> int:
        return self._step

    def stall_report(self) -> str:
        """Why the open step does not close: members yet to ack, messages counted not here."""
        waiting = sorted(set(self.members) - self._acked)
        totals = self.totals()
        short = {t: totals.get(t, 0) - self._delivered[t] - len(self._buffer[t])
                 for t in self._gated}
        short = {t: n for t, n in short.items() if n > 0}
        return (f'no ack yet from {", ".join(waiting) or "no one"}; messages counted but not '
                f'received: {short or "none"}')

    def _on_ack(self, ack: LockstepAck) -> None:
        name = ack.node
        counts = dict(zip(ack.topics, ack.counts, strict=True))
        if ack.kind == LockstepAck.KIND_JOIN:
            # A node joining again under the same name (restarted) counts from zero again.
            for topic, n in self._member_counts.pop(name, {}).items():
                self._retired[topic] = self._retired.get(topic, 0) + n
            self.members[name] = set(ack.subscribed)
            self._member_counts[name] = counts
            # It never saw the open step's tick: wait for it from the next step on.
            self._acked.add(name)
        elif ack.kind == LockstepAck.KIND_LEAVE:
            self.members.pop(name, None)
            self._member_counts[name] = counts
        elif ack.kind == LockstepAck.KIND_DONE and name in self.members:
            self._member_counts[name] = counts
            if int(ack.step) == self._step:
                self._acked.add(name)
        self._on_progress()
