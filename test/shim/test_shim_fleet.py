"""The ros_shim endpoint with several vehicles: vehicle k's topics as /k/<topic> (the course's
later shim's names), the unprefixed ones vehicle 1's; /pickup and /delivered with a vehicle;
every vehicle the simulator does not have refused with its reason before anything reaches
the simulator; one vehicle exactly as before. The pure rules first, then the real HTTP
server on a real two-vehicle simulator (rclpy, DDS)."""

from __future__ import annotations

import json
import urllib.error
import urllib.parse
import urllib.request
from typing import Any

import pytest
from kit.shim_harness import sim_endpoint
from kit.waits import wait_until

from apds_ros2 import constants as c
from apds_ros2.shim import protocol as p
from apds_ros2.shim import vehicles as fleet
from apds_ros2.tools.sim import parser as sim_parser

T = p.TOPICS


# --- the pure rules ----------------------------------------------------------------------------
@pytest.mark.unit
@pytest.mark.parametrize('path', ['/AGVxVelocity', '/1/AGVxVelocity', '/time', '/1/pickup',
                                  '/2/AGVxVelocity', '/1/request', '/nope', '/a b', '//time',
                                  '/0/time', '/02/AGVxPosition'])
def test_one_vehicle_resolves_exactly_as_the_protocol(path):
    try:
        expected: Any = p.resolve_topic(path).name
    except p.ProtocolError as exc:
        expected = (exc.status, exc.reason)
    try:
        topic, _ = fleet.resolve(path, 1)
        got: Any = topic.name
    except p.ProtocolError as exc:
        got = (exc.status, exc.reason)
    assert got == expected
    assert fleet.topic_table(1) == p.topic_table()


@pytest.mark.unit
def test_vehicles_resolve_under_their_number():
    assert fleet.resolve('/2/AGVxPosition', 3) == (T[c.X_POSITION], 2)
    assert fleet.resolve('/3/pickup/', 3) == (T[c.PICKUP], 3)
    assert fleet.resolve('/1/displacement', 3) == (T[c.DISPLACEMENT], 1)
    assert fleet.resolve('/AGVxPosition', 3) == (T[c.X_POSITION], 0)    # vehicle 1's
    assert fleet.resolve('/time', 3) == (T[c.TIME], 0)
    for path in ('/4/AGVxPosition', '/0/AGVxPosition', '/03/AGVxPosition',
                 '/99999999999999999999/time'):
        with pytest.raises(p.ProtocolError) as err:
            fleet.resolve(path, 3)
        assert err.value.status == 404 and '3 vehicles, /1/ to /3/' in err.value.reason
    with pytest.raises(p.ProtocolError) as err:
        fleet.resolve('/2/request', 3)                 # a shared topic has no vehicle
    assert err.value.status == 404 and 'vehicle topics' in err.value.reason
    with pytest.raises(p.ProtocolError) as err:
        fleet.resolve('/2//time', 3)
    assert err.value.status == 400


@pytest.mark.unit
def test_the_table_and_the_ros_names_of_three_vehicles():
    table = fleet.topic_table(3)
    assert table['/3/AGVxVelocity'] == 'std_msgs/Float64' and '/3/pickup' in table
    assert '/4/AGVxVelocity' not in table and '/2/request' not in table
    assert fleet.ros_topic(c.X_VELOCITY, 2, 3) == '/agv2/AGVxVelocity'
    assert fleet.ros_topic(c.X_VELOCITY, 0, 3) == '/agv1/AGVxVelocity'
    assert fleet.ros_topic(c.PICKUP, 2, 3) == c.PICKUP           # shared, vehicle in the msg
    assert fleet.ros_topic(c.X_VELOCITY, 0, 1) == c.X_VELOCITY    # the course's names
    assert fleet.key(c.X_POSITION, 1) == fleet.key(c.X_POSITION, 0) == c.X_POSITION
    assert fleet.key(c.X_POSITION, 2) == '/2/AGVxPosition'


@pytest.mark.unit
@pytest.mark.parametrize(('d', 'said', 'count', 'vehicle'), [
    ({'id': 1}, 0, 2, 1), ({'id': 1}, 2, 2, 2), ({'id': 1, 'vehicle': 2}, 0, 2, 2),
    ({'id': 1, 'vehicle': '2'}, 0, 2, 2), ({'id': 1, 'vehicle': 2.0}, 2, 2, 2),
    ({'id': 1, 'vehicle': None}, 0, 2, 1), ({'id': 1, 'vehicle': 1}, 0, 1, 1)])
