"""Bad input on the course topics over real DDS, thousands of generated messages per entry:
/addRequest, /pickup and /delivered into a lockstep EcsSimNode, /algorithm into the lifecycle
manager. test_fuzz_world.py fuzzes the pure rules; this file checks what the ROS shell adds:
that every message reaches its rule exactly once, in order, and that what the sender sees
(/ecs/events, /request, /apds/events) says what became of it.

The simulator runs in lockstep with one scripted participant, so the whole run is a pure
function of what was sent and when: a pure ``World`` fed the same messages at the same steps
(the oracle) must publish the same events and the same queues, to the last bit. Also: bytes
that are not a message (the only way over DDS to miss a field or mistype one), and a burst of
requests larger than any reader depth (every one answered: /addRequest is KEEP_ALL).
"""

from __future__ import annotations

import math
import random
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import pytest
from hypothesis import HealthCheck, Phase, given, settings
from hypothesis import strategies as st
from kit.fuzz import examples, note
from kit.synthetic import HOUSES, PICKUP, write_course_like_track
from kit.waits import wait_until as kit_wait
from lifecycle_msgs.msg import State
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.serialization import serialize_message
from std_msgs.msg import Float64, String

from apds_interfaces.msg import (
    DeliveryReport,
    PackageQueue,
    PackageRequest,
    PickupRequest,
    SimEvent,
)
from apds_interfaces.srv import SubmitRequest
from apds_ros2 import constants as c
from apds_ros2.algorithm import parse_algorithm
from apds_ros2.ecs import world as w
from apds_ros2.ecs.node import EcsSimNode
from apds_ros2.lockstep.participant import LockstepParticipant
from apds_ros2.manager.node import LifecycleManagerNode
from apds_ros2.qos import qos_for
from apds_ros2.scheduler.edf_node import EdfSchedulerNode
from apds_ros2.scheduler.fcfs_node import FcfsSchedulerNode
from apds_ros2.track.geometry import load_track

pytestmark = [pytest.mark.graph, pytest.mark.fuzz]

DT = 0.1
TIMEOUT = 30.0              # wall s for one batch to be answered (a loaded 2-core machine)
DRIVER = 'fuzz_driver'
GATED = (c.ANGULAR_VELOCITY, c.X_VELOCITY, c.Y_VELOCITY, c.DELIVERED, c.PICKUP)
VELOCITY_AXIS = {c.X_VELOCITY: 'vx', c.Y_VELOCITY: 'vy', c.ANGULAR_VELOCITY: 'omega'}
KINDS = {w.ARRIVED: SimEvent.KIND_ARRIVED, w.PICKED_UP: SimEvent.KIND_PICKED_UP,
         w.DELIVERED: SimEvent.KIND_DELIVERED, w.REFUSED: SimEvent.KIND_REFUSED,
         w.OFF_TRACK: SimEvent.KIND_OFF_TRACK, w.BACK_ON_TRACK: SimEvent.KIND_BACK_ON_TRACK,
         w.ALGORITHM: SimEvent.KIND_ALGORITHM}
# A shared live system, so no shrinking (a replay would start from another state); the
# failing batch is printed as generated.
LIVE = settings(deadline=None, derandomize=True, database=None, phases=[Phase.generate],
                suppress_health_check=list(HealthCheck), print_blob=False)
UINT32_MAX = 2 ** 32 - 1

# --- what a sender may put in the messages (the types are fixed by the .msg files) -----------
EXTREMES = [0.0, -0.0, 1.0, -1.0, 5e-324, -5e-324, 1e-300, 1e300, -1e300, 1.7976931348623157e308,
            -1.7976931348623157e308, math.inf, -math.inf, math.nan, 3600.0, 3600.0001, 1e7,
            1e7 + 1, 2.0 ** 53 + 1, -1e-9]
floats = st.floats() | st.sampled_from(EXTREMES)
uint32 = (st.integers(0, 6) | st.sampled_from([2 ** 31, UINT32_MAX, 2 ** 16])
          | st.integers(0, UINT32_MAX))
