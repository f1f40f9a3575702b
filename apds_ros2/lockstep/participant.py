"""A node's side of the lockstep barrier (the protocol is in docs/lockstep.md).

In lockstep mode the simulator publishes step k's data, then a LockstepTick carrying, per
topic, how many messages every lockstep publisher has sent so far. A participant buffers what
its gated subscriptions receive and, once it holds at least that many on each topic, hands
exactly that many to the node's callbacks, lets the node react once, and acks with its own
publish counts. Messages beyond the count belong to the next step and wait for it. Because
every gated topic has a single writer at a time and DDS keeps one writer's order, each
reaction sees exactly the same inputs run after run, whatever the machine's speed.

Ticks give their counts by position in a numbered topic list (the layout), which a tick
carries only when it changes or a member lacks it; a participant learns it from any tick that
does, joined or not, and its acks carry the layout it holds so the simulator can tell. Its own
counts go by position in its own topic list (first published first), sent with the JOIN ack
and whenever it grows.

A node that is often idle (the SS not in use, the lifecycle manager between switches) passes
``idle``: a promise, asked after each reaction, that until a step brings it input it will
publish nothing and hold nothing. While that holds, it acks only the steps that bring it input
(the simulator, which counts every message, knows which those are) and every
``IDLE_ACK_PERIOD``-th step (so that a dead one is still dropped); ``hold()`` outside such
a step first tells the simulator it is awake (KIND_WAKE). Until a tick names it in
``joined`` (the first step the simulator waits for it in) it acks every step, idle or not:
the ticks before that one were opened before the simulator had its join.

In real-time mode the same node code runs unchanged: callbacks are called as messages arrive
and the node reacts on every /time message.
"""

from __future__ import annotations

from array import array
from collections import deque
from collections.abc import Callable
from typing import Any

from rclpy.lifecycle import LifecyclePublisher
from rclpy.node import Node
from rclpy.publisher import Publisher
from rclpy.subscription import Subscription
from std_msgs.msg import Float64

from apds_interfaces.msg import LockstepAck, LockstepTick
from apds_ros2 import constants as c
from apds_ros2.qos import qos_for

StepCallback = Callable[[int, float], None]
JOIN_POLL_PERIOD_S = 0.05
IDLE_ACK_PERIOD = 10       # an idle member acks every step k with k % this == 0 all the same,
                           # so that one that has died is still found out (and dropped)
# The ack kinds as plain ints: LockstepAck.KIND_* is a metaclass property, a Python call on
# every read, and these are read several times per ack on both sides.
JOIN, DONE, LEAVE, WAKE = (LockstepAck.KIND_JOIN, LockstepAck.KIND_DONE,
                           LockstepAck.KIND_LEAVE, LockstepAck.KIND_WAKE)


def publish_now(publisher: Publisher, msg: Any) -> None:
    """``publisher.publish(msg)`` without rclpy's Python wrapper (a ``with handle`` block and an
    isinstance test: about a quarter of a small message's publish, and a lockstep step makes
    ~10). The message type is checked here, more cheaply; a destroyed publisher raises, as
    before. For lockstep's counted publishes only: in real time tracers may wrap publish()."""
    if type(msg) is not publisher.msg_type:
        raise TypeError(f'{publisher.topic_name} takes {publisher.msg_type}, not {type(msg)}')
    publisher.handle.publish(msg)


