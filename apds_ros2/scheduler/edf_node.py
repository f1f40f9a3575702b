"""The EDF scheduling-service node: earliest deadline first (Horn), due soonest goes first."""

from apds_ros2 import constants as c
from apds_ros2.node_support import run_node
from apds_ros2.scheduler.node import SchedulerNode


class EdfSchedulerNode(SchedulerNode):
    """SS under EDF, named ``constants.SS_EDF_NODE``."""

    ALGORITHM = c.EDF
    NODE_NAME = c.SS_EDF_NODE


def main(args: list[str] | None = None) -> None:
    run_node(EdfSchedulerNode, args)