near = st.floats(-60.0, 60.0)
location = (st.just((0.0, 0.0)) | st.sampled_from([(-0.0, 0.0), (0.0, -0.0), PICKUP])
            | st.tuples(st.sampled_from(sorted(HOUSES)), near, near).map(
                lambda a: (HOUSES[a[0]][0] + a[1], HOUSES[a[0]][1] + a[2]))
            | st.tuples(floats, floats))
wild_request = st.builds(
    lambda house, loc, dt, dl, pid, arr: PackageRequest(
        id=pid, house_number=house, location_x=loc[0], location_y=loc[1], delivery_time=dt,
        deadline=dl, arrival_time=arr),
    uint32, location, floats, floats, uint32, floats)
# Requests a driver can deliver: short stops, so a delivery fits in a few steps.
good_request = st.builds(
    lambda house, unset, dt, dl: PackageRequest(
        house_number=house, location_x=0.0 if unset else HOUSES[house][0],
        location_y=0.0 if unset else HOUSES[house][1], delivery_time=dt, deadline=dl,
        arrival_time=math.nan),
    st.sampled_from(sorted(HOUSES)), st.booleans(), st.sampled_from([0.0, 0.1, 0.2]),
    st.floats(0.0, 1e4))

NEVER_LOST = 1e6      # ft: the simulator's (and the oracle's) lost_limit here


def spoil(msg: PackageRequest, how: tuple[str, Any]) -> PackageRequest:
    """A good request with one field made wrong."""
    name, value = how
    if name == 'location':
        msg.location_x, msg.location_y = value
    else:
        setattr(msg, name, value)
    return msg


not_a_duration = st.sampled_from([-1e-9, -1.0, math.nan, math.inf, -math.inf, 3600.0001, 1e300])
not_a_deadline = st.sampled_from([-1e-9, -1e300, math.nan, math.inf, -math.inf, 1e7 + 1, 1e308])
off_track = (st.tuples(st.sampled_from(sorted(HOUSES)), st.floats(46.0, 1e4),
                       st.floats(0.0, 2 * math.pi)).map(
    lambda a: (HOUSES[a[0]][0] + a[1] * math.cos(a[2]), HOUSES[a[0]][1] + a[1] * math.sin(a[2])))
             | st.tuples(floats, st.sampled_from([math.nan, math.inf, -math.inf]))
             | st.just(PICKUP))
spoiled_request = st.builds(spoil, good_request, st.one_of(
    st.tuples(st.just('house_number'), st.sampled_from([0, 4, 7, 2 ** 31, UINT32_MAX])),
    st.tuples(st.just('house_number'), st.integers(4, UINT32_MAX)),
    st.tuples(st.just('delivery_time'), not_a_duration | st.floats(max_value=-1e-300)),
    st.tuples(st.just('deadline'), not_a_deadline | st.floats(min_value=1.0000001e7)),
    st.tuples(st.just('location'), off_track)))
# Ids for /pickup and /delivered: literal, or resolved by the driver when it sends them (the
# oldest queued package, the n-th, the one on the AGV, the last accepted).
ids = (uint32 | st.sampled_from(['oldest', 'carried', 'carried', 'last'])
       | st.integers(0, 20).map(lambda i: ('queued', i)))
pickup = st.tuples(st.just('pickup'), ids, floats)
deliver = st.tuples(st.just('deliver'), ids, floats)
# Mostly spoiled: an accepted package stays in the queue that /request carries at every change,
# and a queue of thousands would make every step slow.
add = st.tuples(st.just('add'), st.one_of(*[spoiled_request] * 3, wild_request, good_request))
goto = st.tuples(st.just('goto'), st.sampled_from(['station', 'carried_house', 1, 2, 3])
                 | st.tuples(st.floats(-500, 1200), st.floats(-500, 1000))
                 | st.tuples(st.floats(-2e4, 2e4), st.floats(-2e4, 2e4)))
velocity = st.tuples(st.just('velocity'), st.sampled_from(sorted(VELOCITY_AXIS)), floats)
action = (add | add | pickup | pickup | pickup | pickup | deliver | deliver | deliver | goto
          | velocity)
