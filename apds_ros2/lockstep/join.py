"""Joining the lockstep barrier once a node's inputs are settled: shared by every node that
takes part (AGV, SS, DS), so that a respawned node joins a run under way without losing or
shifting a counted message (docs/lockstep.md)."""

from __future__ import annotations

import time
from collections.abc import Iterable

from rclpy.node import Node
from rclpy.subscription import Subscription

from apds_ros2.lockstep.participant import LockstepParticipant

JOIN_SETTLE_S = 0.25           # wall s between the inputs matching their writers and joining
JOIN_SETTLE_PARAMETER = ('join_settle', JOIN_SETTLE_S,
                         'wall s to wait, once every input has matched its writer, before '
                         'joining the lockstep barrier (a respawned node is given more)')


def join_when_settled(node: Node, gate: LockstepParticipant, inputs: Iterable[Subscription],
                      settle_s: float = JOIN_SETTLE_S) -> None:
    """Join the lockstep barrier once every subscription in ``inputs`` has matched a writer and
    ``settle_s`` more has passed.

    A node that joins a run under way (respawned) must be heard and must hear from the next
    tick on: the simulator opens the next step as soon as the join arrives, so the writers must
    already know this node's readers (DDS discovery runs both ways, and the settle time covers
    the other way), and the latched samples the node receives on subscribing must already be
    in: what a participant receives before it joins is the past, handed straight to the
    callbacks, while a sample arriving after the first tick would be taken for the next
    counted message of its topic and shift that topic by one."""
    if not gate.lockstep:
        return
    subs = list(inputs)
    state: dict[str, float | None] = {'matched_at': None}

    def poll() -> None:
        now = time.monotonic()
        if state['matched_at'] is None:
            if any(sub.get_publisher_count() == 0 for sub in subs):
                return
            state['matched_at'] = now
        if now - state['matched_at'] >= settle_s:
            node.destroy_timer(timer)
            gate.join()
    timer = node.create_timer(0.05, poll)
