"""The simulator node over real DDS, realtime mode: topics, types, e(t), services, the end."""

from __future__ import annotations

import itertools
import json
import math
import threading
import time

import pytest
import rclpy
from kit.synthetic import HOUSES, PICKUP, write_course_like_track
from rclpy.context import Context
from rclpy.node import Node
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock
from std_msgs.msg import Float64, String
from std_srvs.srv import Trigger

from apds_interfaces.msg import PackageQueue, PackageRequest, SimEvent
from apds_interfaces.srv import SubmitRequest
from apds_ros2 import constants as c
from apds_ros2.ecs.config import ConfigError
from apds_ros2.ecs.node import EcsSimNode
from apds_ros2.qos import qos_for

pytestmark = pytest.mark.graph

TIMEOUT = 10.0
TYPES = {c.TIME: Float64, c.CLOCK: Clock, c.X_POSITION: Float64, c.Y_POSITION: Float64,
         c.ANGLE_POSITION: Float64, c.ANGLE_POSITION_SPEC: Float64, c.DISPLACEMENT: Float64,
         c.REQUEST: PackageQueue, c.ALGORITHM: String, c.EVENTS: SimEvent}


def scenario_file(tmp_path, text: str, name: str = 'scenario.yaml') -> str:
    path = tmp_path / name
    path.write_text(text)
    return str(path)


ONE_REQUEST = """
end: {all_delivered: false, max_time: 1000}
requests: [{at: 0, delivery_time: 2, house: 1, deadline: 200}]
"""


class Listener(Node):
    """Records every message of the simulator's output topics."""

    def __init__(self, context: Context) -> None:
        super().__init__('ecs_test_listener', context=context)
        self.got: dict[str, list] = {t: [] for t in TYPES}
        self._lock = threading.RLock()
        for topic, msg_type in TYPES.items():
            self.create_subscription(msg_type, topic, lambda m, t=topic: self._on(t, m),
                                     qos_for(topic))

    def _on(self, topic: str, msg) -> None:
        with self._lock:
            self.got[topic].append(msg)

    def wait_for(self, predicate, timeout: float = TIMEOUT):
        """Wait until ``predicate(got)`` is truthy; return it."""
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            with self._lock:
                value = predicate(self.got)
            if value:
                return value
            time.sleep(0.01)
        raise AssertionError(f'timed out waiting; got counts '
                             f'{ {t: len(v) for t, v in self.got.items()} }')

    def events(self, kind: int) -> list[SimEvent]:
        with self._lock:
            return [e for e in self.got[c.EVENTS] if e.kind == kind]


@pytest.fixture
def ros(context, spinning, tmp_path):
    """Makes simulator (realtime, synthetic track) and helper nodes; destroys them after."""
    nodes: list[Node] = []
    track = str(write_course_like_track(tmp_path / 'track.yaml'))

    class Ros:
        ctx = context

        @staticmethod
        def sim(scenario: str = ONE_REQUEST, **params) -> EcsSimNode:
            values = {'mode': 'realtime', 'real_time_factor': 10.0, 'track_file': track,
                      'scenario_file': scenario_file(tmp_path, scenario), **params}
            node = EcsSimNode(context=context, parameter_overrides=[
                Parameter(k, value=v) for k, v in values.items()])
            return Ros.add(node)

        @staticmethod
        def add(node: Node) -> Node:
            nodes.append(node)
            spinning.add(node)
            return node

        @staticmethod
        def call(node: Node, srv_type, name: str, request):
            client = node.create_client(srv_type, name)
            assert client.wait_for_service(timeout_sec=TIMEOUT), name
            future = client.call_async(request)
            end = time.monotonic() + TIMEOUT
            while not future.done() and time.monotonic() < end:
                time.sleep(0.01)
            assert future.done(), f'{name}: no answer'
            return future.result()

    yield Ros
    spinning.stop()
    for node in nodes:
        node.destroy_node()