random_step = st.lists(action, min_size=4, max_size=16)
burst = st.lists(add, min_size=5, max_size=15)   # one step's worth of /addRequest
storm = st.lists(pickup | deliver, min_size=5, max_size=20)   # ... of /pickup, /delivered
# Scripted segments that make acceptances likely: a good request, to the station and pick up;
# to the carried package's house, stand, and report it (sometimes twice, sometimes too early).
fetch = st.tuples(good_request, ids, st.integers(0, 2)).map(
    lambda a: [[('add', a[0]), ('goto', 'station')], *([[]] * a[2]), [('pickup', a[1], 0.0)]])
drop = st.tuples(st.integers(0, 4), st.booleans()).map(
    lambda a: [[('goto', 'carried_house')], *([[]] * a[0]), [('deliver', 'carried', 0.0)]]
    + ([[('deliver', 'last', 0.0), ('deliver', 'carried', 0.0)]] if a[1] else []))
# A batch: random segments, then a step of each entry for certain (the counts per entry).
plan = st.tuples(
    st.lists((random_step | burst | storm).map(lambda s: [s]) | fetch | drop, min_size=4,
             max_size=10),
    st.tuples(burst, st.lists(pickup, min_size=8, max_size=16),
              st.lists(deliver, min_size=8, max_size=16)).map(lambda steps: [list(steps)])).map(
    lambda a: [step for seg in (*a[0], *a[1]) for step in seg])


@dataclass
class Step:
    """What the driver saw at step k and what it sent in reaction."""

    k: int
    t: float
    events: list[SimEvent]
    queue: PackageQueue | None
    gated: list[tuple[str, Any]] = field(default_factory=list)   # (topic, msg), in send order
    adds: list[PackageRequest] = field(default_factory=list)


class Driver(Node):
    """The one lockstep participant: sends the submitted plan a step at a time, then holds the
    world still (withholds its ack) until the next plan, so the test can check at leisure."""

    def __init__(self, context: Context) -> None:
        super().__init__(DRIVER, context=context)
        self.gate = LockstepParticipant(self, lockstep=True, on_step=self._on_step)
        self.pose = {c.X_POSITION: PICKUP[0], c.Y_POSITION: PICKUP[1]}
        for topic in self.pose:
            self.gate.subscribe(Float64, topic,
                                lambda m, t=topic: self.pose.__setitem__(t, m.data))
        self._events: list[SimEvent] = []
        self._queue: PackageQueue | None = None
        self.gate.subscribe(SimEvent, c.EVENTS, self._events.append)
        self.gate.subscribe(PackageQueue, c.REQUEST, self._on_queue)
        types = {c.PICKUP: PickupRequest, c.DELIVERED: DeliveryReport}
        self.pubs = {t: self.create_publisher(types.get(t, Float64), t, qos_for(t))
                     for t in GATED}
        self.add_pub = self.create_publisher(PackageRequest, c.ADD_REQUEST,
                                             qos_for(c.ADD_REQUEST))
        self.log: list[Step] = []
        self.idle = threading.Event()
        self._lock = threading.Lock()
        self._plan: deque[list] = deque()
        self._holding = False
        self._zero_next = False
        self._adds_out = 0           # sent on /addRequest, not yet answered on /ecs/events
        self._latest: list[PackageRequest] = []
        self._carried = 0
        self._last = 0
        self.create_timer(0.002, self._resume)
        self.gate.join()

    def submit(self, steps: list[list]) -> None:
        with self._lock:
            self.idle.clear()
            self._plan.extend(steps)

    def wait_idle(self) -> None:
        assert self.idle.wait(TIMEOUT), 'the simulator stopped stepping'

    def steps(self) -> list[Step]:
        with self._lock:
            return list(self.log)

    def _on_queue(self, msg: PackageQueue) -> None:
        self._queue = msg
        self._latest = list(msg.packages)

    def _resume(self) -> None:
        with self._lock:
            go = self._holding and bool(self._plan)
        if go:
            self._holding = False
            self.gate.release()

    def _on_step(self, k: int, t: float) -> None:
        events, self._events[:] = list(self._events), []
        step = Step(k, t, events, self._queue)
        self._queue = None
        for ev in events:
            if ev.topic == c.ADD_REQUEST:
                self._adds_out -= 1
            if ev.kind == SimEvent.KIND_ARRIVED:
                self._last = ev.package_id
            elif ev.kind == SimEvent.KIND_PICKED_UP:
                self._carried = ev.package_id
            elif ev.kind == SimEvent.KIND_DELIVERED:
                self._carried = 0
        with self._lock:
            self.log.append(step)
            actions = self._plan.popleft() if self._plan else None
            if actions is None and not self._zero_next and self._adds_out == 0:
                self._holding = True
                self.gate.hold()
                self.idle.set()
                return
        if self._zero_next:
            self._zero_next = False
            for topic in VELOCITY_AXIS:
                self._send(step, topic, Float64(data=0.0))
        for a in actions or []:
            self._act(step, a)

    def _send(self, step: Step, topic: str, msg: Any) -> None:
        step.gated.append((topic, msg))
        self.gate.publish(self.pubs[topic], msg)

    def _id(self, spec: Any) -> int:
        queued = [p.id for p in self._latest]
        if spec == 'oldest':
            return queued[0] if queued else 1
        if spec == 'carried':
            return self._carried
        if spec == 'last':
            return self._last
        if isinstance(spec, tuple):
            return queued[spec[1] % len(queued)] if queued else spec[1]
        return spec

    def _act(self, step: Step, a: tuple) -> None:
        kind = a[0]
        if kind == 'add':
            step.adds.append(a[1])
            self._adds_out += 1
            self.add_pub.publish(a[1])
        elif kind == 'pickup':
            self._send(step, c.PICKUP, PickupRequest(id=self._id(a[1]), time=a[2]))
        elif kind == 'deliver':
            self._send(step, c.DELIVERED, DeliveryReport(id=self._id(a[1]), time=a[2]))
        elif kind == 'velocity':
            self._send(step, a[1], Float64(data=a[2]))
        elif kind == 'goto':
            x, y = self._target(a[1])
            self._send(step, c.X_VELOCITY, Float64(data=(x - self.pose[c.X_POSITION]) / DT))
            self._send(step, c.Y_VELOCITY, Float64(data=(y - self.pose[c.Y_POSITION]) / DT))
            self._send(step, c.ANGULAR_VELOCITY, Float64(data=0.0))
            self._zero_next = True

    def _target(self, where: Any) -> tuple[float, float]:
        if where == 'station':
            return PICKUP
        if where == 'carried_house':
            for p in self._latest:
                if p.id == self._carried:
                    return p.location_x, p.location_y
            return PICKUP
        if isinstance(where, int):
            return HOUSES[where]
        return where


