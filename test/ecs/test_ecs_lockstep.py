"""The simulator node in lockstep mode over real DDS, driven by a scripted participant: the
/pickup and /delivered rules step by step, kinematics, determinism, joins and timeouts."""

from __future__ import annotations

import cmath
import math
import time
from collections.abc import Callable

import pytest
from kit.synthetic import HOUSES, PICKUP, write_course_like_track
from kit.waits import wait_until
from rclpy.context import Context
from rclpy.node import Node
from rclpy.parameter import Parameter
from std_msgs.msg import Float64

from apds_interfaces.msg import (
    DeliveryReport,
    PackageQueue,
    PackageRequest,
    PickupRequest,
    SimEvent,
)
from apds_ros2 import constants as c
from apds_ros2.ecs.node import EcsSimNode
from apds_ros2.lockstep.participant import IDLE_ACK_PERIOD, LockstepParticipant
from apds_ros2.qos import qos_for

pytestmark = pytest.mark.graph

TIMEOUT = 15.0
DT = 0.1
DRIVER = 'ecs_test_driver'
SENSORS = (c.TIME, c.X_POSITION, c.Y_POSITION, c.ANGLE_POSITION, c.DISPLACEMENT)
Script = Callable[['Driver', int, float], list]


class Driver(Node):
    """A lockstep participant that reacts to each step with ``script(driver, step, t)``:
    a list of (topic, message) to publish. Records what it saw at every step."""

    def __init__(self, context: Context, script: Script, name: str = DRIVER) -> None:
        super().__init__(name, context=context)
        self.script = script
        self.sensors: dict[str, float] = {}
        self.events: list[SimEvent] = []
        self.queues: list[PackageQueue] = []
        self.seen: list[tuple[int, float, dict[str, float]]] = []
        self.gate = LockstepParticipant(self, lockstep=True, on_step=self._on_step)
        for topic in SENSORS:
            self.gate.subscribe(Float64, topic, lambda m, t=topic: self.sensors.__setitem__(
                t, m.data))
        self.gate.subscribe(SimEvent, c.EVENTS, self.events.append)
        self.gate.subscribe(PackageQueue, c.REQUEST, self.queues.append)
        self.pubs = {t: self.create_publisher(Float64, t, qos_for(t))
                     for t in (c.X_VELOCITY, c.Y_VELOCITY, c.ANGULAR_VELOCITY)}
        self.pubs[c.PICKUP] = self.create_publisher(PickupRequest, c.PICKUP, qos_for(c.PICKUP))
        self.pubs[c.DELIVERED] = self.create_publisher(DeliveryReport, c.DELIVERED,
                                                       qos_for(c.DELIVERED))
        self.gate.join()

    def _on_step(self, step: int, t: float) -> None:
        self.seen.append((step, t, dict(self.sensors)))
        for topic, msg in self.script(self, step, t):
            self.gate.publish(self.pubs[topic], msg)

    def refusals(self, topic: str) -> list[SimEvent]:
        return [e for e in self.events if e.kind == SimEvent.KIND_REFUSED and e.topic == topic]

    def of_kind(self, kind: int) -> list[SimEvent]:
        return [e for e in self.events if e.kind == kind]


def velocity(vx: float, vy: float, omega: float = 0.0) -> list:
    return [(c.X_VELOCITY, Float64(data=vx)), (c.Y_VELOCITY, Float64(data=vy)),
            (c.ANGULAR_VELOCITY, Float64(data=omega))]


def jump(driver: Driver, x: float, y: float) -> list:
    """Velocities that carry the vehicle to (x, y) in one step."""
    s = driver.sensors
    return velocity((x - s[c.X_POSITION]) / DT, (y - s[c.Y_POSITION]) / DT)


def pickup(pid: int) -> tuple:
    return (c.PICKUP, PickupRequest(id=pid))


def delivered(pid: int) -> tuple:
    return (c.DELIVERED, DeliveryReport(id=pid))


