"""The ros_shim endpoint for tests: one import for what shim and bridge tests start and check.

The pieces themselves live in the package because ``./apds flood`` and ``./apds run`` need
them too (described once): the in-process simulator + endpoint and the second DDS domain in
``apds_ros2.tools.sim_endpoint``, the malformed-request flood and its checks in
``apds_ros2.tools.flood``.
"""

from __future__ import annotations

from apds_ros2.tools.flood import FLOOD_AFTER, FLOOD_PACKAGES, flood_check, parse_reply
from apds_ros2.tools.sim_endpoint import (
    SimEndpoint,
    Spinner,
    scenario_file,
    second_domain,
    sim_endpoint,
)

__all__ = ['FLOOD_AFTER', 'FLOOD_PACKAGES', 'SimEndpoint', 'Spinner', 'flood_check',
           'parse_reply', 'scenario_file', 'second_domain', 'sim_endpoint']
