"""Bad input at every HTTP route of the ros_shim endpoint, against the real simulator over real
DDS and real loopback HTTP: nothing crashes, every request is answered with well-formed JSON
(4xx with a non-empty reason for bad input, 2xx for good, never 5xx), the simulator keeps
stepping, and the queue holds exactly the packages accepted, unaltered. Then the endpoint's
bounds one by one (rate limit, request sizes, slow clients, connections, loopback bind) and
apds_ros2/tools/flood.py (./apds flood)'s core with 1,000 requests.

One endpoint for the whole module (building one per example would take all the time): the
packages accepted by any test are kept in ``LEDGER`` and checked against the queue after each
test and at the end.
"""

from __future__ import annotations

import contextlib
import json
import math
import socket
import time
import urllib.parse
from collections import Counter
from collections.abc import Iterator
from typing import Any

import pytest
import rclpy
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st
from kit.fuzz import examples
from kit.shim_harness import (
    FLOOD_AFTER,
    FLOOD_PACKAGES,
    Spinner,
    flood_check,
    parse_reply,
    scenario_file,
    sim_endpoint,
)
from kit.waits import wait_until
from rclpy.context import Context
from rclpy.parameter import Parameter

from apds_ros2 import constants as c
from apds_ros2.ecs import world as w
from apds_ros2.shim import limits as lim
from apds_ros2.shim import protocol as p
from apds_ros2.shim import server as srv
from apds_ros2.track.geometry import default_track

pytestmark = [pytest.mark.graph, pytest.mark.fuzz]

FUZZ = settings(deadline=None, suppress_health_check=list(HealthCheck), derandomize=True,
                database=None)
TRACK = default_track()
RULES = w.World(TRACK)              # the simulator's add rule, as the oracle
T = p.TOPICS
LIVE_IDS = 10 ** 5                  # package ids below this may be real: never post them valid


# --- the endpoint and the ledger of accepted packages -------------------------------------
class Ledger:
    """What the endpoint accepted (course entries without their id) and what the queue showed."""

    def __init__(self) -> None:
        self.accepted: list[dict[str, Any]] = []
        self.seen: dict[int, dict[str, Any]] = {}

    def add(self, fields: dict[str, Any]) -> None:
        self.accepted.append(p.course_package(0, fields['house_number'], fields['location_x'],
                                              fields['location_y'], fields['delivery_time'],
                                              fields['deadline']))

    def audit(self, ep: Any, timeout: float = 15.0) -> list[dict[str, Any]]:
        """The queue holds exactly the accepted packages, each unaltered since last seen."""
        def key(entry: dict[str, Any]) -> str:
            return json.dumps({k: v for k, v in entry.items() if k != 'id'}, sort_keys=True)

        want = Counter(key(e) for e in self.accepted)
        end = time.monotonic() + timeout
        while True:
            queue = get(ep, '/request')['List']
            if Counter(key(e) for e in queue) == want or time.monotonic() > end:
                break
            time.sleep(0.05)
        assert Counter(key(e) for e in queue) == want, 'queue != accepted packages'
        ids = [e['id'] for e in queue]
        assert len(set(ids)) == len(ids), 'duplicate ids in the queue'
        for e in queue:
            assert self.seen.setdefault(e['id'], e) == e, f'package {e["id"]} altered'
        assert set(self.seen) == set(ids), 'a package seen before is gone'
        return queue


LEDGER = Ledger()
ANSWERED: Counter[tuple[str, int]] = Counter()    # (test, status) -> requests
CURRENT = ['']                                    # the fuzz test running


@pytest.fixture(scope='module')
def ep(tmp_path_factory) -> Iterator[Any]:
    scenario = scenario_file(tmp_path_factory.mktemp('fuzz_http') / 'empty.yaml', [],
                             max_time=1e6, all_delivered=False)
    # read_timeout 2 s: the flood's stalled connections are dropped sooner (the fuzz never
    # waits on it: every request is half-closed after it is sent).
    with sim_endpoint(scenario=scenario, rtf=10.0, sim_params={'stop_at_end': False},
                      shim_params={'read_timeout': 2.0}) as e:
        wait_until(lambda: get(e, '/time')['Float64'] > 0.2)
        yield e


@pytest.fixture
def steady(ep, request) -> Iterator[None]:
    """Around a fuzz test: the clock ran during it, and the queue is as accepted after it."""
    t0 = get(ep, '/time')['Float64']
    CURRENT[0] = request.node.name
    yield
    CURRENT[0] = ''
    wait_until(lambda: get(ep, '/time')['Float64'] > t0)
    LEDGER.audit(ep)


