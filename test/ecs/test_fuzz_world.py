"""Bad input against the simulator's pure rules (apds_ros2/ecs/world.py), thousands of
generated cases per entry: /addRequest and /ecs/submit_request (the add rule), the velocity
topics, /pickup and /delivered. Whatever comes in, the world does not raise, keeps every
number finite, refuses with a reason a person can act on, and loses or doubles no package."""

from __future__ import annotations

import math

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.stateful import RuleBasedStateMachine, initialize, invariant, rule
from kit.fuzz import examples

from apds_ros2 import constants as c
from apds_ros2.ecs import world as w
from apds_ros2.track.geometry import default_track

pytestmark = pytest.mark.fuzz

TRACK = default_track()
HOUSES = {n: (p.x, p.y) for n, p in TRACK.houses.items()}
STATION = (TRACK.pickup.x, TRACK.pickup.y)
FAST = settings(deadline=None, suppress_health_check=list(HealthCheck), derandomize=True)

# Values a sender may get wrong: every float, the extremes, ints too big for a float.
EXTREMES = [0.0, -0.0, 1.0, -1.0, 5e-324, -5e-324, 1e-300, 1e300, -1e300, 1.7976931348623157e308,
            -1.7976931348623157e308, math.inf, -math.inf, math.nan, 3600.0, 3600.0001,
            1e7, 1e7 + 1, 2 ** 53 + 1, 10 ** 400, -(10 ** 400)]
numbers = st.floats() | st.sampled_from(EXTREMES) | st.integers(-(10 ** 20), 10 ** 20)
houses = (st.integers(-5, 8) | st.sampled_from([0, 2 ** 32 - 1, 2 ** 64, -(2 ** 63), 10 ** 5000])
          | st.sampled_from([1.0, True, None, '1', 2.5]))
near = st.floats(-60.0, 60.0)


def locations():
    """Anywhere, unset (0, 0), or near a house (some on the road, some off it)."""
    around = st.tuples(st.sampled_from(sorted(HOUSES)), near, near).map(
        lambda a: (HOUSES[a[0]][0] + a[1], HOUSES[a[0]][1] + a[2]))
    return st.just((0.0, 0.0)) | around | st.tuples(numbers, numbers)


def finite_world(world: w.World) -> None:
    for v in (world.x, world.y, world.theta, world.e, world.vx, world.vy, world.omega,
              world.max_abs_e, world.time):
        assert math.isfinite(v)


# --- /addRequest, /ecs/submit_request --------------------------------------------------------
@settings(FAST, max_examples=examples(3000))
@given(house=houses, delivery_time=numbers, deadline=numbers, location=locations(),
       topic=st.sampled_from([c.ADD_REQUEST, c.SUBMIT_REQUEST]))
def test_add_rule_refuses_with_a_reason_or_records_exactly(house, delivery_time, deadline,
                                                            location, topic):
    world = w.World(TRACK)
    predicted, _, _ = world.request_problem(house, delivery_time, deadline, *location)
    d = world.add_request(house, delivery_time, deadline, *location, topic=topic)
    ev = world.events[-1]
    assert ev.topic == topic
    if not d.accepted:
        assert d.reason == predicted and 10 < len(d.reason) < 300
        assert ev.kind == w.REFUSED and ev.reason == d.reason
        assert world.packages == {} and world.queue_version == 0
        return
    assert predicted is None and ev.kind == w.ARRIVED
    p = world.packages[d.package_id]
    assert (p.house, p.delivery_time, p.deadline) == (house, delivery_time, deadline)
    assert 0 <= p.delivery_time <= w.MAX_DELIVERY_TIME_S and 0 <= p.deadline <= w.MAX_TIME_S
    hx, hy = HOUSES[house]
    assert math.hypot(p.location_x - hx, p.location_y - hy) <= c.ARRIVAL_RADIUS_FT
    assert math.isfinite(p.location_x) and math.isfinite(p.location_y)
    assert [q.id for q in world.queue] == [d.package_id]


@pytest.mark.unit
@pytest.mark.parametrize(('args', 'reason'), [
    ((1, 3600.5, 100.0), 'delivery_time must be at most 3600 s'),
    ((1, 1.0, -1.0), 'deadline must be between 0 and 1e+07 s'),
    ((1, 1.0, 2e7), 'deadline must be between 0 and 1e+07 s'),
    ((10 ** 5000, 1.0, 1.0), 'unknown house_number <int too large to print>'),
    ((True, 1.0, 1.0), 'unknown house_number True'),
    ((1, 10 ** 400, 1.0), 'delivery_time must be a finite number of seconds >= 0'),
])
def test_add_rule_new_bounds(args, reason):
    d = w.World(TRACK).add_request(*args)
    assert not d.accepted and reason in d.reason


@pytest.mark.unit
def test_queue_is_bounded(monkeypatch):
    monkeypatch.setattr(w, 'MAX_QUEUE', 300)
    world = w.World(TRACK)
    for _ in range(w.MAX_QUEUE):
        assert world.add_request(2, 1.0, 100.0).accepted
    d = world.add_request(2, 1.0, 100.0)
    assert not d.accepted and d.reason.startswith(f'the queue is full: {w.MAX_QUEUE}')
    assert len(world.queue) == w.MAX_QUEUE


