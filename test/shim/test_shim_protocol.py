"""The ros_shim endpoint: the protocol's pure rules, then the HTTP server against the simulator
(topic table, aliases of both ros_shim versions, raw and JSON values, namespaced topics, 4xx
with a reason on malformed input, keep-alive, the Reset button), never a crash."""

from __future__ import annotations

import http.client
import json
import math
import socket
import urllib.error
import urllib.parse
import urllib.request

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from kit.fuzz import examples
from kit.shim_harness import sim_endpoint
from kit.waits import wait_until

from apds_ros2 import constants as c
from apds_ros2.shim import protocol as p

T = p.TOPICS


# --- the pure protocol ---------------------------------------------------------------------
@pytest.mark.unit
def test_topic_table_lists_every_course_topic_and_the_vehicle_namespace():
    table = p.topic_table()
    for topic in (c.REQUEST, c.TIME, c.X_POSITION, c.Y_POSITION, c.ANGLE_POSITION,
                  c.ANGLE_POSITION_SPEC, c.DISPLACEMENT, c.ALGORITHM, c.X_VELOCITY,
                  c.Y_VELOCITY, c.ANGULAR_VELOCITY, c.PICKUP, c.DELIVERED, c.ADD_REQUEST):
        assert topic in table
    assert table[c.REQUEST] == 'std_msgs/List' and table[c.TIME] == 'std_msgs/Float64'
    assert table['/1/AGVxVelocity'] == 'std_msgs/Float64' and '/1/displacement' in table
    assert '/1/request' not in table


@pytest.mark.unit
@pytest.mark.parametrize(('path', 'topic'), [
    ('/AGVxVelocity', c.X_VELOCITY), ('/1/AGVxVelocity', c.X_VELOCITY),
    ('/1/displacement', c.DISPLACEMENT), ('/1/AGVanglePosition', c.ANGLE_POSITION),
    ('/AVGanglePosition', c.ANGLE_POSITION_SPEC), ('/time/', c.TIME)])
def test_resolve_topic(path, topic):
    assert p.resolve_topic(path).name == topic


@pytest.mark.unit
@pytest.mark.parametrize(('path', 'status'), [
    ('/nope', 404), ('/2/AGVxVelocity', 404), ('/1/request', 404), ('/../etc', 400),
    ('/a b', 400), ('//time', 400)])
def test_resolve_topic_refuses(path, status):
    with pytest.raises(p.ProtocolError) as err:
        p.resolve_topic(path)
    assert err.value.status == status and err.value.reason


def q(text: str) -> list[tuple[str, str]]:
    return urllib.parse.parse_qsl(text, keep_blank_values=True)


@pytest.mark.unit
@pytest.mark.parametrize(('query', 'value'), [
    ('Float64=3.5', 3.5), ('std_msgs%2FFloat64=-2', -2.0), ('Float64=%223.5%22', 3.5),
    ('std_msgs/Int64=7', 7.0), ('Float64=1e-3', 0.001)])
def test_float_values_raw_or_json(query, value):
    name, v = p.parse_query(q(query), T[c.X_VELOCITY])
    assert v == value and name in p.accepted_names(T[c.X_VELOCITY])


@pytest.mark.unit
@pytest.mark.parametrize('query', ['Float64=abc', 'Float64=NaN', 'Float64=Infinity',
                                   'Float64=true', 'Float64=', 'Float64=1&Float64=2',
                                   'String=3', 'Float64=1&std_msgs/Float64=1', ''])
def test_float_values_refused(query):
    with pytest.raises(p.ProtocolError) as err:
        p.parse_query(q(query), T[c.X_VELOCITY])
    assert err.value.status == 400 and err.value.reason


@pytest.mark.unit
def test_dictionary_json_encoded_under_any_alias():
    for name in ('Dictionary', 'std_msgs/Dictionary', 'nav_msgs/Delivery', 'String'):
        query = urllib.parse.urlencode({name: json.dumps({'id': 3})})
        assert p.parse_query(q(query), T[c.PICKUP]) == (name, {'id': 3})