def test_publishes_every_topic_with_its_type(ros):
    listener = ros.add(Listener(ros.ctx))
    ros.sim()
    got = listener.wait_for(lambda g: all(len(g[t]) >= 3 for t in (c.TIME, c.DISPLACEMENT))
                            and g[c.REQUEST] and g[c.ALGORITHM] and g[c.EVENTS] and g)
    for topic, msg_type in TYPES.items():
        assert isinstance(got[topic][0], msg_type), topic
    times = [m.data for m in got[c.TIME]]
    assert all(t == round(t / 0.1) * 0.1 for t in times)       # k * step, not accumulated
    assert [round(b - a, 9) for a, b in itertools.pairwise(times)] == [0.1] * (len(times) - 1)
    assert got[c.X_POSITION][0].data == PICKUP[0] and got[c.Y_POSITION][0].data == PICKUP[1]
    assert got[c.ANGLE_POSITION][0].data == got[c.ANGLE_POSITION_SPEC][0].data == math.pi / 2
    assert got[c.ALGORITHM][0].data == c.FCFS
    queue = got[c.REQUEST][0]
    assert [(p.id, p.house_number, p.location_x, p.location_y, p.delivery_time, p.deadline,
             p.arrival_time) for p in queue.packages] == [(1, 1, *HOUSES[1], 2.0, 200.0, 0.0)]
    arrived = got[c.EVENTS][0]
    assert (arrived.kind, arrived.package_id, arrived.time) == (SimEvent.KIND_ARRIVED, 1, 0.0)
    clock = got[c.CLOCK][-1].clock
    assert any(abs(clock.sec + clock.nanosec * 1e-9 - t) < 1e-9 for t in times)


def test_request_is_republished_every_request_period(ros):
    listener = ros.add(Listener(ros.ctx))
    ros.sim(request_period=0.5)
    got = listener.wait_for(lambda g: len(g[c.REQUEST]) >= 4 and g)
    stamps = [round(m.time, 6) for m in got[c.REQUEST][:4]]
    assert stamps == [stamps[0] + 0.5 * i for i in range(4)]
    assert all(len(m.packages) == 1 for m in got[c.REQUEST][:4])


@pytest.mark.parametrize(('dx', 'theta', 'sign'), [
    (+6.0, math.pi / 2, +1), (-6.0, math.pi / 2, -1),
    (+6.0, -math.pi / 2, -1), (-6.0, -math.pi / 2, +1)],
    ids=['inside-down', 'outside-down', 'inside-up', 'outside-up'])
def test_displacement_sign_over_ros(ros, dx, theta, sign):
    """The left straight runs down the screen at x = 52.5; e > 0 when the track lies to the
    AGV's right, whichever way it faces."""
    listener = ros.add(Listener(ros.ctx))
    ros.sim(f'end: {{max_time: 100}}\nstart: {{x: {PICKUP[0] + dx}, y: {PICKUP[1]}, '
            f'theta: {theta}}}\n')
    got = listener.wait_for(lambda g: g[c.DISPLACEMENT] and g)
    assert got[c.DISPLACEMENT][0].data == pytest.approx(sign * 6.0, abs=1e-9)


def test_velocity_commands_move_the_vehicle(ros):
    listener = ros.add(Listener(ros.ctx))
    sim = ros.sim()
    pub_node = ros.add(Node('ecs_test_commander', context=ros.ctx))
    pubs = {t: pub_node.create_publisher(Float64, t, qos_for(t))
            for t in (c.X_VELOCITY, c.Y_VELOCITY, c.ANGULAR_VELOCITY)}
    listener.wait_for(lambda g: g[c.TIME])
    for topic, value in ((c.X_VELOCITY, 5.0), (c.Y_VELOCITY, -2.0), (c.ANGULAR_VELOCITY, 0.1)):
        while pub_node.count_subscribers(topic) == 0:
            time.sleep(0.01)
        pubs[topic].publish(Float64(data=value))
    listener.wait_for(lambda g: sim.world.omega == 0.1 and len(g[c.TIME]) > 0)
    start = sim.world.time, sim.world.x, sim.world.y, sim.world.theta
    listener.wait_for(lambda g: sim.world.time > start[0] + 1.0)
    t, x, y, theta = sim.world.time, sim.world.x, sim.world.y, sim.world.theta
    assert (x - start[1], y - start[2], theta - start[3]) == pytest.approx(
        (5.0 * (t - start[0]), -2.0 * (t - start[0]), 0.1 * (t - start[0])), abs=1e-6)
    pubs[c.X_VELOCITY].publish(Float64(data=math.nan))
    refused = listener.wait_for(lambda g: listener.events(SimEvent.KIND_REFUSED))
    assert (refused[0].topic, refused[0].reason) == (
        c.X_VELOCITY, "velocity must be finite, got {'vx': nan}")