def sim_event(ev: w.Event) -> tuple:
    return (KINDS[ev.kind], ev.package_id, ev.topic, ev.reason, ev.detail, ev.time)


def wire_event(ev: SimEvent) -> tuple:
    return (ev.kind, ev.package_id, ev.topic, ev.reason, ev.detail, ev.time)


def wire_package(p: PackageRequest) -> tuple:
    return (p.id, p.house_number, p.location_x, p.location_y, p.delivery_time, p.deadline,
            p.arrival_time)


class Oracle:
    """A pure World fed what the driver logged, in the order the simulator applies it
    (docs/simulator.md): gated inputs of step k-1 by topic name, the step, then /addRequest
    messages in arrival order; checks events, queues and the sender-visible properties."""

    def __init__(self, track_file: str) -> None:
        self.world = w.World(load_track(track_file), lost_limit=NEVER_LOST)
        self.track = self.world.track
        self.done = 0                        # log entries checked
        self.previous: Step | None = None
        self.unanswered: deque[PackageRequest] = deque()
        self.ledger: dict[int, tuple] = {}   # accepted and not delivered: id -> wire_package
        self.figures = {t: {'accepted': 0, 'refused': 0} for t in (
            c.ADD_REQUEST, c.PICKUP, c.DELIVERED, 'velocity')}

    def check(self, steps: list[Step]) -> None:
        for step in steps[self.done:]:
            self._check_step(step)
            self.done += 1
            self.previous = step

    def _check_step(self, step: Step) -> None:
        world, prev = self.world, self.previous
        assert step.k == (0 if prev is None else prev.k + 1), 'a step was skipped'
        assert step.t == step.k * DT
        sent = {t: [m for topic, m in prev.gated if topic == t] for t in GATED} if prev else {}
        for topic in sorted(sent):
            for msg in sent[topic]:
                if topic == c.PICKUP:
                    world.pickup(int(msg.id))
                elif topic == c.DELIVERED:
                    world.deliver(int(msg.id))
                else:
                    d = world.set_velocity(**{VELOCITY_AXIS[topic]: msg.data}, topic=topic)
                    self.figures['velocity']['accepted' if d.accepted else 'refused'] += 1
        if step.k > 0:
            world.advance(DT, now=step.t)
        if prev is not None:
            self.unanswered.extend(prev.adds)
        answered = [e for e in step.events if e.topic == c.ADD_REQUEST]
        assert len(answered) <= len(self.unanswered), 'an /addRequest answered twice'
        applied = [self.unanswered.popleft() for _ in answered]
        for msg in applied:
            world.add_request(int(msg.house_number), msg.delivery_time, msg.deadline,
                              msg.location_x, msg.location_y)
        expected = [sim_event(e) for e in world.drain_events()]
        got = [wire_event(e) for e in step.events if e.kind != SimEvent.KIND_RUN_COMPLETE]
        assert got == expected, f'step {step.k}: events differ from the pure World'

        # One answer per message, on its own topic, each refusal with its reason.
        for topic in (c.PICKUP, c.DELIVERED):
            answers = [e for e in step.events if e.topic == topic]
            assert len(answers) == len(sent.get(topic, [])), f'{topic}: not one answer each'
        for ev in step.events:
            if ev.kind == SimEvent.KIND_REFUSED:
                assert ev.topic in (*GATED, c.ADD_REQUEST) and len(ev.reason) > 10, ev
        for topic in (c.PICKUP, c.DELIVERED):
            for ev in step.events:
                if ev.topic == topic:
                    ok = ev.kind != SimEvent.KIND_REFUSED
                    self.figures[topic]['accepted' if ok else 'refused'] += 1
        for msg, ev in zip(applied, answered, strict=True):
            ok = ev.kind == SimEvent.KIND_ARRIVED
            self.figures[c.ADD_REQUEST]['accepted' if ok else 'refused'] += 1
            if ok:
                self.ledger[ev.package_id] = self._as_recorded(msg, ev)
        for ev in step.events:
            if ev.kind == SimEvent.KIND_PICKED_UP:
                assert world.packages[ev.package_id].picked_up == ev.time
            if ev.kind == SimEvent.KIND_DELIVERED:
                assert self.ledger.pop(ev.package_id)

        # The queue the sender sees: exactly the accepted, undelivered packages, as sent.
        if step.queue is not None:
            assert step.queue.time == step.t
            got_queue = [wire_package(p) for p in step.queue.packages]
            assert got_queue == [wire_package(self._as_msg(p)) for p in world.queue]
            assert got_queue == [self.ledger[i] for i in sorted(self.ledger)]

    def _as_recorded(self, msg: PackageRequest, ev: SimEvent) -> tuple:
        """The package the sender asked for: its fields as sent, the (0, 0) location filled in
        from the house, the id and arrival assigned on arrival."""
        x, y = msg.location_x, msg.location_y
        if x == 0.0 and y == 0.0:
            house = self.track.houses[msg.house_number]
            x, y = house.x, house.y
        return (ev.package_id, msg.house_number, x, y, msg.delivery_time, msg.deadline, ev.time)

    @staticmethod
    def _as_msg(p: w.Package) -> PackageRequest:
        return PackageRequest(id=p.id, house_number=p.house, location_x=p.location_x,
                              location_y=p.location_y, delivery_time=p.delivery_time,
                              deadline=p.deadline, arrival_time=p.arrival)