@pytest.mark.unit
def test_dictionary_keys_only_form_is_refused_with_the_fix():
    # requests.post(url, params={'Dictionary': {...}}) sends the dict's keys alone.
    query = urllib.parse.urlencode({'Dictionary': {'houseNumber': 1, 'deadline': 9}},
                                   doseq=True)
    assert query == 'Dictionary=houseNumber&Dictionary=deadline'
    with pytest.raises(p.ProtocolError) as err:
        p.parse_query(q(query), T[c.ADD_REQUEST])
    assert err.value.status == 400
    assert 'keys' in err.value.reason and 'json.dumps' in err.value.reason
    with pytest.raises(p.ProtocolError, match='keys'):
        p.parse_query(q('Dictionary=id'), T[c.PICKUP])


@pytest.mark.unit
def test_bare_package_id_on_pickup_and_delivered():
    assert p.parse_query(q('Int64=4'), T[c.PICKUP])[1] == {'id': 4}
    assert p.parse_query(q('Dictionary=4'), T[c.DELIVERED])[1] == {'id': 4}
    with pytest.raises(p.ProtocolError):
        p.parse_query(q('Int64=4'), T[c.ADD_REQUEST])
    with pytest.raises(p.ProtocolError, match='integer'):
        p.parse_query(q('Int64=4.5'), T[c.PICKUP])


@pytest.mark.unit
def test_algorithm_values():
    assert p.parse_query(q('String=EDF'), T[c.ALGORITHM])[1] == 'EDF'
    assert p.parse_query(q('std_msgs/String=%22FCFS%22'), T[c.ALGORITHM])[1] == 'FCFS'
    assert p.algorithm_name('fifo') == c.FCFS and p.algorithm_name(' edf ') == c.EDF
    with pytest.raises(p.ProtocolError, match='unknown algorithm'):
        p.algorithm_name('LIFO')


@pytest.mark.unit
def test_add_request_fields_and_their_refusals():
    fields = p.add_request_fields({'delivery_time': 1, 'locationX': 575, 'locationY': 265,
                                   'houseNumber': 1, 'deadline': 500})
    assert fields == {'house_number': 1, 'delivery_time': 1.0, 'deadline': 500.0,
                      'location_x': 575.0, 'location_y': 265.0}
    assert p.add_request_fields({'houseNumber': '2', 'delivery_time': 1,
                                 'deadline': 9})['location_x'] == 0.0
    for bad, why in (({'delivery_time': 1, 'deadline': 9}, 'houseNumber'),
                     ({'houseNumber': 1, 'delivery_time': 'x', 'deadline': 9}, 'delivery_time'),
                     ({'houseNumber': 1.5, 'delivery_time': 1, 'deadline': 9}, 'houseNumber'),
                     ({'houseNumber': 1, 'delivery_time': 1, 'deadline': None}, 'deadline')):
        with pytest.raises(p.ProtocolError, match=why):
            p.add_request_fields(bad)


@pytest.mark.unit
def test_queue_round_trip_and_reply_aliases():
    entry = p.course_package(3, 2, 313.0, 443.0, 5.0, 1005.0)
    assert list(entry) == list(p.COURSE_KEYS)
    assert entry == {'delivery_time': 5, 'deadline': 1005, 'locationX': 313, 'locationY': 443,
                     'houseNumber': 2, 'id': 3}
    r = json.loads(p.encode(p.reply(p.LIST, [entry])))
    assert r['List'] == r['std_msgs/List'] == r['nav_msgs/Delivery'] == [entry]
    assert p.queue_value(r['List'], {}) == [{'id': 3, 'house_number': 2, 'delivery_time': 5.0,
                                             'deadline': 1005.0, 'location_x': 313.0,
                                             'location_y': 443.0}]
    with pytest.raises(ValueError, match='entry 1'):
        p.queue_value([entry, {'id': 'x'}], {})
    # A non-finite value never makes invalid JSON.
    assert json.loads(p.encode(p.reply(p.FLOAT64, math.nan))) == {
        'Float64': None, 'std_msgs/Float64': None}