def test_submit_request_service_accepts_and_refuses(ros):
    listener = ros.add(Listener(ros.ctx))
    ros.sim()
    listener.wait_for(lambda g: g[c.REQUEST])             # step 0 has made package 1
    caller = ros.add(Node('ecs_test_caller', context=ros.ctx))
    ok = ros.call(caller, SubmitRequest, c.SUBMIT_REQUEST, SubmitRequest.Request(
        request=PackageRequest(id=77, house_number=2, delivery_time=1.0, deadline=300.0)))
    assert (ok.accepted, ok.id, ok.reason) == (True, 2, '')     # 1 is the scenario's
    bad = ros.call(caller, SubmitRequest, c.SUBMIT_REQUEST, SubmitRequest.Request(
        request=PackageRequest(house_number=9, delivery_time=1.0, deadline=300.0)))
    assert (bad.accepted, bad.id) == (False, PackageRequest.ID_UNASSIGNED)
    assert bad.reason == 'unknown house_number 9 (houses: 1, 2, 3)'


def test_add_request_topic_refusals_become_events(ros):
    listener = ros.add(Listener(ros.ctx))
    sim = ros.sim()
    node = ros.add(Node('ecs_test_adder', context=ros.ctx))
    pub = node.create_publisher(PackageRequest, c.ADD_REQUEST, qos_for(c.ADD_REQUEST))
    while node.count_subscribers(c.ADD_REQUEST) == 0:
        time.sleep(0.01)
    listener.wait_for(lambda g: g[c.REQUEST])             # step 0 has made package 1
    h1 = HOUSES[1]
    for req in (PackageRequest(house_number=1, delivery_time=-1.0, deadline=10.0),
                PackageRequest(house_number=1, delivery_time=1.0, deadline=math.inf),
                PackageRequest(house_number=0, delivery_time=1.0, deadline=10.0),
                PackageRequest(house_number=1, location_x=h1[0] - 60, location_y=h1[1],
                               delivery_time=1.0, deadline=10.0),
                PackageRequest(house_number=3, delivery_time=1.0, deadline=10.0)):
        pub.publish(req)
    refused = listener.wait_for(lambda g: len(listener.events(SimEvent.KIND_REFUSED)) >= 4
                                and listener.events(SimEvent.KIND_REFUSED))
    assert [e.topic for e in refused] == [c.ADD_REQUEST] * 4
    prefixes = ['delivery_time must be a finite number of seconds >= 0, got -1.0',
                'deadline must be a finite time in seconds, got inf',
                'unknown house_number 0 (houses: 1, 2, 3)',
                'location (515, 265) is 60.0 ft from house 1']
    assert all(e.reason.startswith(p) for e, p in zip(refused, prefixes, strict=True)), [
        e.reason for e in refused]
    arrived = listener.wait_for(lambda g: len(listener.events(SimEvent.KIND_ARRIVED)) >= 2
                                and listener.events(SimEvent.KIND_ARRIVED))
    assert [(e.package_id, e.topic) for e in arrived] == [(1, ''), (2, c.ADD_REQUEST)]
    queue = listener.wait_for(lambda g: [m for m in g[c.REQUEST] if len(m.packages) == 2])
    assert [p.house_number for p in queue[0].packages] == [1, 3]
    assert sim.world.packages[2].source == 'topic'


def test_add_to_q_button_adds_a_random_package(ros):
    listener = ros.add(Listener(ros.ctx))
    sim = ros.sim(seed=42)
    caller = ros.add(Node('ecs_test_caller', context=ros.ctx))
    listener.wait_for(lambda g: g[c.REQUEST])             # step 0 has made package 1
    answer = ros.call(caller, Trigger, c.ADD_RANDOM, Trigger.Request())
    assert answer.success
    p = sim.world.packages[2]
    assert answer.message == (f'package 2: house {p.house}, delivery_time {p.delivery_time:g} s,'
                              f' deadline {p.deadline:g} s')
    assert 1 <= p.delivery_time <= 6 and 100 <= p.deadline - p.arrival <= 1500
    listener.wait_for(lambda g: [m for m in g[c.REQUEST] if len(m.packages) == 2])