def wait_until(predicate: Callable[[], Any], what: str, timeout: float = TIMEOUT) -> Any:
    """The kit's wait, with this module's generous timeout and a fine poll."""
    return kit_wait(predicate, timeout, what, interval=0.001)


def call(node: Node, srv_type: Any, name: str, request: Any) -> Any:
    client = node.create_client(srv_type, name)
    assert client.wait_for_service(timeout_sec=TIMEOUT), name
    future = client.call_async(request)
    wait_until(future.done, f'an answer from {name}')
    return future.result()


@pytest.mark.timeout(400)
def test_course_topics_into_the_simulator(context, spinning, tmp_path):
    """/addRequest, /pickup, /delivered (and the velocities the driver needs, some bad) in
    batches: the simulator keeps stepping, answers every message once on /ecs/events, and
    its events, queues and final results are those of the pure World fed the same inputs."""
    track = str(write_course_like_track(tmp_path / 'track.yaml'))
    scenario = tmp_path / 'open.yaml'
    scenario.write_text('end: {all_delivered: false, max_time: 100000}\nrequests: []\n')
    params = {'mode': 'lockstep', 'track_file': track, 'scenario_file': str(scenario),
              'lockstep_participants': [DRIVER], 'lockstep_ack_timeout': 3600.0,
              # Random velocities and teleports drive the AGV anywhere: the run must go on
              # (the judge's lost rule is tested on its own, test/ecs/test_ecs_world.py).
              'lost_limit': NEVER_LOST}
    sim = EcsSimNode(context=context, parameter_overrides=[
        Parameter(k, value=v) for k, v in params.items()])
    driver = Driver(context)
    caller = Node('fuzz_caller', context=context)
    spinning.add(sim, driver, caller)
    driver.wait_idle()
    oracle = Oracle(track)
    sent = {'batches': 0}

    @settings(LIVE, max_examples=examples(80))
    @given(steps=plan)
    def batch(steps: list[list]) -> None:
        sent['batches'] += 1
        driver.submit(steps)
        driver.wait_idle()
        oracle.check(driver.steps())

    batch()
    # Held still between steps: the simulator's own record is the oracle's, byte for byte.
    assert w.results_json(sim.world.results()) == w.results_json(oracle.world.results())
    assert oracle.unanswered == deque()
    # Still answering its services after it all.
    ok = call(caller, SubmitRequest, c.SUBMIT_REQUEST, SubmitRequest.Request(
        request=PackageRequest(house_number=2, delivery_time=1.0, deadline=500.0)))
    assert ok.accepted and ok.id == len(oracle.world.packages) + 1
    bad = call(caller, SubmitRequest, c.SUBMIT_REQUEST, SubmitRequest.Request(
        request=PackageRequest(house_number=2, delivery_time=math.nan, deadline=500.0)))
    assert not bad.accepted and bad.reason.startswith('delivery_time must be a finite')
    figures = oracle.figures
    note(batches=sent['batches'], steps=len(driver.log), **figures)
    print(f'\n[fuzz topics] {sent["batches"]} batches, {len(driver.log)} steps: ' + ', '.join(
        f'{t} {f["accepted"]} accepted / {f["refused"]} refused' for t, f in figures.items()))
    for topic in (c.ADD_REQUEST, c.PICKUP, c.DELIVERED):
        assert figures[topic]['accepted'] > 0 and figures[topic]['refused'] > 0, topic
        assert sum(figures[topic].values()) >= examples(1000), topic