@pytest.fixture
def ros(context, spinning, tmp_path):
    """Makes lockstep simulators (synthetic track) and drivers; destroys them after."""
    nodes: list[Node] = []
    track = str(write_course_like_track(tmp_path / 'track.yaml'))

    class Ros:
        ctx = context

        @staticmethod
        def sim(scenario: str, participants=(DRIVER,), **params) -> EcsSimNode:
            path = tmp_path / f'scenario{len(nodes)}.yaml'
            path.write_text(scenario)
            # The scripts teleport the AGV across the loop and drive circles off the road
            # to test the rules: the judge's lost rule is tested on its own (lost_limit 0).
            values = {'mode': 'lockstep', 'track_file': track, 'scenario_file': str(path),
                      'lockstep_participants': list(participants), 'lost_limit': 1e6,
                      **params}
            return Ros.add(EcsSimNode(context=context, parameter_overrides=[
                Parameter(k, value=v) for k, v in values.items()]))

        @staticmethod
        def driver(script: Script, name: str = DRIVER) -> Driver:
            return Ros.add(Driver(context, script, name))

        @staticmethod
        def add(node: Node) -> Node:
            nodes.append(node)
            spinning.add(node)
            return node

        @staticmethod
        def remove(node: Node) -> None:
            spinning.executor.remove_node(node)
            nodes.remove(node)
            time.sleep(0.1)          # let a spin under way let go of the node's entities
            node.destroy_node()

    yield Ros
    spinning.stop()
    for node in nodes:
        node.destroy_node()


def scenario(requests: list[tuple[float, int, float, float]], max_time: float = 3.0,
             start: tuple[float, float, float] | None = None) -> str:
    """A scenario of (at, house, delivery_time, deadline) that runs to max_time."""
    text = f'end: {{all_delivered: false, max_time: {max_time}}}\nrequests:\n'
    text += ''.join(f'  - {{at: {a}, house: {h}, delivery_time: {d}, deadline: {dl}}}\n'
                    for a, h, d, dl in requests) or '  []\n'
    if start:
        text += f'start: {{x: {start[0]}, y: {start[1]}, theta: {start[2]}}}\n'
    return text


def finish(sim: EcsSimNode, *drivers: Driver) -> None:
    """Wait for the end of the run and for every driver's reaction to its last step."""
    assert sim.wait_finished(TIMEOUT), 'the run did not finish'
    last = sim.results()['steps'] - 1
    end = time.monotonic() + TIMEOUT
    while any(not d.seen or d.seen[-1][0] < last for d in drivers):
        assert time.monotonic() < end, 'a driver did not see the last step'
        time.sleep(0.01)


def run(ros, text: str, script: Script, **params) -> tuple[EcsSimNode, Driver]:
    sim = ros.sim(text, **params)
    driver = ros.driver(script)
    finish(sim, driver)
    return sim, driver


# --- /pickup ----------------------------------------------------------------------------------
def test_pickup_refused_when_too_far_from_the_station(ros):
    def script(d, k, t):
        return jump(d, PICKUP[0], PICKUP[1] + 50) if k == 0 else [pickup(1)] if k == 1 else []
    sim, driver = run(ros, scenario([(0, 1, 1, 100)], max_time=0.5), script)
    [refused] = driver.refusals(c.PICKUP)
    assert refused.package_id == 1 and refused.time == pytest.approx(0.1)
    assert refused.reason.startswith('the AGV is 50.0 ft from the pickup station')
    assert sim.world.carried is None


def test_pickup_refused_for_a_package_not_in_the_queue(ros):
    def script(d, k, t):
        return [pickup(7)] if k == 0 else []
    _, driver = run(ros, scenario([(0, 1, 1, 100)], max_time=0.5), script)
    assert [e.reason for e in driver.refusals(c.PICKUP)] == ['package 7 is not in the queue']


def test_pickup_refused_when_already_carrying(ros):
    def script(d, k, t):
        return [pickup(1)] if k == 0 else [pickup(2)] if k == 1 else []
    sim, driver = run(ros, scenario([(0, 1, 1, 100), (0, 2, 1, 100)], max_time=0.5), script)
    assert [e.reason for e in driver.refusals(c.PICKUP)] == [
        'the AGV already carries package 1']
    assert sim.world.carried == 1