@pytest.mark.fuzz
@settings(max_examples=examples(300), deadline=None, derandomize=True)
@given(topic=st.sampled_from(sorted(t for t in T if T[t].writable)),
       name=st.sampled_from(['Float64', 'std_msgs/Float64', 'Dictionary', 'String',
                             'nav_msgs/Delivery', 'Int64', 'Bogus', '']),
       values=st.lists(st.text(max_size=40), min_size=0, max_size=3))
def test_any_posted_text_is_accepted_or_refused_never_crashes(topic, name, values):
    try:
        p.parse_query([(name, v) for v in values], T[topic])
    except p.ProtocolError as exc:
        assert 400 <= exc.status < 500 and exc.reason


# --- the HTTP endpoint against the simulator ---------------------------------------------
@pytest.fixture(scope='module')
def ep():
    with sim_endpoint(rtf=10.0, sim_params={'stop_at_end': False}) as e:
        wait_until(lambda: _get(e.url, '/time')['Float64'] > 0.2)
        yield e


def _req(url: str, path: str, method: str = 'GET', body: bytes | None = None
         ) -> tuple[int, dict, dict]:
    r = urllib.request.Request(url + path, method=method, data=body)
    try:
        with urllib.request.urlopen(r, timeout=5) as resp:
            return resp.status, json.loads(resp.read()), dict(resp.headers)
    except urllib.error.HTTPError as err:
        return err.code, json.loads(err.read()), dict(err.headers)


def _get(url: str, path: str) -> dict:
    status, body, _ = _req(url, path)
    assert status == 200, body
    return body


def _post(url: str, topic: str, name: str, value: str) -> tuple[int, dict]:
    status, body, _ = _req(url, f'{topic}?{urllib.parse.urlencode({name: value})}', 'POST')
    return status, body


@pytest.mark.graph
def test_get_root_is_the_topic_table_in_json(ep):
    status, body, headers = _req(ep.url, '/')
    assert status == 200 and headers['Content-Type'] == 'application/json'
    assert body == p.topic_table()


@pytest.mark.graph
def test_every_alias_of_every_readable_topic(ep):
    for name, topic in T.items():
        body = _get(ep.url, name)
        assert set(body) == set(p.ALIASES[topic.kind]), name
        assert len({json.dumps(v) for v in body.values()}) == 1, name
    assert _get(ep.url, '/AVGanglePosition')['Float64'] == pytest.approx(
        _get(ep.url, '/AGVanglePosition')['std_msgs/Float64'], abs=0.5)
    t0 = _get(ep.url, '/time')['std_msgs/Float64']
    wait_until(lambda: _get(ep.url, '/time')['Float64'] > t0)


@pytest.mark.graph
def test_add_request_json_then_queue_with_course_keys(ep):
    package = {'delivery_time': 1, 'locationX': 575, 'locationY': 265, 'houseNumber': 1,
               'deadline': 500}
    status, body = _post(ep.url, '/addRequest', 'Dictionary', json.dumps(package))
    assert status == 200 and body['Dictionary'] == package
    queue = wait_until(lambda: _get(ep.url, '/request')['nav_msgs/Delivery'])
    entry = queue[-1]
    assert set(entry) == set(p.COURSE_KEYS)
    assert {k: entry[k] for k in package} == package and entry['id'] >= 1
    status, body = _post(ep.url, '/addRequest', 'Dictionary', 'houseNumber')
    assert status == 400 and 'json.dumps' in body['error']


