"""What the report reads from a bag: which topics, of which types, and which it cannot do
without. The types are the simulator's (apds_ros2/ecs/node.py); a bag whose topic of one of
these names has another type is not a bag of this system (test/replay checks the table against
the message classes)."""

from __future__ import annotations

from typing import Final

from apds_ros2 import constants as c

FLOAT64: Final = 'std_msgs/msg/Float64'
RUN_RESULTS: Final = 'apds_interfaces/msg/RunResults'
SIM_EVENT: Final = 'apds_interfaces/msg/SimEvent'
PACKAGE_QUEUE: Final = 'apds_interfaces/msg/PackageQueue'

# The pose samples, one per step, and the column of the record's trace each equals.
POSES: Final = {c.X_POSITION: 'x', c.Y_POSITION: 'y', c.ANGLE_POSITION: 'theta',
                c.ANGLE_POSITION_SPEC: 'theta', c.DISPLACEMENT: 'e', c.TIME: 't'}

TYPES: Final = {
    c.RESULTS: RUN_RESULTS,
    c.EVENTS: SIM_EVENT,
    c.REQUEST: PACKAGE_QUEUE,
    c.ALGORITHM: 'std_msgs/msg/String',
    c.CLOCK: 'rosgraph_msgs/msg/Clock',
    **{topic: FLOAT64 for topic in POSES},
}

# Without these the record cannot be checked (or there is none): why each is needed.
REQUIRED: Final = {
    c.RESULTS: "the simulator's record of the run: the run did not end while recording",
    c.EVENTS: "the simulator's events, which the record's pick-ups and drop-offs must match",
    c.REQUEST: 'the package queue, which the record must account for',
    c.X_POSITION: "the pose samples, which the record's trace must equal",
    c.Y_POSITION: "the pose samples, which the record's trace must equal",
    c.DISPLACEMENT: "the displacement samples, which the record's trace must equal",
}

# SimEvent's kinds (apds_interfaces/msg/SimEvent.msg) that the record's package times match.
KIND_PICKED_UP: Final = 1
KIND_DELIVERED: Final = 2