# --- raw HTTP ------------------------------------------------------------------------------
def exchange(host: str, port: int, data: bytes, timeout: float = 20.0,
             source: str | None = None) -> bytes:
    """``data`` on a new connection, half-closed; everything the server sent until it closed."""
    with socket.create_connection((host, port), timeout=timeout,
                                  source_address=(source, 0) if source else None) as s:
        try:
            s.sendall(data)
            s.shutdown(socket.SHUT_WR)
        except OSError:
            pass                                    # answered and closed before all was sent
        chunks = []
        while True:
            try:
                chunk = s.recv(65536)
            except ConnectionResetError:
                break
            if not chunk:
                break
            chunks.append(chunk)
    return b''.join(chunks)


def request(method: str, target: str, headers: tuple[str, ...] = (), body: bytes = b'') -> bytes:
    head = [f'{method} {target} HTTP/1.1', 'Host: 127.0.0.1', 'Connection: close', *headers]
    if body:
        head.append(f'Content-Length: {len(body)}')
    return ('\r\n'.join(head) + '\r\n\r\n').encode('utf-8', 'surrogatepass') + body


def answer(ep: Any, data: bytes, *, may_be_silent: bool = False) -> tuple[int, dict, Any]:
    """Send, and check the reply is well formed: never 5xx; 4xx with {"error": reason,
    "status": code}; JSON unless a page file, HEAD or 204. An accepted /addRequest goes to
    the ledger. (status, headers, decoded body); status 0: no reply (``may_be_silent``)."""
    raw = exchange(ep.shim.host, ep.shim.port, data)
    if not raw and may_be_silent:
        return 0, {}, None
    head = data.startswith(b'HEAD ')
    status, headers, body = parse_reply(raw, to_head=head)
    assert 100 <= status < 500, (data[:200], raw[:300])
    if CURRENT[0]:
        ANSWERED[CURRENT[0], status] += 1
    ctype = headers.get('content-type', '')
    if status == 204 or head:
        assert body == b'', raw[:300]
        return status, headers, None
    if not ctype.startswith('application/json'):
        assert status == 200 and ctype.startswith(('text/html', 'text/javascript', 'text/css'))
        return status, headers, body
    obj = json.loads(body)
    if status >= 400:
        assert isinstance(obj, dict) and isinstance(obj.get('error'), str) and obj['error'], obj
        assert obj['status'] == status, obj
    elif isinstance(obj, dict) and obj.get('topic') == c.ADD_REQUEST:
        name = next(k for k in obj if k not in ('topic', 'id'))
        LEDGER.add(_add_fields(obj[name]))
    return status, headers, obj


def get(ep: Any, path: str) -> Any:
    status, _, obj = answer(ep, request('GET', path))
    assert status == 200, obj
    return obj


def quote(text: str) -> str:
    return urllib.parse.quote(text, safe='', errors='surrogatepass')


def _add_fields(d: dict[str, Any]) -> dict[str, Any]:
    """An accepted /addRequest dictionary as the queue will show it (location filled in)."""
    f = p.add_request_fields(d)
    problem, f['location_x'], f['location_y'] = RULES.request_problem(
        f['house_number'], f['delivery_time'], f['deadline'], f['location_x'], f['location_y'])
    assert problem is None, problem
    return f


# --- strategies ------------------------------------------------------------------------------
ODD = st.one_of(
    st.text(st.characters(exclude_categories=()), max_size=12),      # surrogates included
    st.sampled_from(['\u202e', '\x00', '\ud800', '\udfff', '\ufeff', '\u0663', '\u00b2',
                     '\ufb01fo', '\U0001d7d9', 'e\u0301', '\u200b', '\uffff', 'NaN', 'null']))
NUMBERS = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.integers(min_value=-10 ** 6, max_value=10 ** 6),
    st.integers(min_value=-10 ** 400, max_value=10 ** 400),
    st.sampled_from([10 ** 400, -10 ** 400, 2 ** 32, 2 ** 64, 1e308, -0.0, 5e-324, 1e5 + 1]))


def number_text(draw: Any, x: Any) -> str:
    """A number as a client might write it: JSON, repr, JSON-encoded string, padded."""
    how = draw(st.sampled_from(['json', 'repr', 'string', 'padded']))
    text = json.dumps(x) if how != 'repr' else repr(x)
    return {'string': json.dumps(text), 'padded': f' {text} '}.get(how, text)