def test_pickup_accepted(ros):
    def script(d, k, t):
        return [pickup(1)] if k == 3 else []
    sim, driver = run(ros, scenario([(0.2, 2, 1, 100)], max_time=0.6), script)
    [ev] = driver.of_kind(SimEvent.KIND_PICKED_UP)
    assert (ev.package_id, ev.topic, ev.time) == (1, c.PICKUP, pytest.approx(0.3))
    record = sim.results()['packages'][0]
    assert (record['picked_up'], record['algorithm']) == (pytest.approx(0.3), c.FCFS)
    assert [[p.id for p in q.packages] for q in driver.queues] == [[], [1], [1]]
    assert driver.refusals(c.PICKUP) == []


# --- /delivered -------------------------------------------------------------------------------
def to_house_then(pid_house: int, reports: dict[int, int]) -> Script:
    """Pick up package 1 at step 0 while leaving for the house, stop there at step 1, then
    report delivered(reports[k]) at step k."""
    def script(d, k, t):
        if k == 0:
            return [pickup(1), *jump(d, *HOUSES[pid_house])]
        if k == 1:
            return velocity(0.0, 0.0)
        return [delivered(reports[k])] if k in reports else []
    return script


def test_delivered_refused_for_a_package_not_on_the_agv(ros):
    sim, driver = run(ros, scenario([(0, 3, 1, 100), (0, 1, 1, 100)], max_time=1.5),
                      to_house_then(3, {12: 2}))
    assert [e.reason for e in driver.refusals(c.DELIVERED)] == [
        'package 2 is not on the AGV (it carries package 1)']
    assert sim.world.carried == 1


def test_delivered_refused_when_too_far_from_the_house(ros):
    def script(d, k, t):
        return [pickup(1)] if k == 0 else [delivered(1)] if k == 12 else []
    _, driver = run(ros, scenario([(0, 3, 1, 100)], max_time=1.5), script)
    [refused] = driver.refusals(c.DELIVERED)
    assert refused.reason.startswith('the AGV is 282.2 ft from house 3')


def test_delivered_refused_too_early(ros):
    # Stopped at the house from t = 0.1 (the zero velocities of step 1 hold from t_1 on);
    # the report of step 10 is judged at t_10 = 1.0: 0.9 s of the 1 s delivery time.
    sim, driver = run(ros, scenario([(0, 3, 1, 100)], max_time=1.5), to_house_then(3, {10: 1}))
    [refused] = driver.refusals(c.DELIVERED)
    assert refused.reason == ("the AGV has stood still at house 3 for 0.90 s of the "
                              "package's delivery_time 1 s")
    assert sim.world.carried == 1


def test_delivered_accepted_after_delivery_time(ros):
    sim, driver = run(ros, scenario([(0, 3, 1, 100)], max_time=1.5),
                      to_house_then(3, {10: 1, 11: 1}))
    assert len(driver.refusals(c.DELIVERED)) == 1
    [ev] = driver.of_kind(SimEvent.KIND_DELIVERED)
    assert (ev.package_id, ev.time) == (1, pytest.approx(1.1))
    record = sim.results()['packages'][0]
    assert record['dropped_off'] == pytest.approx(1.1)
    assert record['lateness'] == pytest.approx(1.1 - 100)
    assert driver.queues[-1].packages == []               # it left the queue


def test_the_judge_ends_the_run_lost_off_the_road(ros):
    # Straight off the outer side at 100 ft/s: |e| passes the synthetic track's 45 ft reach
    # at t = 0.46 s (the places sit on its centreline), and the run ends at the next step.
    sim, driver = run(ros, scenario([(0, 1, 1, 100)], max_time=3.0),
                      lambda d, k, t: velocity(-100.0, 0.0) if k == 0 else [], lost_limit=0.0)
    r = sim.results()
    assert r['end'] == {'reason': 'lost', 'time': pytest.approx(0.5)}
    assert r['lost'] == {'time': pytest.approx(0.46), 'e': pytest.approx(-46.0)}
    assert r['steps'] == 6 and not r['complete']
    [ev] = [e for e in driver.of_kind(SimEvent.KIND_OFF_TRACK) if 'lost' in e.reason]
    assert ev.time == pytest.approx(0.46)


# --- kinematics, determinism --------------------------------------------------------------------
def circle(v: float = 30.0, omega: float = math.pi / 16) -> Script:
    def script(d, k, t):
        theta = d.sensors[c.ANGLE_POSITION]
        return velocity(v * math.cos(theta), v * math.sin(theta), omega)
    return script


