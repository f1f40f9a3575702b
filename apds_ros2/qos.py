"""QoS per topic, chosen once and used by every publisher and subscriber of that topic.

Three kinds (docs/architecture.md has the table):

* STATE: the latest value is what matters and a late joiner needs it (the package queue, the
  algorithm, the AGV command, availability): reliable + transient_local, depth 1.
* EVENT: every message counts exactly once and must not be replayed to a late joiner
  (pickups, deliveries, selections, new requests, simulator events): reliable + volatile,
  deep enough that a burst is never dropped.
* INBOX: requests from outside that must each be answered (/addRequest): reliable + volatile,
  keep all. A burst larger than any depth (a client adding hundreds of packages while the
  simulator is busy) is held, and the writer is slowed by reliability's flow control rather
  than older requests being pushed out of the reader unanswered. The simulator bounds what it
  holds per step itself (ecs/node.py MAX_PENDING_ADDS) and refuses the rest with a reason.
* STREAM: periodic samples (sensors, velocities, time, ticks): reliable + volatile, depth 10.
  Reliable rather than best-effort because lockstep mode counts every message
  (``apds_ros2.lockstep``); at 10-20 Hz on one host reliability costs nothing measurable.
"""

import re

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from apds_ros2 import constants as c

STATE = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=1,
    reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
EVENT = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=100,
    reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)
INBOX = QoSProfile(
    history=HistoryPolicy.KEEP_ALL,
    reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)
STREAM = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=10,
    reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)

TOPIC_QOS: dict[str, QoSProfile] = {
    c.REQUEST: STATE,
    c.ALGORITHM: STATE,
    c.RESULTS: STATE,
    c.CMD: STATE,
    c.AVAILABLE: STATE,
    c.DS_STATE: STATE,
    c.ADD_REQUEST: INBOX,
    c.PICKUP: EVENT,
    c.DELIVERED: EVENT,
    c.SELECTED: EVENT,
    c.EVENTS: EVENT,
    c.APDS_EVENTS: EVENT,
    c.LIFECYCLE_EVENTS: EVENT,
    c.ACK: EVENT,
    c.SS_READY: EVENT,
    c.TIME: STREAM,
    c.CLOCK: STREAM,
    c.TICK: STREAM,
    c.X_POSITION: STREAM,
    c.Y_POSITION: STREAM,
    c.ANGLE_POSITION: STREAM,
    c.ANGLE_POSITION_SPEC: STREAM,
    c.DISPLACEMENT: STREAM,
    c.X_VELOCITY: STREAM,
    c.Y_VELOCITY: STREAM,
    c.ANGULAR_VELOCITY: STREAM,
    c.AGV_STATE: STREAM,
    c.FLEET_STATE: STREAM,
}


_VEHICLE = re.compile(r'^/agv\d+(/.+)$')


def qos_for(topic: str) -> QoSProfile:
    """The QoS of a topic; a namespaced course topic (/1/AGVxVelocity) takes its base's."""
    if topic in TOPIC_QOS:
        return TOPIC_QOS[topic]
    fleet = _VEHICLE.match(topic)              # a fleet vehicle's own topic: /agv2/apds/cmd
    if fleet is not None and fleet.group(1) in TOPIC_QOS:
        return TOPIC_QOS[fleet.group(1)]
    base = '/' + topic.rstrip('/').rsplit('/', 1)[-1]
    return TOPIC_QOS.get(base, STREAM)


def fleet_reader(topic: str, writers: int) -> QoSProfile:
    """A reader's QoS of a STATE topic that ``writers`` publishers share (a fleet's DSs on
    /apds/available): the topic's, deep enough to hold one message of each, since keep-last 1
    on a keyless topic keeps one sample across all writers. Depth is the reader's own: it
    stays compatible with the writers' depth 1, and a late joiner still gets each writer's
    latest."""
    base = qos_for(topic)
    if writers <= 1:
        return base
    return QoSProfile(history=base.history, depth=max(base.depth, writers),
                      reliability=base.reliability, durability=base.durability)
