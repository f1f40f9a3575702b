"""One vehicle of the ECS world: its pose, commanded velocities, load, judge and trace. Pure.

The World (``ecs/world.py``) holds one per AGV and applies the rules to each; the course has
one (vehicle 1), a fleet scenario N (docs/fleet.md). Kept apart from the World so the rules
about packages and the state of one vehicle can be read on their own.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from apds_ros2.ecs.judge import Judge


@dataclass(eq=False)
class Vehicle:
    """The state of vehicle ``number`` (1..N); feet, radians, ft/s and rad/s, screen frame."""

    number: int
    x: float
    y: float
    theta: float
    judge: Judge
    vx: float = 0.0
    vy: float = 0.0
    omega: float = 0.0
    e: float = 0.0
    s: float = 0.0                       # ft: arc length of its projection on the centreline
    hint: int | None = None              # the track segment last projected onto
    # Start of the current unbroken interval of standing still (set when an interval is
    # integrated with all velocities zero, cleared when one is integrated moving).
    still_since: float | None = None
    carried: int | None = None           # the package on board
    trace: list[tuple[float, float, float, float, float]] = field(default_factory=list)

    @property
    def moving(self) -> bool:
        return self.vx != 0.0 or self.vy != 0.0 or self.omega != 0.0

    @property
    def pose(self) -> tuple[float, float, float]:
        return self.x, self.y, self.theta


class FirstVehicle:
    """Vehicle 1's state read and written as the World's own (world.x, world.carried, ...):
    the one-vehicle world as its readers have always known it."""

    vehicles: list[Vehicle]

    @property
    def v1(self) -> Vehicle:
        return self.vehicles[0]

    x = property(lambda self: self.v1.x, lambda self, value: setattr(self.v1, 'x', value))
    y = property(lambda self: self.v1.y, lambda self, value: setattr(self.v1, 'y', value))
    theta = property(lambda self: self.v1.theta,
                     lambda self, value: setattr(self.v1, 'theta', value))
    vx = property(lambda self: self.v1.vx, lambda self, value: setattr(self.v1, 'vx', value))
    vy = property(lambda self: self.v1.vy, lambda self, value: setattr(self.v1, 'vy', value))
    omega = property(lambda self: self.v1.omega,
                     lambda self, value: setattr(self.v1, 'omega', value))
    e = property(lambda self: self.v1.e, lambda self, value: setattr(self.v1, 'e', value))
    carried = property(lambda self: self.v1.carried,
                       lambda self, value: setattr(self.v1, 'carried', value))
    judge = property(lambda self: self.v1.judge)
    trace = property(lambda self: self.v1.trace)