@st.composite
def values(draw: Any) -> str:
    kind = draw(st.sampled_from(['number', 'number', 'odd', 'json', 'junk', 'big']))
    if kind == 'number':
        return number_text(draw, draw(NUMBERS))
    if kind == 'odd':
        return draw(ODD)
    if kind == 'json':
        return json.dumps(draw(st.recursive(
            st.none() | st.booleans() | NUMBERS | ODD,
            lambda kids: st.lists(kids, max_size=3) | st.dictionaries(ODD, kids, max_size=3),
            max_leaves=6)))
    if kind == 'big':
        return draw(st.sampled_from(['[' * 3000 + ']' * 3000, '1' * 5000, 'x' * 9000]))
    return draw(st.text(max_size=20))


def send_value(draw: Any, method: str, path: str, name: str, value: str) -> bytes:
    """In the query, or (as course programs sometimes do) as a form body."""
    pair = f'{quote(name)}={quote(value)}'
    if draw(st.booleans()):
        return request(method, f'{path}?{pair}')
    return request(method, path, ('Content-Type: application/x-www-form-urlencoded',),
                   pair.encode())


def number_or_none(v: Any) -> float | None:
    """The oracle's reading of a number: finite int/float (a JSON number inside a string too)."""
    if isinstance(v, str):
        try:
            v = json.loads(v)
        except (ValueError, RecursionError):
            return None
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        return None
    try:
        x = float(v)
    except OverflowError:
        return None
    return x if math.isfinite(x) else None


def has_surrogate(text: str) -> bool:
    return any('\ud800' <= ch <= '\udfff' for ch in text)


# --- 1. anything on the wire ---------------------------------------------------------------
KNOWN_TARGETS = ['/', '/time', '/request', '/1/AGVxPosition', '/AVGanglePosition', '/algorithm',
                 '/ui/', '/ui', '/ui/state', '/ui/track', '/ui/app.js', '/ui/style.css',
                 '/favicon.ico', '/AGVxVelocity?Float64=0', '/pickup?Dictionary=%7B%7D',
                 '/addRequest?Dictionary=houseNumber', '/time?Float64=1', '/ui/nothing',
                 '*', 'http://127.0.0.1/time', '//[', '/%ff%fe', '/a b', '']
TOKEN = st.text(st.characters(min_codepoint=33, max_codepoint=126), min_size=1, max_size=12)
LINE_TEXT = st.text(st.characters(exclude_characters='\r\n', exclude_categories=()),
                    max_size=40)


@st.composite
def raw_requests(draw: Any) -> tuple[bytes, bool]:
    method = draw(st.sampled_from(['GET', 'POST', 'HEAD', 'PUT', 'DELETE', 'PATCH', 'OPTIONS',
                                   'BREW', 'get', 'CONNECT', 'TRACE']) | TOKEN)
    target = draw(st.sampled_from(KNOWN_TARGETS) | TOKEN.map(lambda t: '/' + t)
                  | ODD.map(lambda t: '/' + quote(t)) | st.just('/' + 'a' * 8300))
    version = draw(st.sampled_from(['HTTP/1.1', 'HTTP/1.1', 'HTTP/1.0', 'HTTP/0.9', 'HTTP/2.0',
                                    'http/1.1', 'HTTP/1.1 x', '']))
    names = st.sampled_from(['Content-Type', 'Expect', 'Connection', 'X-A', 'Host', 'Accept',
                             'Transfer-Encoding', 'Content-Length', '']) | TOKEN
    headers = draw(st.lists(st.tuples(names, LINE_TEXT), max_size=6))
    if draw(st.integers(0, 20)) == 0:
        headers += [(f'X-{i}', 'y') for i in range(MAX_HEADERS_SENT)]
    body = draw(st.binary(max_size=200))
    length = draw(st.sampled_from(['exact', 'exact', 'none', 'more', 'less', 'junk']))
    declared = {'exact': str(len(body)), 'more': str(len(body) + draw(st.integers(1, 10 ** 6))),
                'less': str(max(0, len(body) - 1)),
                'junk': draw(st.sampled_from(['abc', '-1', '+5', '1_0', '', '0x10', '\u0663']))
                }.get(length)
    lines = [f'{method} {target} {version}'.rstrip()]
    lines += [f'{n}: {v}' for n, v in headers if n.lower() not in ('content-length',)]
    if declared is not None:
        lines.append(f'Content-Length: {declared}')
    data = ('\r\n'.join(lines) + '\r\n\r\n').encode('utf-8', 'surrogatepass') + body
    # A request that promises more than it sends, and is read that far, is never complete:
    # the server closes it without a reply (nothing of it is applied).
    return data, length == 'more'


MAX_HEADERS_SENT = lim.MAX_HEADERS + 5


