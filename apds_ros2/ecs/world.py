"""The ECS world: the vehicle, the package queue, the rules, and the judge. Pure: no ROS, no I/O,
no clock reads; the node (``apds_ros2.ecs.node``) feeds it inputs and tells it the time.

Frame and units: feet and radians in the screen frame (origin top-left, x right, y down).
The course simulator takes x/y velocities directly, so the kinematics are exactly
``x += vx*dt, y += vy*dt, theta += omega*dt``; a commanded velocity holds until replaced.

Every rule returns a ``Decision`` and every decision becomes an ``Event`` (docs/simulator.md
lists the rules and why each exists). The judge keeps, per package, when it arrived, was picked
up and dropped off; the pose trace every control step; and how far and how long the vehicle
was off the track, whether it got lost and how often it turned around (that side of the judge
is ``judge.Judge``). (How the record is written down, ``results_json``, is in ``results``; it
is also importable from here, as the runners and analysis do.)
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

from apds_ros2 import constants as c
from apds_ros2.ecs.fleet_judge import (
    DEFAULT_SAFETY_DISTANCE_FT,
    DEFAULT_STALL_AFTER_S,
    FleetJudge,
)
from apds_ros2.ecs.judge import BACK_ON_TRACK, LOST, OFF_TRACK, Judge, reach_limit  # noqa: F401
from apds_ros2.ecs.records import (  # noqa: F401 (re-exported: the World's vocabulary)
    ALGORITHM,
    ARRIVED,
    DELIVERED,
    FROM_BUTTON,
    FROM_SCENARIO,
    FROM_SERVICE,
    FROM_TOPIC,
    LOCKSTEP_DROPPED,
    MAX_DELIVERY_TIME_S,
    MAX_QUEUE,
    MAX_SPEED_FTPS,
    MAX_TIME_S,
    MAX_TURN_RATE_RADPS,
    MAX_VEHICLES,
    PICKED_UP,
    REFUSED,
    SAFETY,
    STALL,
    STALLED,
    Decision,
    Event,
    PackageRecord,
    _finite,
    _ft,
    _show,
)
from apds_ros2.ecs.results import (  # noqa: F401 (re-exported)
    metrics,
    results_json,
    rounded,
    world_record,
)
from apds_ros2.ecs.vehicle import FirstVehicle, Vehicle
from apds_ros2.package import Package
from apds_ros2.track.geometry import Track

if TYPE_CHECKING:
    from apds_ros2.ecs.random_requests import RandomRequests

DEFAULT_SUBSTEPS = 10
DEFAULT_OFF_TRACK_LIMIT_FT = 2 * c.EPSILON_2_FT
STILL_TOLERANCE_S = 1e-6

_VELOCITY_LIMITS = {'vx': MAX_SPEED_FTPS, 'vy': MAX_SPEED_FTPS, 'omega': MAX_TURN_RATE_RADPS}


class World(FirstVehicle):
    """The simulated world of one run; see the module docstring.

    ``pose``: vehicle 1's start (default: the pickup station); ``poses``: every vehicle's, for
    a fleet (docs/fleet.md; then ``pose`` must not be given). With one vehicle the world and
    its record are the course's: the fleet's rules (``fleet_judge``) apply only to more."""

    def __init__(self, track: Track, *, algorithm: str = c.FCFS,
                 substeps: int = DEFAULT_SUBSTEPS,
                 off_track_limit: float = DEFAULT_OFF_TRACK_LIMIT_FT,
                 pose: tuple[float, float, float] | None = None,
                 arrival_radius: float = c.ARRIVAL_RADIUS_FT,
                 lost_limit: float | None = None,
                 poses: Sequence[tuple[float, float, float]] | None = None,
                 safety_distance: float = DEFAULT_SAFETY_DISTANCE_FT,
                 stall_after: float = DEFAULT_STALL_AFTER_S) -> None:
        if algorithm not in c.ALGORITHMS:
            raise ValueError(f'algorithm must be one of {c.ALGORITHMS}, got {algorithm!r}')
        if not (isinstance(substeps, int) and substeps >= 1):
            raise ValueError(f'substeps must be an integer >= 1, got {substeps!r}')
        if not (_finite(off_track_limit) and off_track_limit > 0):
            raise ValueError(f'off_track_limit must be > 0 ft, got {off_track_limit!r}')
        if poses is not None and pose is not None:
            raise ValueError('give the start pose or the fleet\'s start poses, not both')
        self.track = track
        self.algorithm = algorithm
        self.substeps = substeps
        self.off_track_limit = float(off_track_limit)
        self.arrival_radius = float(arrival_radius)
        lost_limit = reach_limit(track, self.arrival_radius) if lost_limit is None else lost_limit
        if not (_finite(lost_limit) and lost_limit > 0):
            raise ValueError(f'lost_limit must be > 0 ft, got {lost_limit!r}')
        station = (track.pickup.x, track.pickup.y, track.start_heading)
        starts = list(poses) if poses is not None else [pose if pose is not None else station]
        if not 1 <= len(starts) <= MAX_VEHICLES:
            raise ValueError(f'a world has 1 to {MAX_VEHICLES} vehicles, got {len(starts)}')
        self.starts: list[tuple[float, float, float]] = []
        self.vehicles: list[Vehicle] = []
        for k, (x, y, theta) in enumerate(starts, start=1):
            if not _finite(x, y, theta):
                raise ValueError(f'start pose must be finite, got {(x, y, theta)!r}')
            self.starts.append((float(x), float(y), float(theta)))
            v = Vehicle(k, float(x), float(y), float(theta),
                        Judge(self.off_track_limit, float(lost_limit), track.half_width))
            v.e = self._displacement(v)
            self.vehicles.append(v)
        self.fleet = FleetJudge(safety_distance, stall_after) if len(starts) > 1 else None
        self.time = 0.0
        self.packages: dict[int, PackageRecord] = {}
        self._next_id = 1
        self._dropped_off = 0            # packages delivered (the queue is the others)
        self.queue_version = 0           # bumps on every change of the queue
        self.expected_scenario_requests = 0
        self.events: list[Event] = []
        self._pending: list[Event] = []
        for v in self.vehicles:
            self._judge(v, 0.0, v.e, 0.0)
            self._sample(v)
        # Where the labelled point of each house sits off the centreline: a request location
        # may be as far off the track as the larger of that and the half-width.
        self._house_off = {h: math.hypot(p.x - p.stop_x, p.y - p.stop_y)
                           for h, p in track.houses.items()}

    # --- state ---------------------------------------------------------------------------
    @property
    def count(self) -> int:
        """How many vehicles the world has."""
        return len(self.vehicles)

    def vehicle(self, number: int) -> Vehicle | None:
        """Vehicle ``number`` (1..N), or None if there is none."""
        if isinstance(number, int) and not isinstance(number, bool) and 1 <= number <= len(
                self.vehicles):
            return self.vehicles[number - 1]
        return None

    @property
    def queue(self) -> list[Package]:
        """Requested and not delivered, in arrival (id) order, the carried ones included."""
        return [p for p in self.packages.values() if p.dropped_off is None]

    @property
    def complete(self) -> bool:
        """Every scenario request was made and delivered."""
        ours = [p for p in self.packages.values() if p.source == FROM_SCENARIO]
        return (len(ours) == self.expected_scenario_requests
                and all(p.dropped_off is not None for p in ours))

    @property
    def lost(self) -> dict[str, Any] | None:
        """When and where the judge declared a vehicle lost (None: none is); a fleet's names
        the vehicle."""
        if self.fleet is None:
            return self.v1.judge.lost
        found = [(v.judge.lost['time'], v.number, v.judge.lost) for v in self.vehicles
                 if v.judge.lost is not None]
        if not found:
            return None
        _, number, lost = min(found)
        return {**lost, 'vehicle': number}

    @property
    def stalled(self) -> dict[str, Any] | None:
        """When the judge found a fleet stalled (None: it is not, or one vehicle)."""
        return None if self.fleet is None else self.fleet.stalled

    @property
    def max_abs_e(self) -> float:
        return max(v.judge.max_abs_e for v in self.vehicles)

    @property
    def time_beyond_limit(self) -> float:
        return max(v.judge.time_beyond_limit for v in self.vehicles)

    @property
    def time_beyond_half_width(self) -> float:
        return max(v.judge.time_beyond_half_width for v in self.vehicles)

    @property
    def moving(self) -> bool:
        return self.v1.moving

    def stood_still(self, vehicle: int = 1) -> float:
        """Seconds the vehicle has stood still (zero velocities) with its current load."""
        v = self.vehicles[vehicle - 1]
        if v.still_since is None:
            return 0.0
        since = v.still_since
        if v.carried is not None:
            since = max(since, self.packages[v.carried].picked_up)
        return self.time - since

    def drain_events(self) -> list[Event]:
        """Events decided since the last drain, oldest first (for publishing)."""
        out, self._pending = self._pending, []
        return out

    # --- kinematics ------------------------------------------------------------------------
    def set_velocity(self, vx: float | None = None, vy: float | None = None,
                     omega: float | None = None, *, topic: str = '',
                     vehicle: int = 1) -> Decision:
        """Replace some of a vehicle's commanded velocities (ft/s, ft/s, rad/s); the others
        hold."""
        v = self.vehicle(vehicle)
        if v is None:
            return self._refuse(topic, 0, self._unknown(vehicle))
        given = {k: v for k, v in (('vx', vx), ('vy', vy), ('omega', omega)) if v is not None}
        bad = {k: v for k, v in given.items() if not _finite(v)}
        if bad:
            return self._refuse(topic, 0, f'velocity must be finite, got {bad}', v)
        bad = {k: v for k, v in given.items() if abs(v) > _VELOCITY_LIMITS[k]}
        if bad:
            limits = ', '.join(f'|{k}| <= {_VELOCITY_LIMITS[k]:g}' for k in bad)
            return self._refuse(topic, 0, f'velocity out of range ({limits}), got {bad}', v)
        for k, value in given.items():
            setattr(v, k, float(value))
        return Decision(True)

    def advance(self, dt: float, now: float | None = None) -> None:
        """Integrate one control step of ``dt`` s in fixed substeps; the clock becomes ``now``
        (default time + dt: the node passes k*step so that time never accumulates error)."""
        if not (_finite(dt) and dt > 0):
            raise ValueError(f'dt must be a positive number of seconds, got {dt!r}')
        t0 = self.time
        end = t0 + dt if now is None else float(now)
        moved = False
        for v in self.vehicles:
            v.judge.rotate(v.vx, v.vy, v.omega, dt)
            if v.moving:
                moved = True
                v.still_since = None
                h = dt / self.substeps
                for i in range(1, self.substeps + 1):
                    v.x += v.vx * h
                    v.y += v.vy * h
                    v.theta += v.omega * h
                    v.e = self._displacement(v)
                    self._judge(v, end if i == self.substeps else t0 + i * h, v.e, h)
            else:
                if v.still_since is None:
                    v.still_since = t0
                self._judge(v, end, v.e, dt)
        self.time = end
        for v in self.vehicles:
            self._sample(v)
        if self.fleet is not None:
            progressing = moved or any(self._standing_out(v) for v in self.vehicles)
            waiting = len(self.packages) > self._dropped_off
            for kind, reason, detail, number in self.fleet.observe(end, self.vehicles,
                                                                   progressing, waiting):
                self._event(kind, reason=reason, detail=detail, vehicle=number)

    def _standing_out(self, v: Vehicle) -> bool:
        """Vehicle ``v`` stands at its package's house, its delivery_time not yet out."""
        if v.carried is None or v.moving:
            return False
        p = self.packages[v.carried]
        house = self.track.houses[p.house]
        return (math.hypot(v.x - house.x, v.y - house.y) <= self.arrival_radius
                and self.stood_still(v.number) < p.delivery_time + 1.0)

    def _displacement(self, v: Vehicle) -> float:
        e, p = self.track.locate(v.x, v.y, v.theta, v.hint)
        v.hint, v.s = p.segment, p.s
        return e

    def _sample(self, v: Vehicle) -> None:
        v.trace.append((self.time, v.x, v.y, v.theta, v.e))

    def _judge(self, v: Vehicle, t: float, e: float, h: float) -> None:
        for kind, reason, detail in v.judge.observe(t, e, h):
            self._event(kind, time=t, reason=reason, detail=detail, vehicle=self._tag(v))

    # --- rules -----------------------------------------------------------------------------
    def request_problem(self, house: int, delivery_time: float, deadline: float,
                        location_x: float = 0.0, location_y: float = 0.0
                        ) -> tuple[str | None, float, float]:
        """Why the add rule would refuse this request (None: it would not), and its location
        with (0, 0) filled in from the house. Pure: the world is not changed."""
        if not (_finite(delivery_time) and delivery_time >= 0):
            return (f'delivery_time must be a finite number of seconds >= 0, '
                    f'got {_show(delivery_time)}'), 0.0, 0.0
        if delivery_time > MAX_DELIVERY_TIME_S:
            return (f'delivery_time must be at most {MAX_DELIVERY_TIME_S:g} s, '
                    f'got {_show(delivery_time)}'), 0.0, 0.0
        if not _finite(deadline):
            return f'deadline must be a finite time in seconds, got {_show(deadline)}', 0.0, 0.0
        if not 0 <= deadline <= MAX_TIME_S:
            return (f'deadline must be between 0 and {MAX_TIME_S:g} s of simulation time, '
                    f'got {_show(deadline)}'), 0.0, 0.0
        is_int = isinstance(house, int) and not isinstance(house, bool)
        place = self.track.houses.get(house) if is_int else None
        if place is None:
            known = ', '.join(str(h) for h in self.track.houses)
            return f'unknown house_number {_show(house)} (houses: {known})', 0.0, 0.0
        if not _finite(location_x, location_y):
            return (f'location must be finite, got ({_show(location_x)}, '
                    f'{_show(location_y)})'), 0.0, 0.0
        if location_x == 0.0 and location_y == 0.0:
            location_x, location_y = place.x, place.y
        d = math.hypot(location_x - place.x, location_y - place.y)
        if d > self.arrival_radius:
            return (f'location ({location_x:g}, {location_y:g}) is {_ft(d)} ft from house '
                    f'{house} at ({place.x:g}, {place.y:g}); the limit is '
                    f'{self.arrival_radius:g} ft'), 0.0, 0.0
        p = self.track.project(location_x, location_y)
        off = math.hypot(location_x - p.x, location_y - p.y)
        allowed = max(self.track.half_width, self._house_off[house])
        if off > allowed + 1e-9:
            return (f'location ({location_x:g}, {location_y:g}) is off the track: {_ft(off)} ft '
                    f'from its centreline, the limit is {allowed:.1f} ft'), 0.0, 0.0
        return None, float(location_x), float(location_y)

    def add_request(self, house: int, delivery_time: float, deadline: float,
                    location_x: float = 0.0, location_y: float = 0.0, *,
                    topic: str = c.ADD_REQUEST, source: str = FROM_TOPIC) -> Decision:
        """A new package; its id is assigned here and its arrival is now."""
        problem, location_x, location_y = self.request_problem(
            house, delivery_time, deadline, location_x, location_y)
        if problem is not None:
            return self._refuse(topic, 0, problem)
        waiting = len(self.packages) - self._dropped_off
        if waiting >= MAX_QUEUE:
            return self._refuse(topic, 0, f'the queue is full: {waiting} packages requested '
                                          f'and not delivered (the limit is {MAX_QUEUE})')
        pid = self._next_id
        self._next_id += 1
        self.packages[pid] = PackageRecord(
            id=pid, house=int(house), location_x=float(location_x), location_y=float(location_y),
            delivery_time=float(delivery_time), deadline=float(deadline), arrival=self.time,
            source=source)
        self.queue_version += 1
        self._event(ARRIVED, package_id=pid, topic=topic,
                    detail=f'house {house}, delivery_time {delivery_time:g} s, '
                           f'deadline {deadline:g} s, from {source}')
        return Decision(True, package_id=pid)

    def add_random(self, generator: RandomRequests, *, topic: str = c.ADD_RANDOM,
                   source: str = FROM_BUTTON) -> Decision:
        """The Add to Q button: one package from ``generator``, deadline = now + slack."""
        house, delivery_time, slack = generator.draw()
        return self.add_request(house, delivery_time, self.time + slack,
                                topic=topic, source=source)

    def pickup(self, package_id: int, *, topic: str = c.PICKUP, vehicle: int = 1) -> Decision:
        """Load a package at the pickup station onto ``vehicle``."""
        v = self.vehicle(vehicle)
        if v is None:
            return self._refuse(topic, package_id, self._unknown(vehicle))
        p = self.packages.get(package_id)
        if p is None or p.dropped_off is not None:
            return self._refuse(topic, package_id, f'package {package_id} is not in the queue',
                                v)
        if v.carried == package_id:
            return self._refuse(topic, package_id,
                                f'package {package_id} is already on {self._name(v)}', v)
        if p.picked_up is not None:
            return self._refuse(topic, package_id,
                                f'package {package_id} was already picked up at '
                                f'{p.picked_up:g} s', v)
        if v.carried is not None:
            return self._refuse(topic, package_id,
                                f'{self._name(v)} already carries package {v.carried}', v)
        station = self.track.pickup
        d = math.hypot(v.x - station.x, v.y - station.y)
        if d > self.arrival_radius:
            return self._refuse(topic, package_id,
                                f'{self._name(v)} is {d:.1f} ft from the pickup station at '
                                f'({station.x:g}, {station.y:g}); the limit is '
                                f'{self.arrival_radius:g} ft', v)
        p.picked_up = self.time
        p.algorithm = self.algorithm
        if self.fleet is not None:
            p.vehicle = v.number
        v.carried = package_id
        self.queue_version += 1
        self._event(PICKED_UP, package_id=package_id, topic=topic,
                    detail=f'house {p.house}, under {self.algorithm}', vehicle=self._tag(v))
        return Decision(True, package_id=package_id)

    def deliver(self, package_id: int, *, topic: str = c.DELIVERED,
                vehicle: int = 1) -> Decision:
        """Drop ``vehicle``'s package off at its house; it leaves the queue."""
        v = self.vehicle(vehicle)
        if v is None:
            return self._refuse(topic, package_id, self._unknown(vehicle))
        if v.carried != package_id:
            load = 'nothing' if v.carried is None else f'package {v.carried}'
            return self._refuse(topic, package_id,
                                f'package {package_id} is not on {self._name(v)} '
                                f'(it carries {load})', v)
        p = self.packages[package_id]
        house = self.track.houses[p.house]
        d = math.hypot(v.x - house.x, v.y - house.y)
        if d > self.arrival_radius:
            return self._refuse(topic, package_id,
                                f'{self._name(v)} is {d:.1f} ft from house {p.house} at '
                                f'({house.x:g}, {house.y:g}); the limit is '
                                f'{self.arrival_radius:g} ft', v)
        stood = self.stood_still(v.number)
        if stood + STILL_TOLERANCE_S < p.delivery_time:
            return self._refuse(topic, package_id,
                                f'{self._name(v)} has stood still at house {p.house} for '
                                f'{stood:.2f} s of the package\'s delivery_time '
                                f'{p.delivery_time:g} s', v)
        p.dropped_off = self.time
        self._dropped_off += 1
        v.carried = None
        self.queue_version += 1
        self._event(DELIVERED, package_id=package_id, topic=topic,
                    detail=f'house {p.house}, lateness {p.lateness:+.1f} s', vehicle=self._tag(v))
        return Decision(True, package_id=package_id)

    def reset(self, pose: tuple[float, float, float] | None = None) -> list[int]:
        """The Reset button: the queue emptied (the carried packages too), the vehicle at
        ``pose`` (default: where it started; a fleet's vehicles each at its start) standing
        still. The clock runs on and delivered records are kept. Returns the ids of the
        packages removed."""
        if pose is not None and self.fleet is not None:
            raise ValueError('a fleet is reset to its start poses; no pose may be given')
        poses = [pose if pose is not None else (
            self.track.pickup.x, self.track.pickup.y, self.track.start_heading)]
        if self.fleet is not None:
            poses = self.starts
        for x, y, theta in poses:
            if not _finite(x, y, theta):
                raise ValueError(f'reset pose must be finite, got {(x, y, theta)!r}')
        removed = [p.id for p in self.queue]
        for pid in removed:
            del self.packages[pid]
        self.queue_version += 1
        for v, (x, y, theta) in zip(self.vehicles, poses, strict=True):
            v.carried = None
            v.vx = v.vy = v.omega = 0.0
            v.x, v.y, v.theta = float(x), float(y), float(theta)
            v.hint = None                # the pose jumped: project afresh
            v.e = self._displacement(v)
            v.still_since = None         # standing still starts again from here
        return removed

    def set_algorithm(self, name: str, *, topic: str = '') -> Decision:
        """Switch the scheduling algorithm the APDS is told to use."""
        if name not in c.ALGORITHMS:
            return self._refuse(topic, 0, f'unknown algorithm {name!r} (one of '
                                          f'{", ".join(c.ALGORITHMS)})')
        unchanged = name == self.algorithm
        self.algorithm = name
        self._event(ALGORITHM, topic=topic, detail=f'{name} (unchanged)' if unchanged else name)
        return Decision(True)

    def record_event(self, kind: str, *, topic: str = '', reason: str = '',
                     detail: str = '') -> Event:
        """An event decided outside the world's rules (e.g. a lockstep member dropped)."""
        return self._event(kind, topic=topic, reason=reason, detail=detail)

    def _refuse(self, topic: str, package_id: int, reason: str,
                v: Vehicle | None = None) -> Decision:
        self._event(REFUSED, package_id=package_id, topic=topic, reason=reason,
                    vehicle=0 if v is None else self._tag(v))
        return Decision(False, reason=reason, package_id=package_id)

    def _event(self, kind: str, *, time: float | None = None, package_id: int = 0,
               topic: str = '', reason: str = '', detail: str = '', vehicle: int = 0) -> Event:
        ev = Event(time=self.time if time is None else time, kind=kind, package_id=package_id,
                   topic=topic, reason=reason, detail=detail, vehicle=vehicle)
        self.events.append(ev)
        self._pending.append(ev)
        return ev

    def _tag(self, v: Vehicle) -> int:
        """The vehicle an event names: none in a one-vehicle world (its record as it was)."""
        return 0 if self.fleet is None else v.number

    def _name(self, v: Vehicle) -> str:
        return 'the AGV' if self.fleet is None else f'vehicle {v.number}'

    def _unknown(self, number: Any) -> str:
        return f'unknown vehicle {_show(number)} (vehicles: 1..{len(self.vehicles)})'

    # --- the judge -------------------------------------------------------------------------
    def results(self) -> dict[str, Any]:
        """Everything the judge recorded (format in docs/simulator.md; a fleet's additions in
        docs/fleet.md): ``results.world_record``."""
        return world_record(self)