def test_a_report_names_its_vehicle(d, said, count, vehicle):
    assert fleet.report_vehicle(d, said, count, c.PICKUP) == vehicle


@pytest.mark.unit
@pytest.mark.parametrize(('d', 'said', 'count', 'words'), [
    ({'vehicle': 3}, 0, 2, '1..2'), ({'vehicle': 0}, 0, 2, '1..2'),
    ({'vehicle': True}, 0, 2, '1..2'), ({'vehicle': 1.5}, 0, 2, '1..2'),
    ({'vehicle': 'two'}, 0, 2, '1..2'), ({'vehicle': [2]}, 0, 2, '1..2'),
    ({'vehicle': 2}, 0, 1, 'one vehicle'), ({'vehicle': 1}, 2, 2, "vehicle 2's")])
def test_a_bad_vehicle_key_is_refused(d, said, count, words):
    with pytest.raises(p.ProtocolError) as err:
        fleet.report_vehicle(d, said, count, c.PICKUP)
    assert err.value.status == 400 and words in err.value.reason


@pytest.mark.unit
def test_apds_sim_takes_vehicles():
    assert sim_parser('apds sim').parse_args(['--vehicles', '2']).vehicles == 2
    assert sim_parser('apds sim').parse_args([]).vehicles == 0      # the scenario's


# --- the endpoint on a two-vehicle simulator ------------------------------------------------
@pytest.fixture(scope='module')
def ep():
    with sim_endpoint(rtf=10.0, sim_params={'stop_at_end': False, 'vehicles': 2}) as e:
        wait_until(lambda: _get(e.url, '/time')['Float64'] > 0.2, what='the first steps')
        yield e


def _req(url: str, path: str, method: str = 'GET') -> tuple[int, dict]:
    r = urllib.request.Request(url + path, method=method)
    try:
        with urllib.request.urlopen(r, timeout=5) as resp:
            return resp.status, json.loads(resp.read())
    except urllib.error.HTTPError as err:
        return err.code, json.loads(err.read())


def _get(url: str, path: str) -> dict:
    status, body = _req(url, path)
    assert status == 200, body
    return body


def _post(url: str, path: str, name: str, value: Any) -> tuple[int, dict]:
    text = value if isinstance(value, str) else json.dumps(value)
    return _req(url, f'{path}?{urllib.parse.urlencode({name: text})}', 'POST')


@pytest.mark.graph
def test_the_endpoint_learns_the_simulators_vehicles_and_lists_them(ep):
    assert ep.shim.vehicles == ep.sim.world.count == 2
    table = _get(ep.url, '/')
    assert table == fleet.topic_table(2)
    assert '/2/AGVxPosition' in table and '/3/AGVxPosition' not in table


@pytest.mark.graph
def test_each_vehicles_pose_under_its_number(ep):
    v1, v2 = ep.sim.world.vehicles
    assert (v1.x, v1.y) != (v2.x, v2.y)
    for k, v in ((1, v1), (2, v2)):       # standing still: the published pose is the world's
        assert _get(ep.url, f'/{k}/AGVxPosition')['Float64'] == v.x
        assert _get(ep.url, f'/{k}/AGVyPosition')['std_msgs/Float64'] == v.y
        assert _get(ep.url, f'/{k}/AGVanglePosition')['Float64'] == pytest.approx(v.theta)
    assert _get(ep.url, '/AGVxPosition') == _get(ep.url, '/1/AGVxPosition')
    poses = _get(ep.url, '/ui/state')['vehicles']
    assert [(q['vehicle'], q['x'], q['y']) for q in poses] == [(1, v1.x, v1.y), (2, v2.x, v2.y)]