@settings(FUZZ, max_examples=examples(2000))
@given(case=raw_requests())
def test_anything_on_the_wire_is_answered_well_formed(ep, steady, case):
    data, may_be_silent = case
    if b'/ui/reset' in data or b'/ui/add' in data:
        return                                  # the buttons empty or fill the queue
    answer(ep, data, may_be_silent=may_be_silent)


# --- 2. GET any path -------------------------------------------------------------------------
SEGMENTS = st.sampled_from([t.lstrip('/') for t in T] + ['1', '2', 'ui', 'state', '..', '',
                                                       'time%20', 'Time', '%2e%2e'])


@settings(FUZZ, max_examples=examples(1500))
@given(segments=st.lists(SEGMENTS | ODD.map(quote), min_size=1, max_size=4),
       query=st.none() | ODD.map(quote) | TOKEN,
       method=st.sampled_from(['GET', 'GET', 'HEAD']))
def test_get_any_path(ep, steady, segments, query, method):
    path = '/' + '/'.join(segments)
    target = path if query is None else f'{path}?{query}'
    status, _, obj = answer(ep, request(method, target))
    name = urllib.parse.unquote(path).rstrip('/') or '/'
    if name.startswith('/1/') and T.get(name[2:]) is not None and T[name[2:]].vehicle:
        name = name[2:]
    if name in T and method == 'GET':
        assert status == 200 and set(obj) == set(p.ALIASES[T[name].kind]), (target, obj)
    elif status == 200 and method == 'GET':
        assert name in ('/', '/ui/state', '/ui/track') or name.startswith('/ui'), target


# --- 3. numbers and strings posted ----------------------------------------------------------
FLOAT_TOPICS = [t for t in T if T[t].kind == p.FLOAT64]
POST_PATHS = FLOAT_TOPICS + [f'/1{t}' for t in FLOAT_TOPICS if T[t].vehicle] + [c.ALGORITHM]
NAMES = st.sampled_from(sorted(p.NUMBER_NAMES | {'String', 'std_msgs/String', 'Dictionary',
                                                 'nav_msgs/Delivery', 'Bool', '', 'float64'}))


@settings(FUZZ, max_examples=examples(2000))
@given(data=st.data(), path=st.sampled_from(POST_PATHS), name=NAMES | ODD,
       value=values() | st.sampled_from(['EDF', 'FCFS', 'FIFO', ' edf ', '"EDF"', 'LIFO',
                                         '\ufb01fo', '0', '1.5', '-1e5', '100001']))
def test_numbers_and_strings_posted(ep, steady, data, path, name, value):
    topic = p.resolve_topic(path)
    status, _, obj = answer(ep, send_value(data.draw, 'POST', path, name, value))
    if has_surrogate(name + value):
        assert status in (400, 413, 414), obj       # not UTF-8 (or too long): refused
        return
    if topic.kind == p.FLOAT64:
        x = number_or_none(value)
        if x is None and isinstance(value, str):
            with contextlib.suppress(ValueError, RecursionError):
                x = number_or_none(json.loads(value))
        limit = srv.VELOCITY_LIMITS.get(topic.name, math.inf)
        ok = name in p.accepted_names(topic) and x is not None and abs(x) <= limit
        assert (status == 200) == ok, (path, name, value, obj)
        if ok and topic.writable:
            assert obj[name] == x and obj['topic'] == topic.name
        elif ok:
            assert 'ignored' in obj
    else:
        text = value
        try:
            decoded = json.loads(value)
            text = decoded if isinstance(decoded, str) else value
        except (ValueError, RecursionError):
            pass
        # apds_ros2.algorithm's one rule: <= 16 characters, ASCII, blanks ' \t\r\n' around
        core = text.strip(' \t\r\n')
        names = {'FCFS': c.FCFS, 'FIFO': c.FCFS, 'EDF': c.EDF}
        ok = name in p.ALIASES[p.STRING] and len(text) <= 16 and core.isascii() and \
            core.upper() in names
        assert (status == 200) == ok, (name, value, obj)
        if ok:
            assert obj[name] == names[core.upper()]


def test_velocities_back_to_zero(ep):
    for topic in (c.X_VELOCITY, c.Y_VELOCITY, c.ANGULAR_VELOCITY):
        assert answer(ep, request('POST', f'{topic}?Float64=0'))[0] == 200
    wait_until(lambda: ep.sim.world.vx == ep.sim.world.vy == ep.sim.world.omega == 0.0)


# --- 4. /addRequest ----------------------------------------------------------------------------
HOUSES = st.one_of(st.sampled_from([1, 2, 3]), st.sampled_from([1, 2, 3]),
                   st.integers(-3, 6), st.sampled_from([2 ** 32, 2 ** 40, -2 ** 40, 1.0, 2.5]),
                   st.sampled_from(['2', '"3"', 'x', '\u0663']), st.none(), st.booleans())
