"""The ECS world's records: a rule's decision, an event, and a package's record. Pure; kept
apart from the World (``world``, which re-exports them) so the rules and what they write down
can be read on their own. The checks of values shared by both are here too.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

from apds_ros2.package import Package

# Event kinds (the node maps them onto apds_interfaces/SimEvent.KIND_*); OFF_TRACK,
# BACK_ON_TRACK and LOST are the judge's (judge.py).
ARRIVED = 'arrived'
PICKED_UP = 'picked_up'
DELIVERED = 'delivered'
REFUSED = 'refused'
ALGORITHM = 'algorithm'
LOCKSTEP_DROPPED = 'lockstep_dropped'   # a lockstep member was dropped (node-level)
# A fleet's (fleet_judge.py): two vehicles closer than the safety distance; no progress.
SAFETY = 'safety_violation'
STALL = 'stall'
STALLED = 'stalled'                     # end.reason of a run the judge found stalled

# Bounds on inputs (docs/reliability.md): beyond them a value is a mistake, not a workload, and
# refusing it keeps every number of the world finite and every run able to end.
MAX_TIME_S = 1e7                 # s (~116 days): the latest deadline or scenario time
MAX_DELIVERY_TIME_S = 3600.0     # s: the longest stop at a house
MAX_QUEUE = 10_000               # packages requested and not yet delivered
MAX_SPEED_FTPS = 1e5             # |vx|, |vy|: ~3000 times the spec's 30 ft/s
MAX_VEHICLES = 32                # a fleet's largest (the road holds fewer: fleet/traffic.py)
MAX_TURN_RATE_RADPS = 1e3        # |omega|: ~5000 times the spec's pi/16 rad/s

# Where a package came from (PackageRecord.source).
FROM_SCENARIO = 'scenario'
FROM_TOPIC = 'topic'
FROM_SERVICE = 'service'
FROM_BUTTON = 'button'


@dataclass(frozen=True)
class Decision:
    """The answer of a rule: accepted, or refused with a reason a person can act on."""

    accepted: bool
    reason: str = ''
    package_id: int = 0


@dataclass(frozen=True)
class Event:
    """Something the world decided or observed, at a simulation time."""

    time: float
    kind: str
    package_id: int = 0
    topic: str = ''
    reason: str = ''
    detail: str = ''
    vehicle: int = 0          # a fleet's vehicle it concerns (0: none, or a one-vehicle world)

    def as_dict(self) -> dict[str, Any]:
        out = dataclasses.asdict(self)
        if not self.vehicle:          # a one-vehicle world's events read as they always did
            del out['vehicle']
        return out


@dataclass
class PackageRecord:
    """The simulator's record of one package: the request and what became of it."""

    id: int
    house: int
    location_x: float
    location_y: float
    delivery_time: float
    deadline: float
    arrival: float
    source: str = FROM_TOPIC
    picked_up: float | None = None
    dropped_off: float | None = None
    algorithm: str | None = None        # the algorithm in force when it was picked up
    vehicle: int | None = None          # a fleet's vehicle that picked it up (None: the AGV)

    @property
    def lateness(self) -> float | None:
        """Drop-off minus deadline (negative: early); None while not delivered."""
        return None if self.dropped_off is None else self.dropped_off - self.deadline

    def as_dict(self) -> dict[str, Any]:
        out = dataclasses.asdict(self)
        out['lateness'] = self.lateness
        if self.vehicle is None:          # a one-vehicle world's records read as they did
            del out['vehicle']
        return out

    def as_package(self) -> Package:
        """The package as the APDS sees it in the queue (/request)."""
        return Package(id=self.id, house_number=self.house, location_x=self.location_x,
                       location_y=self.location_y, delivery_time=self.delivery_time,
                       deadline=self.deadline, arrival_time=self.arrival)


def _finite(*values: float) -> bool:
    try:
        return all(isinstance(v, (int, float)) and math.isfinite(v) for v in values)
    except OverflowError:            # an int too large for a float
        return False


def _show(value: Any, limit: int = 40) -> str:
    """A value for a refusal reason, never too long and never failing (huge ints)."""
    try:
        text = repr(value)
    except ValueError:
        text = f'<{type(value).__name__} too large to print>'
    return text if len(text) <= limit else text[:limit - 3] + '...'


def _ft(distance: float) -> str:
    """A distance for a refusal reason: one decimal, or 3 significant digits if absurd."""
    return f'{distance:.1f}' if distance < 1e6 else f'{distance:.3g}'