@pytest.mark.graph
def test_a_velocity_drives_its_vehicle_only(ep):
    v1, v2 = ep.sim.world.vehicles
    x1, x2 = v1.x, v2.x
    assert _post(ep.url, '/2/AGVxVelocity', 'Float64', '3') == (
        200, {'Float64': 3.0, 'topic': '/2/AGVxVelocity'})
    try:
        wait_until(lambda: v2.vx == 3.0, what="vehicle 2's velocity")
        wait_until(lambda: v2.x > x2 + 0.5, what='vehicle 2 moving')
        assert (v1.vx, v1.x) == (0.0, x1)
        assert _get(ep.url, '/2/AGVxVelocity')['Float64'] == 3.0
        assert _get(ep.url, '/AGVxVelocity')['Float64'] == 0.0
    finally:
        assert _post(ep.url, '/2/AGVxVelocity', 'Float64', '0')[0] == 200
    wait_until(lambda: v2.vx == 0.0, what='vehicle 2 stopped')
    assert v1.x == x1


def _event_of(ep: Any, pid: int, topic: str) -> dict | None:
    events = _get(ep.url, '/ui/state')['events']
    return next((e for e in events if e['id'] == pid and e['topic'] == topic and
                 e['kind'] in ('refused', 'picked_up', 'delivered')), None)


@pytest.mark.graph
@pytest.mark.parametrize(('path', 'report', 'pid'), [
    ('/2/pickup', {}, 4000), ('/pickup', {'vehicle': 2}, 4001), ('/2/delivered', {}, 4002)])
def test_a_report_reaches_the_simulator_as_vehicle_2(ep, path, report, pid):
    status, body = _post(ep.url, path, 'Dictionary', {'id': pid, **report})
    assert status == 200, body
    topic = c.PICKUP if 'pickup' in path else c.DELIVERED
    event = wait_until(lambda: _event_of(ep, pid, topic), what=f'the event of {pid}')
    assert event['vehicle'] == 2 and event['kind'] == 'refused', event
    assert 'vehicle 2' in event['text'] or 'not' in event['text'], event
    record = next(e for e in reversed(ep.sim.world.events) if e.package_id == pid)
    assert record.vehicle == 2
    assert _get(ep.url, f'/2{topic}')['Dictionary']['id'] == pid


@pytest.mark.graph
def test_a_vehicle_the_simulator_does_not_have_is_refused_before_the_simulator(ep):
    before = ep.shim.writes, len(ep.sim.world.events)
    for method, path in (('GET', '/3/AGVxPosition'), ('POST', '/3/AGVxVelocity?Float64=1'),
                         ('POST', '/3/pickup?Dictionary=%7B%22id%22%3A1%7D'),
                         ('GET', '/0/time')):
        status, body = _req(ep.url, path, method)
        assert status == 404 and '2 vehicles, /1/ to /2/' in body['error'], (path, body)
    for path, d in (('/pickup', {'id': 1, 'vehicle': 3}), ('/delivered', {'id': 1, 'vehicle': 'x'}),
                    ('/pickup', {'id': 1, 'vehicle': 0}), ('/1/pickup', {'id': 1, 'vehicle': 2})):
        status, body = _post(ep.url, path, 'Dictionary', d)
        assert status == 400 and 'vehicle' in body['error'], (path, d, body)
    status, body = _req(ep.url, '/2/request')
    assert status == 404 and 'vehicle topics' in body['error']
    # One good write after them: once it is out, so would be anything queued before it.
    assert _post(ep.url, '/2/AGVyVelocity', 'Float64', '0')[0] == 200
    wait_until(lambda: ep.shim.writes > before[0], what='the good write published')
    assert ep.shim.writes == before[0] + 1
    assert all(e.topic not in (c.PICKUP, c.DELIVERED) or e.package_id != 1
               for e in ep.sim.world.events[before[1]:])


@pytest.mark.graph
def test_vehicle_1_at_the_station_picks_up_through_the_unprefixed_topic(ep):
    wait_until(lambda: any(q['id'] == 1 for q in _get(ep.url, '/request')['List']),
               what='package 1 in the queue')
    v1, v2 = ep.sim.world.vehicles
    assert _post(ep.url, '/pickup', 'Dictionary', {'id': 1, 'vehicle': 1})[0] == 200
    event = wait_until(lambda: _event_of(ep, 1, c.PICKUP), what='the pickup of 1')
    assert (event['kind'], event['vehicle']) == ('picked_up', 1), event
    assert (v1.carried, v2.carried) == (1, None)
    state = wait_until(lambda: (s := _get(ep.url, '/ui/state'))['carried'] == 1 and s)
    assert [q['carried'] for q in state['vehicles']] == [1, None]