TIMES = st.one_of(st.integers(0, 3600), st.floats(0, 1e7), st.integers(-100, 2 * 10 ** 7),
                  st.sampled_from([math.nan, math.inf, -math.inf, 1e308, 10 ** 400, -0.0,
                                   3600.0001, 1e7, 1e7 + 1]),
                  st.sampled_from(['5', '1e3', 'soon', '']), st.none(), st.booleans(),
                  st.lists(st.integers(), max_size=3))


@st.composite
def add_requests(draw: Any) -> tuple[str, dict[str, Any] | None]:
    """(posted text, the dictionary it decodes to; None if it is not a fair one)."""
    d: dict[str, Any] = {}
    fair = draw(st.integers(0, 2)) == 0      # a fair request, with one field bad (or none)
    bad = draw(st.sampled_from(['houseNumber', 'delivery_time', 'deadline', 'none', 'none']))
    for key, strat, good in (('houseNumber', HOUSES, st.sampled_from([1, 2, 3])),
                             ('delivery_time', TIMES, st.integers(0, 3600) | st.floats(0, 3600)),
                             ('deadline', TIMES, st.integers(0, 10 ** 7) | st.floats(0, 1e7))):
        if fair and key != bad:
            d[key] = draw(good)
        elif draw(st.integers(0, 12)):
            d[key] = draw(strat)
    house = d.get('houseNumber')
    where = draw(st.sampled_from(['none', 'zero', 'near', 'near'] if fair and bad != 'none' else
                                 ['none', 'zero', 'near', 'near', 'off', 'far', 'odd']))
    if where != 'none':
        place = TRACK.houses.get(house) if isinstance(house, int) and \
            not isinstance(house, bool) else None
        x0, y0 = (place.x, place.y) if place else (300.0, 300.0)
        r = {'zero': 0.0, 'near': 4.0, 'off': 40.0, 'far': 1e4, 'odd': 0.0}[where]
        d['locationX'] = 0.0 if where == 'zero' else x0 + draw(st.floats(-r, r))
        d['locationY'] = 0.0 if where == 'zero' else y0 + draw(st.floats(-r, r))
        if where == 'odd':
            d[draw(st.sampled_from(['locationX', 'locationY']))] = draw(TIMES)
    if draw(st.booleans()):
        d['id'] = draw(st.integers(-10 ** 30, 10 ** 30) | ODD)       # ignored: assigned
    if draw(st.integers(0, 4)) == 0:
        d[draw(ODD)] = draw(ODD | NUMBERS)                             # unknown keys
    text = json.dumps(d)
    trick = draw(st.sampled_from(['none'] * 6 + ['duplicate', 'truncated', 'keys', 'list',
                                                 'huge']))
    if trick == 'duplicate' and d:
        return text[:-1] + (', ' if len(text) > 2 else '') + \
            f'{json.dumps(next(iter(d)))}: 1}}', None
    if trick == 'truncated':
        return text[:draw(st.integers(0, max(0, len(text) - 1)))], None
    if trick == 'keys':
        return draw(st.sampled_from(['houseNumber', 'deadline', 'id'])), None
    if trick == 'list':
        return json.dumps([d]), None
    if trick == 'huge':                 # an oversized list in a key that is ignored
        big = {**d, 'pad': [0] * draw(st.integers(2000, 20000))}
        return json.dumps(big), big
    return text, d


def expected_add(d: dict[str, Any] | None) -> dict[str, Any] | None:
    """The oracle: the fields, if the simulator's add rule takes this dictionary."""
    if d is None:
        return None
    nums = {k: number_or_none(d.get(k)) for k in ('houseNumber', 'delivery_time', 'deadline')}
    if None in nums.values():
        return None
    house = nums['houseNumber']
    if not house.is_integer() or not 0 <= house <= p.MAX_ID:
        return None
    loc = []
    for k in ('locationX', 'locationY'):
        if d.get(k) is None:
            loc.append(0.0)
        elif (x := number_or_none(d[k])) is None:
            return None
        else:
            loc.append(x)
    problem, lx, ly = RULES.request_problem(int(house), nums['delivery_time'], nums['deadline'],
                                            *loc)
    return None if problem is not None else {
        'house_number': int(house), 'delivery_time': nums['delivery_time'],
        'deadline': nums['deadline'], 'location_x': lx, 'location_y': ly}


@settings(FUZZ, max_examples=examples(2500))
@given(case=add_requests(), name=st.sampled_from(['Dictionary', 'std_msgs/Dictionary',
                                                  'nav_msgs/Delivery', 'String']),
       data=st.data())