@pytest.mark.graph
def test_velocities_raw_json_and_namespaced_reach_the_simulator(ep):
    world = ep.sim.world
    assert _post(ep.url, '/AGVxVelocity', 'Float64', '1.5') == (
        200, {'Float64': 1.5, 'topic': c.X_VELOCITY})
    assert _post(ep.url, '/1/AGVyVelocity', 'std_msgs/Float64', json.dumps(-2.0))[0] == 200
    assert _post(ep.url, '/AGVangularVelocity', 'Int64', '0')[0] == 200
    wait_until(lambda: world.vx == 1.5 and world.vy == -2.0)
    assert _get(ep.url, '/1/AGVxVelocity')['Float64'] == 1.5
    for topic in (c.X_VELOCITY, c.Y_VELOCITY):
        _post(ep.url, topic, 'Float64', '0')
    wait_until(lambda: world.vx == 0.0 and world.vy == 0.0)


@pytest.mark.graph
def test_algorithm_switch_both_spellings(ep):
    assert _post(ep.url, '/algorithm', 'String', 'EDF') == (200, {'String': 'EDF',
                                                                  'topic': c.ALGORITHM})
    wait_until(lambda: _get(ep.url, '/algorithm') == {'String': 'EDF', 'std_msgs/String': 'EDF'})
    assert ep.sim.world.algorithm == c.EDF
    assert _post(ep.url, '/algorithm', 'std_msgs/String', json.dumps('FIFO'))[0] == 200
    wait_until(lambda: _get(ep.url, '/algorithm')['String'] == c.FCFS)
    status, body = _post(ep.url, '/algorithm', 'String', 'LIFO')
    assert status == 400 and 'unknown algorithm' in body['error']


@pytest.mark.graph
def test_pickup_refused_by_the_simulator_is_still_a_valid_publish(ep):
    status, body = _post(ep.url, '/pickup', 'Dictionary', json.dumps({'id': 999}))
    assert status == 200 and body['Dictionary'] == {'id': 999}
    wait_until(lambda: any(e['kind'] == 'refused' and e['id'] == 999
                      for e in _get(ep.url, '/ui/state')['events']))


@pytest.mark.graph
def test_writing_a_simulator_topic_is_answered_but_ignored(ep):
    status, body = _post(ep.url, '/AGVxPosition', 'Float64', '5')
    assert status == 200 and 'Float64' in body and 'ignored' in body


@pytest.mark.graph
@pytest.mark.parametrize(('method', 'path', 'status'), [
    ('GET', '/nope', 404), ('GET', '/2/time', 404), ('POST', '/nope?Float64=1', 404),
    ('POST', '/AGVxVelocity', 400), ('POST', '/AGVxVelocity?Float64=fast', 400),
    ('POST', '/AGVxVelocity?Bool=1', 400), ('POST', '/AGVxVelocity?Float64=1&Float64=2', 400),
    ('POST', '/pickup?Dictionary=%7Bbad', 400), ('POST', '/pickup?Dictionary=%7B%7D', 400),
    ('POST', '/addRequest?Dictionary=%7B%22houseNumber%22%3A9%7D', 400),
    ('POST', '/delivered?Dictionary=%7B%22id%22%3A-1%7D', 400),
    ('POST', '/AGVxVelocity?Float64=%ff', 400), ('POST', '/', 405), ('PUT', '/time', 405),
    ('DELETE', '/time', 405), ('GET', '/ui/nothing', 404), ('POST', '/ui/nothing', 404),
    ('GET', '/' + 'a' * 9000, 414)])
def test_malformed_requests_get_4xx_with_a_reason(ep, method, path, status):
    got, body, headers = _req(ep.url, path, method)
    assert got == status, body
    assert body['status'] == status and body['error'] and headers['Content-Type'] == \
        'application/json'


def _raw(ep, data: bytes) -> bytes:
    host, port = ep.shim.host, ep.shim.port
    with socket.create_connection((host, port), timeout=5) as s:
        s.sendall(data)
        chunks = []
        while True:
            try:
                chunk = s.recv(65536)
            except (ConnectionResetError, TimeoutError):
                break
            if not chunk:
                break
            chunks.append(chunk)
    return b''.join(chunks)


