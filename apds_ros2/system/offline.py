"""A whole APDS run with no ROS: the one composition (system/composition.py) run to its end,
giving the simulator's lockstep results byte for byte at a fraction of the cost
(test/system/test_composition.py and test_e2e.py compare the two). This is the ceiling the
ROS graph is measured against (bench/), and what the many-workload experiment runs on.
"""

from __future__ import annotations

from typing import Any

from apds_ros2.ecs.world import rounded
from apds_ros2.system.composition import Composition, OfflineOptions
from apds_ros2.track.geometry import Track

__all__ = ['OfflineOptions', 'results_equal', 'run_offline']


def run_offline(options: OfflineOptions | None = None, track: Track | None = None,
                max_steps: int | None = None) -> dict[str, Any]:
    """One run; returns what the simulator node's ``results()`` would."""
    return Composition(options, track).run(max_steps)


def results_equal(a: dict[str, Any], b: dict[str, Any]) -> bool:
    """Equal as the results files would be (floats rounded the same way)."""
    return rounded(a) == rounded(b)