def test_add_request_refused_with_the_reason_or_queued_unaltered(ep, steady, case, name,
                                                                  data):
    text, d = case
    wire = send_value(data.draw, 'POST', c.ADD_REQUEST, name, text)
    before = len(LEDGER.accepted)
    status, _, obj = answer(ep, wire)
    head, _, body = wire.partition(b'\r\n\r\n')
    if len(head.split(b' ')[1]) > lim.MAX_TARGET:
        assert status == 414, obj
        return
    if len(body) > lim.MAX_BODY:
        assert status == 413, obj
        return
    want = expected_add(d)
    assert (status == 200) == (want is not None), (text[:300], obj)
    if want is not None:
        assert obj[name] == json.loads(p.encode(d)) and LEDGER.accepted[before:] == [
            p.course_package(
            0, want['house_number'], want['location_x'], want['location_y'],
            want['delivery_time'], want['deadline'])]
    else:
        assert 400 <= status < 500 and obj['error']


# --- 5. /pickup and /delivered ---------------------------------------------------------------
def _not_live(i: int) -> int:
    return i + 10 ** 6 if 0 <= i < LIVE_IDS else i


IDS = st.one_of(st.integers(-10, 2 ** 33).map(_not_live),
                st.integers(-10 ** 40, 10 ** 40).map(_not_live),
                st.floats(allow_nan=True, allow_infinity=True).filter(
                    lambda f: not (math.isfinite(f) and 0 <= f < LIVE_IDS)),
                st.integers(LIVE_IDS, 2 ** 32).map(str), ODD, st.none(), st.booleans())


@st.composite
def reports(draw: Any) -> str:
    kind = draw(st.sampled_from(['dict', 'dict', 'bare', 'odd', 'dup']))
    if kind == 'bare':
        return number_text(draw, draw(IDS.filter(lambda v: isinstance(v, (int, float)))))
    if kind == 'odd':
        return draw(values())
    d: dict[str, Any] = {}
    if draw(st.integers(0, 8)):
        d['id'] = draw(IDS)
    if draw(st.booleans()):
        d['time'] = draw(TIMES)
    if draw(st.booleans()):
        d.update({'houseNumber': 2, 'deadline': 500, 'delivery_time': 1})   # a queue entry
    text = json.dumps(d)
    if kind == 'dup':
        text = text[:-1] + (', ' if d else '') + f'"id": {LIVE_IDS + 7}}}'
    return text


@settings(FUZZ, max_examples=examples(1500))
@given(path=st.sampled_from([c.PICKUP, c.DELIVERED, '/1/pickup', '/1/delivered']),
       name=st.sampled_from(sorted(p.accepted_names(T[c.PICKUP]))) | ODD, text=reports(),
       data=st.data())
def test_pickup_and_delivered_ids_and_times(ep, steady, path, name, text, data):
    assume(not _maybe_live(name, text))
    status, _, obj = answer(ep, send_value(data.draw, 'POST', path, name, text))
    if status != 200:
        return
    report = obj[name]
    assert isinstance(report, dict) and 'id' in report, obj
    pairs = json.loads(text, object_pairs_hook=lambda kv: kv) if text.strip()[:1] == '{' \
        else None
    pid = p.package_id(report['id'])
    assert pid >= LIVE_IDS, (text, obj)          # never a real package's
    if isinstance(pairs, list):
        keys = [k for k, _ in pairs]
        assert len(keys) == len(set(keys)), text   # a key twice is refused
        t = dict(pairs).get('time')
        assert t is None or 0 <= number_or_none(t) <= p.MAX_REPORT_TIME_S, text


def _maybe_live(name: str, text: str) -> bool:
    """Would this report name a package that may be in the queue? (Not sent: a pickup that
    the simulator accepts changes the queue, rightly.)"""
    try:
        value = p.decode_value(T[c.PICKUP], name, text)
        return p.report_id(value, c.PICKUP) < LIVE_IDS
    except p.ProtocolError:
        return False


# --- 6. the page's routes -------------------------------------------------------------------
@settings(FUZZ, max_examples=examples(400))
@given(method=st.sampled_from(['GET', 'POST', 'HEAD', 'PUT']),
       rest=st.sampled_from(['', 'state', 'track', 'app.js', 'style.css', 'edf', 'fifo',
                             'index.html', '..%2F..%2Fetc%2Fpasswd', 'state/']) | ODD.map(quote))