def test_circle_over_ros_matches_closed_form(ros):
    v, omega = 30.0, math.pi / 16
    sim, driver = run(ros, scenario([], max_time=4.0), circle(v, omega))
    p0, theta0, phi = complex(*PICKUP), math.pi / 2, omega * DT
    assert [k for k, _, _ in driver.seen] == list(range(41))
    for k, t, s in driver.seen:
        assert t == k * DT and s[c.TIME] == t
        expected = p0 + v * DT * cmath.exp(1j * theta0) * (cmath.exp(1j * k * phi) - 1) / (
            cmath.exp(1j * phi) - 1)
        assert complex(s[c.X_POSITION], s[c.Y_POSITION]) == pytest.approx(expected, abs=1e-6)
        assert s[c.ANGLE_POSITION] == pytest.approx(theta0 + k * phi, abs=1e-9)
    assert sim.results()['steps'] == 41


def test_lockstep_runs_are_byte_identical(ros, tmp_path):
    """Same scenario, same scripted driver, twice: the same results file, byte for byte."""
    def script(d, k, t):
        out = circle()(d, k, t)
        if k == 0:
            out.append(pickup(1))
        if k in (5, 25):
            out.append(delivered(1))
        return out
    text = scenario([(0, 1, 1, 100), (0.5, 2, 2, 50), (1.3, 3, 1, 90)], max_time=3.0)
    files = []
    for i in range(2):
        files.append(tmp_path / f'run{i}.json')
        sim = ros.sim(text, results_file=str(files[-1]))
        driver = ros.driver(script)
        assert sim.wait_finished(TIMEOUT)
        ros.remove(driver)
        ros.remove(sim)
    first, second = (f.read_bytes() for f in files)
    assert first == second
    assert b'"refusals": 2' in first and b'"steps": 31' in first


# --- the barrier ------------------------------------------------------------------------------
def test_waits_for_every_participant_before_step_0(ros):
    sim = ros.sim(scenario([], max_time=0.3), participants=(DRIVER, 'ecs_test_late'))
    driver = ros.driver(lambda d, k, t: [])
    time.sleep(1.0)
    assert sim.results()['steps'] == 0 and driver.seen == []
    late = ros.driver(lambda d, k, t: [], name='ecs_test_late')
    finish(sim, driver, late)
    assert [k for k, _, _ in driver.seen] == [k for k, _, _ in late.seen] == [0, 1, 2, 3]


def test_a_silent_member_is_dropped_and_the_run_goes_on(ros):
    def hold_forever(d, k, t):
        d.gate.hold()                                 # never acks
        return []
    sim = ros.sim(scenario([], max_time=0.5), participants=(DRIVER, 'ecs_test_sleeper'),
                  lockstep_ack_timeout=0.5)
    ros.driver(lambda d, k, t: [])
    ros.driver(hold_forever, name='ecs_test_sleeper')
    assert sim.wait_finished(TIMEOUT)
    dropped = [e for e in sim.results()['events'] if e['kind'] == 'lockstep_dropped']
    assert [(e['topic'], e['detail']) for e in dropped] == [(c.ACK, '/ecs_test_sleeper')]
    assert dropped[0]['reason'].startswith('lockstep member /ecs_test_sleeper dropped: '
                                           'no ack for step 0 within 0.5 s')
    assert sim.results()['steps'] == 6


class Listener(Node):
    """A lockstep participant that reads /request only; ``idle`` or not. Records, per step,
    how many queues it has been handed."""

    def __init__(self, context: Context, idle: bool, name: str = 'ecs_test_listener') -> None:
        super().__init__(name, context=context)
        self.queues: list[PackageQueue] = []
        self.seen: list[tuple[int, int]] = []
        self.gate = LockstepParticipant(self, lockstep=True, on_step=self._on_step,
                                        idle=(lambda: True) if idle else None)
        self.gate.subscribe(PackageQueue, c.REQUEST, self.queues.append)
        self.gate.join()

    def _on_step(self, step: int, t: float) -> None:
        self.seen.append((step, len(self.queues)))

    def later(self, delay: float, action: Callable[[], None]) -> None:
        """Run ``action`` once, ``delay`` wall s from now, in the executor's thread."""
        def fire() -> None:
            self.destroy_timer(timer)
            action()
        timer = self.create_timer(delay, fire)


