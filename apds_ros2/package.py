"""The one package type of the APDS, and the one rule for a package that can be scheduled.

Every machine (SS, DS), the composition, the analysis and the nodes' message conversions
(``apds_ros2.messages``) speak of a package as this ``Package``; the simulator's record of
what became of one (``ecs.world.PackageRecord``) gives it with ``as_package()``. Units as
apds_interfaces/PackageRequest: feet, seconds of simulation time. Pure: no ROS.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

NO_PACKAGE = 0      # PackageRequest.ID_UNASSIGNED: no package, or an id not yet assigned


@dataclass(frozen=True)
class Package:
    """A package to carry from the pickup station to a house."""

    id: int
    house_number: int
    location_x: float       # ft
    location_y: float       # ft
    delivery_time: float    # s the AGV must stand at the house
    deadline: float         # s of simulation time
    arrival_time: float     # s of simulation time it entered the queue (NaN: not yet known)


def package_problem(p: Package) -> str | None:
    """Why ``p`` cannot be scheduled or carried, or None: the check every consumer of a
    package from outside its own process makes (SS queue, DS selection, checkpoints)."""
    if p.id == NO_PACKAGE:
        return 'id is unassigned'
    if not all(math.isfinite(v) for v in (p.location_x, p.location_y, p.delivery_time,
                                          p.deadline)):
        return 'non-finite location, delivery_time or deadline'
    if p.delivery_time < 0:
        return 'negative delivery_time'
    return None