def test_page_routes(ep, steady, method, rest):
    status, _, obj = answer(ep, request(method, f'/ui/{rest}'))
    if method == 'POST' and rest in ('edf', 'fifo'):
        assert status == 200 and obj['ok'], obj
    if method == 'PUT':
        assert status == 405


def test_flood_core_with_1000_requests(ep):
    figures = flood_check(ep.shim.host, ep.shim.port, requests=1000, threads=4, seed=7,
                          stalled=2)
    assert figures['ok'], json.dumps(figures, indent=1)
    assert figures['refused_4xx'] == 1000 and figures['errors'] == 0
    for package in (*FLOOD_PACKAGES, FLOOD_AFTER):
        LEDGER.add(_add_fields(package))
    LEDGER.audit(ep)


def test_zz_nothing_lost_nothing_altered_and_the_clock_runs(ep):
    """After every fuzz test above: the packages accepted are all queued, as accepted."""
    assert len(LEDGER.accepted) > 100, 'the fuzz accepted too few packages to tell'
    queue = LEDGER.audit(ep)
    assert len(queue) == len(LEDGER.accepted)
    t0 = get(ep, '/time')['Float64']
    wait_until(lambda: get(ep, '/time')['Float64'] > t0 + 0.5)
    stats = ep.shim.stats()
    assert stats['requests'] > examples(5000) and stats['errors'] > 0
    seen = {status for _, status in ANSWERED}
    assert {200, 400, 404, 405, 411, 413, 414, 431} <= seen, seen    # every refusal reached
    print(f'\naccepted packages {len(LEDGER.accepted)}, endpoint {stats}')
    for test in sorted({t for t, _ in ANSWERED}):
        print(test, dict(sorted((s, n) for (t, s), n in ANSWERED.items() if t == test)))


# --- the bounds, one by one -------------------------------------------------------------------
@pytest.fixture
def lone_shim() -> Iterator[Any]:
    """A ShimServerNode of its own (no simulator), with the parameters a test asks for."""
    made: list[tuple[Context, Spinner]] = []

    def make(**params: Any) -> srv.ShimServerNode:
        ctx = Context()
        rclpy.init(context=ctx)
        node = srv.ShimServerNode(context=ctx, port=0, parameter_overrides=[
            Parameter(k, value=v) for k, v in params.items()])
        made.append((ctx, Spinner(ctx, [node]).start()))
        return node

    yield make
    for ctx, spinner in made:
        spinner.stop()
        rclpy.shutdown(context=ctx)


def lone_answer(node: Any, data: bytes, source: str | None = None) -> tuple[int, dict, Any]:
    status, headers, body = parse_reply(exchange(node.host, node.port, data, source=source))
    obj = json.loads(body)
    if status >= 400:
        assert obj['error'] and obj['status'] == status
    return status, headers, obj


def test_binds_loopback_by_default(lone_shim):
    node = lone_shim()
    assert node.host == c.SHIM_HOST == '127.0.0.1'
    assert node.get_parameter('host').value == '127.0.0.1'
    assert node._http.server_address[0] == '127.0.0.1'
    for name in ('rate_limit', 'rate_burst', 'read_timeout', 'max_connections'):
        d = node.describe_parameter(name)
        assert d.description and d.type, name
    assert node.get_parameter('rate_limit').value == lim.RATE_LIMIT
    outside = _non_loopback_address()
    if outside is not None:                      # this machine's other address: not served
        with pytest.raises(OSError), socket.create_connection((outside, node.port), timeout=2):
            pass


def _non_loopback_address() -> str | None:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        try:
            s.connect(('192.0.2.1', 9))         # TEST-NET: no packet is sent
            addr = s.getsockname()[0]
        except OSError:
            return None
    return None if addr.startswith('127.') or addr == '0.0.0.0' else addr


def test_rate_limit_429_with_retry_after_then_recovers(lone_shim):
    node = lone_shim(rate_limit=20.0, rate_burst=5.0)
    got = [lone_answer(node, request('GET', '/time')) for _ in range(12)]
    statuses = [s for s, _, _ in got]
    assert statuses[:5] == [200] * 5 and 429 in statuses, statuses
    _, headers, obj = next(g for g in got if g[0] == 429)
    assert int(headers['retry-after']) >= 1 and 'too many requests' in obj['error']
    assert 0 < obj['retry_after'] <= 1 / 20 + 0.01
    # per address: another loopback address is not held back by the first one's flood
    assert lone_answer(node, request('GET', '/time'), source='127.0.0.2')[0] == 200
    time.sleep(0.3)                               # 6 tokens back
    assert [lone_answer(node, request('GET', '/time'))[0] for _ in range(3)] == [200] * 3
    assert node.stats()['rate_limited'] >= 1