def test_an_idle_member_acks_only_the_steps_that_bring_it_input(ros, tmp_path):
    """The same run with the listener idle and not: the same results and the same inputs at
    the same steps, and far fewer acks from the idle one (/request comes once a second)."""
    text = scenario([(0, 1, 1, 100), (0.5, 2, 2, 50), (1.3, 3, 1, 90)], max_time=5.0)
    runs = []
    for idle in (False, True):
        path = tmp_path / f'idle-{idle}.json'
        sim = ros.sim(text, participants=(DRIVER, 'ecs_test_listener'), results_file=str(path))
        driver = ros.driver(circle())
        listener = ros.add(Listener(ros.ctx, idle))
        finish(sim, driver)
        end = time.monotonic() + TIMEOUT
        while not listener.seen or listener.seen[-1][0] < sim.results()['steps'] - 1:
            assert time.monotonic() < end, 'the listener did not see the last step'
            time.sleep(0.01)
        time.sleep(0.3)                                   # the last acks to be taken
        runs.append((path.read_bytes(), list(listener.seen), sim._coordinator.acks_received))
        for node in (listener, driver, sim):
            ros.remove(node)
    (busy_file, busy_seen, busy_acks), (idle_file, idle_seen, idle_acks) = runs
    assert idle_file == busy_file and idle_seen == busy_seen
    steps = len(busy_seen)
    assert steps == 51 and busy_acks == 2 * (steps + 1)      # two JOINs, two acks a step
    handed = [n for _, n in idle_seen]
    acked = [k for k, (a, b) in enumerate(zip([0, *handed[:-1]], handed, strict=True))
             if b > a or k % IDLE_ACK_PERIOD == 0]
    # The driver's JOIN and acks, then the listener's JOIN and its steps with input or k % 10.
    assert idle_acks == (steps + 1) + 1 + len(acked)
    assert idle_acks < busy_acks - steps // 2


def test_hold_wakes_an_idle_member_and_stops_the_world(ros):
    sim = ros.sim(scenario([], max_time=150.0), participants=(DRIVER, 'ecs_test_listener'))
    ros.driver(lambda d, k, t: [])
    listener = ros.add(Listener(ros.ctx, idle=True))
    def steps() -> int:
        return sim.results()['steps']
    wait_until(lambda: steps() > 0, TIMEOUT, 'the world stepping with the idle member')
    listener.later(0.0, listener.gate.hold)

    def still() -> bool:
        before = steps()
        time.sleep(0.5)
        return steps() == before
    wait_until(still, TIMEOUT, 'the world to stop on hold()')
    assert 0 < steps() < 1501, 'stopped by the hold, not by the end of the run'
    listener.later(0.0, listener.gate.release)
    assert sim.wait_finished(6 * TIMEOUT)


def test_add_request_topic_applies_at_the_next_step_boundary(ros):
    """A non-participant's /addRequest waits for the next step: its arrival is t_{k+1}."""
    def script(d, k, t):
        if k == 2:
            d.gate.hold()                             # the world waits at step 2
        return []
    sim = ros.sim(scenario([], max_time=0.5))
    driver = ros.driver(script)
    outsider = ros.add(Node('ecs_test_outsider', context=ros.ctx))
    pub = outsider.create_publisher(PackageRequest, c.ADD_REQUEST, qos_for(c.ADD_REQUEST))
    end = time.monotonic() + TIMEOUT
    while not (driver.seen and driver.seen[-1][0] == 2) and time.monotonic() < end:
        time.sleep(0.01)
    while outsider.count_subscribers(c.ADD_REQUEST) == 0:
        time.sleep(0.01)
    pub.publish(PackageRequest(house_number=2, delivery_time=1.0, deadline=60.0))
    time.sleep(0.5)
    assert sim.world.packages == {}                   # not before the boundary
    driver.gate.release()
    assert sim.wait_finished(TIMEOUT)
    [p] = sim.results()['packages']
    assert (p['id'], p['house'], p['arrival'], p['source']) == (1, 2, pytest.approx(0.3), 'topic')
    assert [e.package_id for e in driver.of_kind(SimEvent.KIND_ARRIVED)] == [1]
