"""The FCFS scheduling-service node: first come, first served, in arrival order."""

from apds_ros2 import constants as c
from apds_ros2.node_support import run_node
from apds_ros2.scheduler.node import SchedulerNode


class FcfsSchedulerNode(SchedulerNode):
    """SS under FCFS, named ``constants.SS_FCFS_NODE``."""

    ALGORITHM = c.FCFS
    NODE_NAME = c.SS_FCFS_NODE


def main(args: list[str] | None = None) -> None:
    run_node(FcfsSchedulerNode, args)