def test_set_edf_and_set_fcfs_buttons_switch_the_algorithm(ros):
    listener = ros.add(Listener(ros.ctx))
    ros.sim()
    caller = ros.add(Node('ecs_test_caller', context=ros.ctx))
    listener.wait_for(lambda g: g[c.ALGORITHM])
    assert ros.call(caller, Trigger, c.SET_EDF, Trigger.Request()).success
    listener.wait_for(lambda g: [m for m in g[c.ALGORITHM] if m.data == c.EDF])
    assert ros.call(caller, Trigger, c.SET_FCFS, Trigger.Request()).success
    got = listener.wait_for(lambda g: len(g[c.ALGORITHM]) >= 3 and g)
    assert [m.data for m in got[c.ALGORITHM]] == [c.FCFS, c.EDF, c.FCFS]
    assert [(e.topic, e.detail) for e in listener.events(SimEvent.KIND_ALGORITHM)] == [
        (c.SET_EDF, c.EDF), (c.SET_FCFS, c.FCFS)]


def test_end_of_run_writes_results_and_stops(ros, tmp_path):
    listener = ros.add(Listener(ros.ctx))
    results = tmp_path / 'out' / 'results.json'
    sim = ros.sim('end: {all_delivered: false, max_time: 1.0}\n', results_file=str(results))
    assert sim.wait_finished(TIMEOUT)
    done = listener.wait_for(lambda g: listener.events(SimEvent.KIND_RUN_COMPLETE))
    assert done[0].detail == str(results) and done[0].time == pytest.approx(1.0)
    data = json.loads(results.read_text())
    assert data['end'] == {'reason': 'max_time 1 s reached', 'time': 1.0}
    assert (data['steps'], len(data['trace']), data['complete']) == (11, 11, True)
    time.sleep(0.3)                                  # stop_at_end: no step after the last
    assert listener.got[c.TIME][-1].data == pytest.approx(1.0)
    assert sim.finished


def test_params_file_is_the_defaults(tmp_path):
    """config/ecs_sim.yaml loads through --params-file and says what the defaults say."""
    from pathlib import Path

    from apds_ros2.ecs.config import PARAMETERS
    config = Path(__file__).resolve().parents[2] / 'config' / 'ecs_sim.yaml'
    ctx = Context()
    rclpy.init(context=ctx, args=['--ros-args', '--params-file', str(config)])
    try:
        track = str(write_course_like_track(tmp_path / 'track.yaml'))
        node = EcsSimNode(context=ctx, parameter_overrides=[Parameter('track_file', value=track)])
        try:
            loaded = {name: node.get_parameter(name).value for name, _, _ in PARAMETERS}
            expected = {name: default for name, default, _ in PARAMETERS}
            expected['track_file'] = track
            assert loaded == expected
            assert node.config.lockstep_participants == (
                c.AGV_NODE, c.SS_FCFS_NODE, c.SS_EDF_NODE, c.DS_NODE, c.MANAGER_NODE)
        finally:
            node.destroy_node()
    finally:
        rclpy.shutdown(context=ctx)


@pytest.mark.parametrize(('name', 'value', 'message'), [
    ('mode', 'fast', "parameter 'mode': must be lockstep or realtime, got 'fast'"),
    ('step', 0.0, "parameter 'step': must be a finite number > 0, got 0.0"),
    ('physics_substeps', 0, "parameter 'physics_substeps': must be an integer >= 1, got 0"),
    ('algorithm', 'SJF', "parameter 'algorithm': must be '', FCFS or EDF, got 'SJF'"),
    ('scenario_file', '/nonexistent.yaml', "parameter 'scenario_file': no such file"),
    ('lockstep_participants', ['agv', 'agv'], "parameter 'lockstep_participants': names repeat"),
])
def test_bad_parameters_are_refused_with_the_parameter_named(context, tmp_path, name, value,
                                                             message):
    track = str(write_course_like_track(tmp_path / 'track.yaml'))
    with pytest.raises(ConfigError) as err:
        EcsSimNode(context=context, parameter_overrides=[
            Parameter('track_file', value=track), Parameter(name, value=value)])
    assert str(err.value).startswith(message)