# --- the velocity topics ------------------------------------------------------------------
velocity = numbers | st.floats(-2e5, 2e5) | st.none()


@settings(FAST, max_examples=examples(1500))
@given(commands=st.lists(st.tuples(velocity, velocity, velocity), min_size=1, max_size=10),
       topic=st.sampled_from([c.X_VELOCITY, c.Y_VELOCITY, c.ANGULAR_VELOCITY]))
def test_velocities_refused_or_applied_and_the_world_stays_finite(commands, topic):
    world = w.World(TRACK, substeps=2)
    limits = {'vx': w.MAX_SPEED_FTPS, 'vy': w.MAX_SPEED_FTPS, 'omega': w.MAX_TURN_RATE_RADPS}
    for k, (vx, vy, omega) in enumerate(commands, start=1):
        before = (world.vx, world.vy, world.omega)
        given_ = {n: v for n, v in (('vx', vx), ('vy', vy), ('omega', omega)) if v is not None}
        ok = all(isinstance(v, (int, float)) and w._finite(v) and abs(v) <= limits[n]
                 for n, v in given_.items())
        d = world.set_velocity(vx, vy, omega, topic=topic)
        assert d.accepted == ok
        if ok:
            for n, v in given_.items():
                assert getattr(world, n) == float(v)
        else:
            assert (world.vx, world.vy, world.omega) == before
            assert world.events[-1].kind == w.REFUSED and world.events[-1].topic == topic
            assert 'velocity' in d.reason
        world.advance(0.1, now=0.1 * k)
        finite_world(world)
    assert len(world.trace) == len(commands) + 1


@pytest.mark.unit
def test_the_largest_velocity_for_long_keeps_the_world_finite():
    world = w.World(TRACK, substeps=1)
    assert world.set_velocity(w.MAX_SPEED_FTPS, -w.MAX_SPEED_FTPS, w.MAX_TURN_RATE_RADPS).accepted
    for k in range(1, 501):
        world.advance(0.1, now=0.1 * k)
    finite_world(world)
    assert not world.set_velocity(vx=1.7e308).accepted     # once crashed the simulator


# --- /pickup and /delivered: any ids, any order, against a world that moves -------------------
ids = st.integers(0, 12) | st.sampled_from([2 ** 32 - 1, 2 ** 31, 10 ** 12])


class ParcelBooks(RuleBasedStateMachine):
    """Random requests, pickups and deliveries with any ids, the AGV jumping between the
    station and the houses or standing: every package ends up delivered at most once, and
    requested = delivered + waiting + on the AGV at every moment."""

    @initialize()
    def start(self) -> None:
        self.world = w.World(TRACK, substeps=2)
        self.k = 0
        self.delivered: list[int] = []

    def _step(self) -> None:
        self.k += 1
        self.world.advance(0.1, now=0.1 * self.k)

    @rule(house=st.sampled_from([1, 2, 3, 4, 0]), delivery_time=st.sampled_from([0.0, 0.3, 1.0]),
          deadline=st.sampled_from([50.0, -1.0, math.nan, 1e9]))
    def request(self, house, delivery_time, deadline):
        self.world.add_request(house, delivery_time, deadline)

    @rule(package_id=ids)
    def pickup(self, package_id):
        d = self.world.pickup(package_id, topic=c.PICKUP)
        assert d.accepted or d.reason

    @rule(package_id=ids)
    def deliver(self, package_id):
        d = self.world.deliver(package_id, topic=c.DELIVERED)
        if d.accepted:
            assert package_id not in self.delivered, 'delivered twice'
            self.delivered.append(package_id)
        else:
            assert d.reason

    @rule(where=st.sampled_from(['station', 1, 2, 3]))
    def jump(self, where):
        x, y = STATION if where == 'station' else HOUSES[where]
        world = self.world
        world.set_velocity(vx=(x - world.x) / 0.1, vy=(y - world.y) / 0.1, omega=0.0)
        self._step()
        world.set_velocity(vx=0.0, vy=0.0, omega=0.0)

    @rule(steps=st.integers(1, 15))
    def stand(self, steps):
        for _ in range(steps):
            self._step()

    @invariant()
    def books_balance(self) -> None:
        world = self.world
        arrived = {e.package_id for e in world.events if e.kind == w.ARRIVED}
        delivered = [e.package_id for e in world.events if e.kind == w.DELIVERED]
        assert len(delivered) == len(set(delivered))
        queue = {p.id for p in world.queue}
        assert queue == arrived - set(delivered)
        on_agv = {world.carried} if world.carried is not None else set()
        assert len(arrived) == len(delivered) + len(queue - on_agv) + len(on_agv)
        assert on_agv <= queue
        finite_world(world)


ParcelBooks.TestCase.settings = settings(max_examples=examples(250), stateful_step_count=40,
                                         deadline=None, derandomize=True,
                                         suppress_health_check=list(HealthCheck))
test_pickup_and_delivered_with_any_ids_keep_the_books = ParcelBooks.TestCase