@pytest.mark.graph
def test_garbage_on_the_wire_never_crashes_the_server(ep):
    for data in (b'GARBAGE\r\n\r\n', b'GET\r\n\r\n', b'\x00\xff\xfe\r\n\r\n',
                 b'GET /time HTTP/1.1\r\n' + b'X: y\r\n' * 200 + b'\r\n',
                 b'POST /AGVxVelocity HTTP/1.1\r\nContent-Length: 999999\r\n\r\n',
                 b'POST /AGVxVelocity HTTP/1.1\r\nContent-Length: nope\r\n\r\n',
                 b'POST /AGVxVelocity HTTP/1.1\r\nTransfer-Encoding: chunked\r\n\r\n0\r\n\r\n',
                 b'BREW /time HTTP/1.1\r\n\r\n', b'GET /time HTTP/9.9\r\n\r\n'):
        reply = _raw(ep, data)
        head, _, body = reply.partition(b'\r\n\r\n')
        if head.startswith(b'HTTP/'):
            assert int(head.split()[1]) >= 400, (data, reply)
            assert b'"error"' in body, (data, reply)
    assert _get(ep.url, '/')                      # still serving
    assert ep.shim.snapshot.ui_state()['http']['errors'] > 0


@pytest.mark.graph
def test_post_body_form_is_accepted_and_keep_alive_works(ep):
    status, body, _ = _req(ep.url, '/AGVxVelocity', 'POST', b'Float64=0.0')
    assert status == 200 and body['Float64'] == 0.0
    conn = http.client.HTTPConnection(ep.shim.host, ep.shim.port, timeout=5)
    try:
        for path in ('/', '/time', '/request', '/ui/state'):
            conn.request('GET', path)
            resp = conn.getresponse()
            assert resp.status == 200 and json.loads(resp.read())
        assert not resp.will_close
    finally:
        conn.close()


@pytest.mark.graph
def test_page_files_and_track_are_served(ep):
    for path, kind in (('/ui/', 'text/html'), ('/ui/app.js', 'text/javascript'),
                       ('/ui/style.css', 'text/css')):
        with urllib.request.urlopen(ep.url + path, timeout=5) as resp:
            assert resp.status == 200 and resp.headers['Content-Type'].startswith(kind)
            assert b'http://' not in resp.read().replace(b'http://www.w3.org', b'')
    track = _get(ep.url, '/ui/track')
    assert len(track['centre']) == len(track['left']) == len(track['right']) > 100
    assert set(track['houses']) == {'1', '2', '3'}


@pytest.mark.graph
def test_reset_button_empties_the_queue_and_brings_the_agv_home(ep):
    world = ep.sim.world
    _post(ep.url, '/AGVyVelocity', 'Float64', '20')
    wait_until(lambda: world.y > world.track.pickup.y + 10)
    status, body, _ = _req(ep.url, '/ui/add', 'POST')
    assert status == 200 and body['ok']
    wait_until(lambda: _get(ep.url, '/request')['List'])
    t0 = world.time
    status, body, _ = _req(ep.url, '/ui/reset', 'POST')
    assert status == 200 and body['ok'], body
    wait_until(lambda: _get(ep.url, '/request')['List'] == [])
    assert (world.x, world.y) == (world.track.pickup.x, world.track.pickup.y)
    assert world.vx == world.vy == world.omega == 0.0 and world.carried is None
    wait_until(lambda: world.time > t0 + 0.5)         # the clock runs on
    assert (world.x, world.y) == (world.track.pickup.x, world.track.pickup.y)


@pytest.mark.unit
@pytest.mark.parametrize('value', ['３.５', '٣', '1_000', 10**400, 'nan', float('inf'), True, None])
def test_float_value_takes_ascii_finite_numbers_only(value):
    with pytest.raises(ValueError):
        p.float_value(value)
    assert p.float_value('2.5') == 2.5 and p.float_value(3) == 3.0