class LockstepParticipant:
    """Gates a node's inputs and reactions on the simulator's ticks.

    ``on_step(step, time)`` is the node's one reaction per tick (step is -1 in real time).
    Create in on_configure, ``close()`` in on_cleanup/on_shutdown.
    """

    def __init__(self, node: Node, *, lockstep: bool, on_step: StepCallback,
                 callback_group: Any = None, idle: Callable[[], bool] | None = None) -> None:
        self._node = node
        self.lockstep = lockstep
        self._on_step = on_step
        self._idle = idle
        self._idle_sent = False                  # our latest ack said idle
        self._welcomed = False                   # a tick has answered our join
        self._group = callback_group
        self._subs: list[Subscription] = []
        self._gated: dict[str, Callable[[Any], None]] = {}
        self._gated_order: list[str] = []
        self._buffer: dict[str, deque[Any]] = {}
        self._received: dict[str, int] = {}
        self._delivered: dict[str, int] = {}
        self._offset: dict[str, int] = {}
        self._published: dict[str, int] = {}    # in the order first published
        self._sent_topics = 0                    # how many of them the simulator has been told
        self._topics: dict[int, str] = {}        # id(publisher) -> its topic, cached
        self._layout = 0                         # the tick layout held (0: none yet)
        self._layout_slot: dict[str, int] = {}   # its topics' positions
        self._ack = LockstepAck(node=node.get_fully_qualified_name(), check_fields=False)
        self._pending: LockstepTick | None = None
        self._pending_counts: list[int] = []    # per gated topic (name order): received by
                                                 # this tick's count, the offset taken off
        self._slots: list[int] | None = None     # per gated topic, its layout slot (-1: none)
        self._held_step: int | None = None
        self._hold = False
        self._joined = False
        self._needs_resync = False
        self._seen_tick_before_join = False
        self._first_tick_after_join = False
        self._last_step = -1
        self._ack_pub: Publisher | None = None
        self._join_timer = None
        if lockstep:
            self._ack_pub = node.create_publisher(LockstepAck, c.ACK, qos_for(c.ACK))
            self._subs.append(node.create_subscription(
                LockstepTick, c.TICK, self._on_tick, qos_for(c.TICK),
                callback_group=callback_group))
        else:
            self._subs.append(node.create_subscription(
                Float64, c.TIME, self._on_time, qos_for(c.TIME), callback_group=callback_group))

    # --- wiring ---------------------------------------------------------------------------
    def subscribe(self, msg_type: Any, topic: str, callback: Callable[[Any], None],
                  qos: Any = None) -> Subscription:
        """Subscribe with the topic's QoS (or ``qos``); in lockstep the callback is gated by the
        ticks."""
        qos = qos if qos is not None else qos_for(topic)
        if self.lockstep:
            self._gated[topic] = callback
            self._gated_order = sorted(self._gated)      # released in name order
            self._slots = None
            self._buffer[topic] = deque()
            self._received[topic] = 0
            self._delivered[topic] = 0
            self._offset[topic] = 0

            def buffered(msg: Any, topic: str = topic) -> None:
                self._received[topic] += 1
                if self._joined:
                    self._buffer[topic].append(msg)
                    self._try_release()
                else:
                    # Not a member (yet): nothing waits on us, so pass straight through.
                    self._delivered[topic] += 1
                    callback(msg)
            sub = self._node.create_subscription(
                msg_type, topic, buffered, qos, callback_group=self._group)
        else:
            sub = self._node.create_subscription(
                msg_type, topic, callback, qos, callback_group=self._group)
        self._subs.append(sub)
        return sub

    def publish(self, publisher: Publisher, msg: Any) -> None:
        """Publish and count it (an inactive lifecycle publisher sends nothing, counts nothing)."""
        if isinstance(publisher, LifecyclePublisher) and not publisher.is_activated:
            return
        if self.lockstep:
            publish_now(publisher, msg)
        else:                          # real time: the plain path, which tracers may wrap
            publisher.publish(msg)
        topic = self._topics.get(id(publisher))
        if topic is None:
            topic = self._topics[id(publisher)] = publisher.topic_name
        self._published[topic] = self._published.get(topic, 0) + 1

    def join(self) -> None:
        """Ask to be waited for, once every gated subscription has matched a publisher."""
        if not self.lockstep or self._joined or self._join_timer is not None:
            return
        self._join_timer = self._node.create_timer(
            JOIN_POLL_PERIOD_S, self._try_join, callback_group=self._group)
        self._try_join()

    def close(self) -> None:
        """Leave the barrier and destroy what this participant created."""
        if self._joined and self._ack_pub is not None:
            self._send(LEAVE, self._last_step)
        self._joined = False
        if self._join_timer is not None:
            self._node.destroy_timer(self._join_timer)
            self._join_timer = None
        for sub in self._subs:
            self._node.destroy_subscription(sub)
        self._subs.clear()
        if self._ack_pub is not None:
            self._node.destroy_publisher(self._ack_pub)
            self._ack_pub = None

    # --- holding a step (the lifecycle manager during an algorithm switch) ---------------
    def hold(self) -> None:
        """Withhold the ack of the step being reacted to (or the next) until ``release()``."""
        self._hold = True
        if self._idle_sent and self._joined and self._ack_pub is not None:
            # The simulator may not be waiting for us: from its next step on it will.
            self._send(WAKE, self._last_step)

    def release(self) -> None:
        """Send the withheld ack, if any."""
        self._hold = False
        if self._held_step is not None:
            step, self._held_step = self._held_step, None
            self._send(DONE, step)

    @property
    def joined(self) -> bool:
        return self._joined

    def published_count(self, topic: str) -> int:
        return self._published.get(topic, 0)

    # --- internals ------------------------------------------------------------------------
    def _try_join(self) -> None:
        if any(self._node.count_publishers(topic) == 0 for topic in self._gated):
            return
        self._node.destroy_timer(self._join_timer)
        self._join_timer = None
        self._joined = True
        self._first_tick_after_join = True
        self._send(JOIN, self._last_step)

    def _on_time(self, msg: Float64) -> None:
        self._on_step(-1, float(msg.data))

    def _on_tick(self, tick: LockstepTick) -> None:
        if tick.topics:
            self._layout = int(tick.layout)
            self._layout_slot = {topic: i for i, topic in enumerate(tick.topics)}
            self._slots = None
        if not self._joined or tick.layout != self._layout:
            # Not a member yet, or a tick opened before the simulator had our join (it does
            # not wait for us there) whose layout we do not hold: the past, as before joining.
            self._seen_tick_before_join = True
            self._last_step = int(tick.step)
            return
        if not self._welcomed and self._ack.node in tick.joined:
            self._welcomed = True                # from this step on our acks may say idle
        if self._slots is None:
            self._slots = [self._layout_slot.get(topic, -1) for topic in self._gated_order]
        counts = tick.counts
        due = [counts[i] if i >= 0 else 0 for i in self._slots]
        if self._first_tick_after_join:
            self._first_tick_after_join = False
            # Joined after the run started (a restarted node): our subscriptions missed what
            # was published before them, so count from this tick on.
            self._needs_resync = self._seen_tick_before_join or tick.step > 0
        if self._needs_resync:
            self._needs_resync = False
            due_of = dict(zip(self._gated_order, due, strict=True))
            for topic in self._gated:
                self._offset[topic] = due_of[topic] - self._received[topic]
                self._deliver(topic, len(self._buffer[topic]))
        offset = self._offset
        self._pending = tick
        self._pending_counts = [n - offset[topic]
                                for topic, n in zip(self._gated_order, due, strict=True)]
        self._try_release()

    def _try_release(self) -> None:
        tick = self._pending
        if tick is None:
            return
        delivered, buffer = self._delivered, self._buffer
        due = []
        for topic, n in zip(self._gated_order, self._pending_counts, strict=True):
            want = n - delivered[topic]
            if want > len(buffer[topic]):
                return
            if want > 0:
                due.append((topic, want))
        self._pending = None
        for topic, n in due:
            self._deliver(topic, n)
        step = int(tick.step)
        self._last_step = step
        self._on_step(step, float(tick.time))
        if self._hold:
            self._held_step = step
        elif due or not self._idle_sent or step % IDLE_ACK_PERIOD == 0:
            self._send(DONE, step)      # the steps the simulator waits in

    def _deliver(self, topic: str, n: int) -> None:
        buf, callback = self._buffer[topic], self._gated[topic]
        for _ in range(n):
            self._delivered[topic] += 1
            callback(buf.popleft())

    def _send(self, kind: int, step: int) -> None:
        ack = self._ack            # one message reused: publish() serialises it at once
        idle = (kind == DONE and self._welcomed and self._idle is not None
                and not self._hold and bool(self._idle()))
        self._idle_sent = idle
        ack.kind, ack.step, ack.layout, ack.idle = kind, max(0, step), self._layout, idle
        published = self._published
        if kind != DONE or len(published) != self._sent_topics:
            ack.topics = list(published)
            self._sent_topics = len(published)
        else:
            ack.topics = []
        ack.counts = array('Q', published.values())
        ack.subscribed = sorted(self._gated) if kind == JOIN else []
        publish_now(self._ack_pub, ack)
