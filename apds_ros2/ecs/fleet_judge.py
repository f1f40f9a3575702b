"""The judge's watch over a fleet (docs/fleet.md, "What the judge checks"): how close the
vehicles come to each other, and whether the fleet still makes progress. Pure; the World calls
``observe`` at the end of every control step of a world with more than one vehicle (a
one-vehicle world has neither rule, and its record is as it always was).

**Safety violation**: two vehicles' centres closer than ``safety_distance`` ft. Each approach
counts once: the pair is in violation from the step it comes closer until the step it is apart
again. Checked once per control step (0.1 s): a vehicle moves at most 3 ft in one, far less
than the traffic rule's margin (fleet/traffic.py), and the closest separation seen is recorded
so that a near miss shows even when no rule was broken.

**Stall**: for ``stall_after`` s no vehicle moved, no vehicle stood out a delivery at its
house, and packages were waiting: nothing can happen any more without a change from outside
(a deadlock of the traffic rule would look like that). Declared once; the run ends
"stalled".
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

from apds_ros2.ecs.vehicle import Vehicle

DEFAULT_SAFETY_DISTANCE_FT = 20.0
DEFAULT_STALL_AFTER_S = 60.0


@dataclass
class FleetJudge:
    """``observe`` each step; the record is ``as_dict``."""

    safety_distance: float = DEFAULT_SAFETY_DISTANCE_FT
    stall_after: float = DEFAULT_STALL_AFTER_S
    violations: int = 0
    min_separation: float = math.inf
    stalls: int = 0
    stalled: dict[str, Any] | None = None
    progress_at: float = 0.0
    _close: set[tuple[int, int]] = field(default_factory=set)

    def __post_init__(self) -> None:
        for name in ('safety_distance', 'stall_after'):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ValueError(f'{name} must be a positive number, got {value!r}')

    def observe(self, t: float, vehicles: Sequence[Vehicle], progressing: bool,
                waiting: bool) -> list[tuple[str, str, str, int]]:
        """The step ending at ``t``: the events it decides, as (kind, reason, detail,
        vehicle). ``progressing``: a vehicle moved or stood out a delivery in this step;
        ``waiting``: packages are requested and not delivered."""
        events = []
        for i, a in enumerate(vehicles):
            for b in vehicles[i + 1:]:
                d = math.hypot(a.x - b.x, a.y - b.y)
                self.min_separation = min(self.min_separation, d)
                pair = (a.number, b.number)
                if d < self.safety_distance:
                    if pair not in self._close:
                        self._close.add(pair)
                        self.violations += 1
                        events.append(('safety_violation',
                                       f'vehicles {a.number} and {b.number} are {d:.1f} ft '
                                       f'apart, closer than {self.safety_distance:g} ft',
                                       f'at ({a.x:.1f}, {a.y:.1f}) and ({b.x:.1f}, {b.y:.1f})',
                                       a.number))
                else:
                    self._close.discard(pair)
        if progressing or not waiting:
            self.progress_at = t
        elif self.stalled is None and t - self.progress_at >= self.stall_after - 1e-9:
            self.stalls += 1
            self.stalled = {'time': t, 'since': self.progress_at}
            events.append(('stall', f'no vehicle moved or delivered for {self.stall_after:g} s '
                                    'while packages wait', f'since t={self.progress_at:.1f} s',
                           0))
        return events

    def as_dict(self) -> dict[str, Any]:
        return {'safety_distance': self.safety_distance, 'safety_violations': self.violations,
                'min_separation': None if math.isinf(self.min_separation)
                else self.min_separation,
                'stall_after': self.stall_after, 'stalls': self.stalls, 'stalled': self.stalled}
