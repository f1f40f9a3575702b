"""The ``lifecycle_manager`` node: the generic lifecycle manager (lifecycle.py) over the APDS's
nodes, with the APDS coordinator (coordinator.py) as its hooks: the SS that /algorithm names
is the active one, the FCFS/EDF switch hands the queue over, a respawned node gets its
checkpoint, and in lockstep the manager takes part in the barrier.
"""

from __future__ import annotations

from apds_ros2 import constants as c
from apds_ros2.manager.coordinator import ApdsCoordinator
from apds_ros2.manager.lifecycle import LifecycleManager, Respawn
from apds_ros2.node_support import run_node

APDS_NODES = [c.AGV_NODE, c.SS_FCFS_NODE, c.SS_EDF_NODE, c.DS_NODE]   # in bring-up order


class LifecycleManagerNode(LifecycleManager):
    """Brings the APDS up and down, switches the active SS, and watches the nodes' health."""

    def __init__(self, *, respawn: Respawn | None = None, **kwargs) -> None:
        super().__init__(c.MANAGER_NODE, APDS_NODES, respawn=respawn, **kwargs)
        self.coordinator = ApdsCoordinator(self)
        self.hooks = self.coordinator

    @property
    def algorithm(self) -> str | None:
        """The algorithm in force (its SS node is the active one); None before bring-up."""
        return self.coordinator.algorithm

    @property
    def active_ss(self) -> str | None:
        return self.coordinator.active_ss

    @property
    def switches(self) -> int:
        return self.coordinator.switches

    @property
    def refused_algorithms(self) -> int:
        return self.coordinator.refused_algorithms


def main(args: list[str] | None = None) -> None:
    run_node(LifecycleManagerNode, args)
