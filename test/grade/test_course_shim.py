"""The project's own ros_shim client (test/grade/programs/ros_shim.py), which the grader's
course-style test programs import, against a live endpoint, in both API styles: if it breaks,
every graded fixture program breaks with it."""

from __future__ import annotations

import importlib.util
import json
import threading
from collections.abc import Iterator
from pathlib import Path
from types import ModuleType
from typing import Any

import pytest
from kit.shim_harness import scenario_file, sim_endpoint
from kit.waits import free_port, wait_until

PROGRAMS = Path(__file__).resolve().parent / 'programs'
HOUSE1 = {'delivery_time': 2, 'locationX': 575, 'locationY': 265, 'houseNumber': 1,
          'deadline': 500}


def fresh_shim(port: int) -> ModuleType:
    """A new instance of the shim module (its state is per module: probe, shutdown)."""
    spec = importlib.util.spec_from_file_location(f'ros_shim_{port}_{id(object())}',
                                                  PROGRAMS / 'ros_shim.py')
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    module.PORT = port
    return module


@pytest.fixture(scope='module')
def endpoint(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Any]:
    path = tmp_path_factory.mktemp('shim') / 'empty.yaml'
    scenario = scenario_file(path, [], max_time=100000.0, all_delivered=False)
    with sim_endpoint(scenario=scenario, rtf=5.0) as ep:
        yield ep


@pytest.fixture
def shim(endpoint: Any) -> Iterator[ModuleType]:
    module = fresh_shim(endpoint.shim.port)
    yield module
    module.rospy.signal_shutdown('test over')


class Latest:
    """A subscriber callback keeping every value it was handed."""

    def __init__(self) -> None:
        self.values: list[Any] = []

    def __call__(self, value: Any) -> None:
        self.values.append(value)

    def last(self) -> Any:
        return self.values[-1] if self.values else None


def ids(queue: Any) -> set[int]:
    return {int(p['id']) for p in queue} if isinstance(queue, list) else set()


@pytest.mark.graph
def test_later_style_publishes_reads_adds_and_switches(shim, endpoint):
    rospy, std_msgs = shim.rospy, shim.std_msgs
    rospy.init_node('test')
    now, queue, algo, vx = Latest(), Latest(), Latest(), Latest()
    rospy.Subscriber('/time', std_msgs.Float64, now)
    rospy.Subscriber('/request', std_msgs.List, queue)
    rospy.Subscriber('/algorithm', std_msgs.String, algo)
    rospy.Subscriber('/AGVxVelocity', std_msgs.Float64, vx)

    reply = rospy.Publisher('/AGVxVelocity', std_msgs.Float64).publish(2.5)
    assert reply[std_msgs.Float64] == 2.5
    wait_until(lambda: vx.last() == 2.5, 5, 'the posted velocity read back')
    wait_until(lambda: len(set(now.values)) >= 3 and now.values[-1] > now.values[0], 5,
               '/time advancing')

    before = ids(wait_until(lambda: queue.values, 5, 'a /request reading')[-1])
    # a later-style Dictionary (std_msgs/) travels as given: the program JSON-encodes it
    assert rospy.Publisher('/addRequest', std_msgs.Dictionary).publish(json.dumps(HOUSE1))
    first = wait_until(lambda: ids(queue.last()) - before, 5, 'the added package queued')
    # a type outside std_msgs/ is JSON-encoded by the shim itself
    assert rospy.Publisher('/addRequest', shim.nav_msgs.Delivery).publish(HOUSE1)
    wait_until(lambda: ids(queue.last()) - before - first, 5, 'the second package queued')
    entry = next(p for p in queue.last() if int(p['id']) in first)
    assert (entry['houseNumber'], entry['locationX'], entry['deadline']) == (1, 575, 500)

    rospy.Publisher('/algorithm', std_msgs.String).publish('EDF')
    wait_until(lambda: algo.last() == 'EDF', 5, '/algorithm read back as EDF')
    rospy.Publisher('/algorithm', std_msgs.String).publish('FCFS')
    wait_until(lambda: algo.last() == 'FCFS', 5, '/algorithm read back as FCFS')
    assert not rospy.is_shutdown()
    rate = rospy.Rate(50)
    for _ in range(3):
        rate.sleep()


@pytest.mark.graph
def test_older_style_plain_names_raw_values(shim, endpoint, capsys):
    rospy = shim.rospy
    now, queue, vy = Latest(), Latest(), Latest()
    rospy.subscriber('/time', 'Float64', now)
    rospy.subscriber('/request', 'List', queue)
    rospy.subscriber('/AGVyVelocity', 'Float64', vy)
    assert rospy.publisher('/AGVyVelocity', 'Float64').publish(-1.5)['Float64'] == -1.5
    wait_until(lambda: vy.last() == -1.5, 5, 'the posted velocity read back')
    wait_until(lambda: len(set(now.values)) >= 2, 5, '/time advancing')

    before = ids(wait_until(lambda: queue.values, 5, 'a /request reading')[-1])
    add = rospy.publisher('/addRequest', 'Dictionary')
    # raw values: a dict given un-encoded arrives as its keys alone and is refused
    assert add.publish(HOUSE1) is None
    assert 'json.dumps' in capsys.readouterr().out
    assert add.publish(json.dumps(HOUSE1))['Dictionary']
    wait_until(lambda: ids(queue.last()) - before, 5, 'the added package queued')


@pytest.mark.graph
def test_a_subscriber_stops_for_good_on_its_first_error(shim, endpoint, capsys):
    calls = Latest()
    sub = shim.rospy.Subscriber('/no_such_topic', shim.std_msgs.Float64, calls)
    sub.thread.join(timeout=5)
    assert not sub.thread.is_alive() and calls.values == []
    assert 'ERROR PROCESSING REQUEST' in capsys.readouterr().out


@pytest.mark.graph
def test_a_failing_callback_ends_its_subscriber(shim, endpoint):
    hit = threading.Event()

    def broken(value: Any) -> None:
        hit.set()
        raise ValueError('a bug in the callback')

    sub = shim.rospy.Subscriber('/time', shim.std_msgs.Float64, broken)
    assert hit.wait(5)
    sub.thread.join(timeout=5)
    assert not sub.thread.is_alive()


@pytest.mark.unit
@pytest.mark.parametrize('start', ['init_node', 'subscriber', 'Publisher'])
def test_the_probe_exits_when_no_simulator_listens(start, capsys):
    shim = fresh_shim(free_port())
    with pytest.raises(SystemExit) as exc:
        if start == 'init_node':
            shim.rospy.init_node('x')
        elif start == 'subscriber':
            shim.rospy.subscriber('/time', 'Float64', print)
        else:
            shim.rospy.Publisher('/time', shim.std_msgs.Float64)
    assert exc.value.code == 1
    assert capsys.readouterr().out.strip() == 'No simulation program found running!'