# --- more than any reader depth ------------------------------------------------------------
FLOOD = 300


def test_a_burst_of_requests_is_answered_to_the_last(context, tmp_path):
    """Requests sent while the simulator is busy (here: not spun at all) are each answered
    once it gets to them: none is dropped without a word to the sender."""
    track = str(write_course_like_track(tmp_path / 'track.yaml'))
    scenario = tmp_path / 'open.yaml'
    scenario.write_text('end: {all_delivered: false, max_time: 100000}\nrequests: []\n')
    sim = EcsSimNode(context=context, parameter_overrides=[Parameter(k, value=v) for k, v in {
        'mode': 'realtime', 'real_time_factor': 10.0, 'track_file': track,
        'scenario_file': str(scenario)}.items()])
    sender = Node('fuzz_flood_sender', context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(sim)
    try:
        pub = sender.create_publisher(PackageRequest, c.ADD_REQUEST, qos_for(c.ADD_REQUEST))
        wait_until(lambda: pub.get_subscription_count() == 1, 'the simulator to subscribe')
        for i in range(FLOOD):
            pub.publish(PackageRequest(house_number=2, delivery_time=1.0, deadline=float(i)))
        time.sleep(1.0)                     # delivered to the simulator's reader, not taken

        def answered() -> list[w.Event]:
            return [e for e in sim.world.events if e.topic == c.ADD_REQUEST]
        seen, quiet_since = 0, time.monotonic()
        while len(answered()) < FLOOD and time.monotonic() - quiet_since < 3.0:
            executor.spin_once(timeout_sec=0.05)
            if len(answered()) > seen:
                seen, quiet_since = len(answered()), time.monotonic()
        deadlines = [sim.world.packages[e.package_id].deadline for e in answered()]
        assert deadlines == [float(i) for i in range(FLOOD)], (len(deadlines), deadlines[:3])
        note(sent=FLOOD, answered_in_order=len(deadlines))
    finally:
        executor.shutdown(timeout_sec=1)
        sim.destroy_node()
        sender.destroy_node()


# --- bytes that are not a message ----------------------------------------------------------
def test_malformed_messages_never_reach_the_rules(context, spinning, tmp_path):
    """Over DDS a message cannot lack a field or have one of the wrong type: only bytes that
    do not deserialise can, and the RMW drops those before any callback (nothing to refuse,
    nothing the sender is told). What matters: the simulator does not crash, keeps stepping
    and takes the next good message."""
    track = str(write_course_like_track(tmp_path / 'track.yaml'))
    scenario = tmp_path / 'open.yaml'
    scenario.write_text('end: {all_delivered: false, max_time: 100000}\nrequests: []\n')
    sim = EcsSimNode(context=context, parameter_overrides=[Parameter(k, value=v) for k, v in {
        'mode': 'realtime', 'real_time_factor': 10.0, 'track_file': track,
        'scenario_file': str(scenario)}.items()])
    sender = Node('fuzz_raw_sender', context=context)
    events: list[SimEvent] = []
    sender.create_subscription(SimEvent, c.EVENTS, events.append, qos_for(c.EVENTS))
    good = {c.ADD_REQUEST: PackageRequest(house_number=2, delivery_time=1.0, deadline=100.0),
            c.PICKUP: PickupRequest(id=7), c.DELIVERED: DeliveryReport(id=7)}
    pubs = {t: sender.create_publisher(type(m), t, qos_for(t)) for t, m in good.items()}
    spinning.add(sim, sender)
    wait_until(lambda: all(p.get_subscription_count() for p in pubs.values()), 'the simulator')
    wait_until(lambda: sim.world.time > 0.0, 'the first steps')
    rng = random.Random(0)
    sent = refused_by_rmw = 0
    for topic, msg in good.items():
        wire = serialize_message(msg)
        garbage = [wire[:n] for n in range(len(wire))] + [wire + bytes(64), b'\xff' * 64]
        garbage += [rng.randbytes(rng.randrange(1, 200)) for _ in range(200)]
        for raw in garbage:
            try:
                pubs[topic].publish(raw)
                sent += 1
            except RuntimeError:            # the RMW refused to send it: the sender is told
                refused_by_rmw += 1
    before = sim.world.time
    pubs[c.ADD_REQUEST].publish(good[c.ADD_REQUEST])
    [arrived] = wait_until(lambda: [e for e in events if e.kind == SimEvent.KIND_ARRIVED],
                           'the good request')
    assert arrived.topic == c.ADD_REQUEST and arrived.package_id == 1
    wait_until(lambda: sim.world.time > before + 1.0, 'more steps')
    # Random bytes may decode as some PackageRequest; each such one was judged like any other.
    assert all(e.topic in good and e.reason for e in events if e.kind == SimEvent.KIND_REFUSED)
    note(sent=sent, refused_by_the_sender=refused_by_rmw)
    print(f'\n[fuzz raw] {sent} malformed messages sent, {refused_by_rmw} refused by the RMW '
          f'at the sender; {len(events) - 1} judged')


# --- /algorithm into the lifecycle manager ---------------------------------------------------
def casings(word: str) -> st.SearchStrategy:
    return st.lists(st.booleans(), min_size=len(word), max_size=len(word)).map(
        lambda up: ''.join(ch.upper() if u else ch.lower() for ch, u in zip(word, up,
                                                                              strict=True)))


blank = st.sampled_from(['', ' ', '\t', '\n', '\r\n ', '\u00a0', '\u3000', '\x00', '\x00x'])
named = st.tuples(blank, st.sampled_from(['FCFS', 'EDF', 'FIFO']).flatmap(casings), blank).map(
    ''.join)
algorithm_text = (
    st.text(max_size=20) | named | named
    | st.sampled_from(['ＥＤＦ', 'ﬁfo', 'EDF\u200b', 'FCFS\x00', 'é' * 5000, '🚚', 'EDFX', 'FCF',
                       'F C F S', 'edf;', '\x7f', 'FCFS' * 4, ' ' * 17 + 'EDF'])
    | st.text(min_size=17, max_size=300)
    | st.integers(17, 100_000).map(lambda n: 'E' * n))


def lifecycle_id(node: Node) -> int:
    return node._state_machine.current_state[0]


@pytest.mark.timeout(300)
def test_algorithm_topic_into_the_manager(context, spinning):
    """Random unicode, long strings, case variants and FIFO on /algorithm, one at a time
    (/algorithm keeps one sample): every value the manager cannot use is refused on
    /apds/events with the reason, the algorithm in force unchanged; a usable one switches the
    active SS, exactly as parse_algorithm says."""
    ss = {c.FCFS: FcfsSchedulerNode(context=context), c.EDF: EdfSchedulerNode(context=context)}
    manager = LifecycleManagerNode(context=context, parameter_overrides=[
        Parameter('node_names', value=[c.SS_FCFS_NODE, c.SS_EDF_NODE]),
        Parameter('heartbeat_period', value=0.0)])
    sender = Node('fuzz_algorithm_sender', context=context)
    refusals: list[SimEvent] = []
    lock = threading.Lock()

    def on_event(ev: SimEvent) -> None:
        with lock:
            refusals.append(ev)
    sender.create_subscription(SimEvent, c.APDS_EVENTS, on_event, qos_for(c.APDS_EVENTS))
    pub = sender.create_publisher(String, c.ALGORITHM, qos_for(c.ALGORITHM))
    pub.publish(String(data=c.FCFS))   # latched, as the simulator's: the SS bring-up activates
    spinning.add(*ss.values(), manager, sender)
    wait_until(lambda: manager.active, 'the manager to bring the SS nodes up')
    wait_until(lambda: pub.get_subscription_count() >= 1 and sender.count_publishers(
        c.APDS_EVENTS) >= 1, 'the manager to subscribe')
    figures = {'refused': 0, 'switched': 0, 'unchanged': 0}

    @settings(LIVE, max_examples=examples(100))
    @given(texts=st.lists(algorithm_text, min_size=20, max_size=40))
    def batch(texts: list[str]) -> None:
        for text in texts:
            received = text.split('\x00')[0]   # rclpy sends a C string: NUL ends it
            value, problem = parse_algorithm(received)
            before, refused = manager.algorithm, len(refusals)
            pub.publish(String(data=text))
            if problem is not None:
                wait_until(lambda r=refused: len(refusals) > r, f'a refusal of {text[:40]!r}')
                with lock:
                    [ev] = refusals[refused:]
                assert (ev.kind, ev.topic) == (SimEvent.KIND_REFUSED, c.ALGORITHM)
                assert ev.reason.startswith('/algorithm ') and ev.reason.endswith(problem)
                assert manager.algorithm == before and manager.refused_algorithms == len(
                    refusals)
                figures['refused'] += 1
            elif value != before:
                wait_until(lambda v=value: manager.algorithm == v and not manager.busy,
                           f'the switch to {value}')
                figures['switched'] += 1
            else:
                figures['unchanged'] += 1
            active = manager.algorithm
            assert lifecycle_id(ss[active]) == State.PRIMARY_STATE_ACTIVE
            other = c.EDF if active == c.FCFS else c.FCFS
            assert lifecycle_id(ss[other]) == State.PRIMARY_STATE_INACTIVE

    batch()
    time.sleep(0.2)
    assert len(refusals) == figures['refused'] == manager.refused_algorithms
    note(**figures)
    print(f'\n[fuzz /algorithm] {sum(figures.values())} values: {figures["refused"]} refused, '
          f'{figures["switched"]} switched, {figures["unchanged"]} accepted unchanged')
    assert sum(figures.values()) >= examples(2000) and figures['switched'] > 0