def test_default_rate_never_limits_the_course_load(lone_shim):
    """8 course subscribers at 10 ms for a second, as bench_shim_load's course phase: the
    default limit is far above it (and above the endpoint's capacity here)."""
    node = lone_shim()
    statuses = Counter()
    t0 = time.monotonic()
    for k in range(800):
        time.sleep(max(0.0, t0 + k / 800 - time.monotonic()))
        statuses[lone_answer(node, request('GET', '/time'))[0]] += 1
    assert statuses == {200: 800} and node.stats()['rate_limited'] == 0


def test_oversized_target_body_headers_get_414_413_431(lone_shim):
    node = lone_shim()
    cases = [
        (request('GET', '/time?' + 'a' * lim.MAX_TARGET), 414),
        (b'GET /' + b'a' * 70000 + b' HTTP/1.1\r\n\r\n', 414),
        (request('POST', '/AGVxVelocity', body=b'Float64=' + b'0' * lim.MAX_BODY), 413),
        (request('POST', '/AGVxVelocity', (f'Content-Length: {10 ** 12}',)), 413),
        (request('GET', '/time', tuple(f'X-{i}: y' for i in range(lim.MAX_HEADERS + 1))), 431),
        (request('GET', '/time', ('X-Long: ' + 'y' * lim.MAX_HEADER_LINE,)), 431),
        (request('GET', '/time', tuple(f'X-{i}: ' + 'y' * 4000 for i in range(10))), 431),
        (request('POST', '/AGVxVelocity', ('Transfer-Encoding: chunked',)) + b'0\r\n\r\n', 411),
        (request('POST', '/AGVxVelocity', ('Content-Length: 1_0',)), 400),
        (request('POST', '/AGVxVelocity', ('Content-Length: 3', 'Content-Length: 4')), 400),
        (request('BREW', '/time'), 405), (b'GET /time HTTP/9.9\r\n\r\n', 400),
    ]
    for data, status in cases:
        got, _, obj = lone_answer(node, data)
        assert got == status, (data[:80], obj)
    # under the bounds, the same requests pass
    assert lone_answer(node, request('GET', '/time?' + 'a' * 100))[0] == 200
    assert lone_answer(node, request('POST', '/AGVxVelocity',
                                     body=b'Float64=0.' + b'0' * 60000))[0] == 200


def test_a_stalled_or_trickling_client_is_dropped_after_the_timeout(lone_shim):
    node = lone_shim(read_timeout=0.5)
    host, port = node.host, node.port

    def held(first: bytes, trickle: bytes = b'') -> tuple[float, bytes]:
        with socket.create_connection((host, port), timeout=10) as s:
            s.sendall(first)
            t0, reply = time.monotonic(), b''
            s.settimeout(0.1)
            while time.monotonic() - t0 < 5:
                if trickle:
                    with contextlib.suppress(OSError):
                        s.sendall(trickle)
                try:
                    chunk = s.recv(65536)
                except TimeoutError:
                    continue
                except OSError:
                    break
                if not chunk:
                    break
                reply += chunk
            return time.monotonic() - t0, reply

    # half the headers, then silence; a body that never comes (the POST is not applied);
    # a byte every 0.1 s, each within the socket timeout, never the end of the headers
    for first, trickle in ((b'GET /time HTTP/1.1\r\nHost: x\r\n', b''),
                           (b'POST /AGVxVelocity?Float64=7 HTTP/1.1\r\nContent-Length: 9\r\n'
                            b'\r\nFloa', b''),
                           (b'GET /time HTTP/1.1\r\n', b'X')):
        waited, reply = held(first, trickle)
        assert 0.4 < waited < 0.5 + 1.0, (first, waited)
        status, _, body = parse_reply(reply)
        assert status == 408 and json.loads(body)['error'], reply
    # an idle keep-alive connection is closed without a word
    waited, reply = held(b'')
    assert 0.4 < waited < 1.5 and reply == b''
    assert node.snapshot.get(c.X_VELOCITY) == 0.0 and node.writes == 0
    assert lone_answer(node, request('GET', '/time'))[0] == 200    # others were served


def test_connections_beyond_the_bound_get_503_and_then_recover(lone_shim):
    node = lone_shim(max_connections=3)
    idle = [socket.create_connection((node.host, node.port), timeout=5) for _ in range(3)]
    try:
        time.sleep(0.2)
        status, _, obj = lone_answer(node, request('GET', '/time'))
        assert status == 503 and 'too many open connections' in obj['error']
    finally:
        for s in idle:
            s.close()
    wait_until(lambda: lone_answer(node, request('GET', '/time'))[0] == 200, 5.0)
