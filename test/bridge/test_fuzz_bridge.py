"""Bad input at the bridge: every value it receives from a ros_shim simulator, fuzzed.

Three levels. The pure checks (``apds_ros2.bridge.values``), thousands of cases per entry:
the reply of each topic it polls (/time, the pose and e(t), /algorithm, /request), the GET /
table, the clock across restarts and the ids across worlds. The worker's read cycle
(``ShimLink._cycle``) with its HTTP calls answered from memory, thousands of steps. Then a
real bridge node polling a real HTTP server on loopback that answers the fuzzed bodies, a few
hundred steps, with a ROS listener judging what reaches the APDS.

The properties: nothing escapes (the worker never restarts, the link never drops for a bad
value), a bad value is refused with a reason (the log, ``stats()['unparsed']``, and
/apds/events), nothing wrong is published (the last good value stands), and a good value
passes exactly.
"""

from __future__ import annotations

import functools
import itertools
import json
import math
import urllib.parse
from collections.abc import Iterator
from typing import Any

import pytest
import rclpy
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from kit import nodes as kit_nodes
from kit.course_server import CourseServer
from kit.fuzz import examples
from kit.ros import Spinner
from kit.waits import wait_until
from rclpy.context import Context
from rclpy.parameter import Parameter
from std_msgs.msg import Float64, String

from apds_interfaces.msg import PackageQueue, SimEvent
from apds_ros2 import constants as c
from apds_ros2.bridge import values as v
from apds_ros2.bridge.link import CONNECTED, Frame, ShimLink
from apds_ros2.bridge.node import RosShimBridgeNode
from apds_ros2.bridge.transport import LinkError
from apds_ros2.shim import protocol as p
from apds_ros2.track.geometry import default_track

pytestmark = pytest.mark.fuzz

FAST = settings(deadline=None, suppress_health_check=list(HealthCheck), derandomize=True)
TRACK = default_track()
HOUSES = {n: (h.x, h.y) for n, h in TRACK.houses.items()}
FLOAT_TOPICS = (c.TIME, c.X_POSITION, c.Y_POSITION, c.ANGLE_POSITION, c.DISPLACEMENT)
ALIAS_KEYS = {p.FLOAT64: p.ALIASES[p.FLOAT64], p.STRING: p.ALIASES[p.STRING],
              p.LIST: p.ALIASES[p.LIST]}

# --- bodies -------------------------------------------------------------------------------
ODD_TEXT = ['３.５', '٣', '1_000', '0x10', ' 1e400', 'NaN', 'Infinity', '-0', '1e-400',
            'ＥＤＦ', 'ﬁfo', 'EDF\u200b', 'FCFS\x00', 'é' * 5000, '\ud7ff', '🚚', 'FCFS ', ' fifo',
            '', ' ', 'null', 'true', '[]', '{}', '"3"', '9' * 400]
EXTREMES = [0, -1, -0.0, 1e300, -1e300, math.inf, -math.inf, math.nan, 10 ** 30, 10 ** 400,
            5e-324, 2 ** 32, 2 ** 63, 2 ** 64, True, False, None, '', '12', 'two', [], {},
            [1.5], {'Float64': 1}]
leaf = (st.floats() | st.integers(-10 ** 20, 10 ** 20) | st.sampled_from(EXTREMES)
        | st.text(max_size=12) | st.sampled_from(ODD_TEXT))
json_value = st.recursive(leaf, lambda kids: st.lists(kids, max_size=4)
                          | st.dictionaries(st.text(max_size=6), kids, max_size=4),
                          max_leaves=12)


def dumps(obj: Any) -> bytes:
    """JSON as a careless simulator may write it: NaN and Infinity literals allowed, and
    integers too large for a float written out."""
    return json.dumps(obj, allow_nan=True).encode('utf-8', 'surrogatepass')


RAW_BODIES = [b'', b'not json', b'{', b'[1, 2]', b'null', b'"Float64"', b'{"Float64": }',
              b'[' * 100_000 + b']' * 100_000, b'{"a":' * 50_000 + b'1' + b'}' * 50_000,
              b'\xff\xfe\x00', b'\x00' * 10, '{"Float64": 1}'.encode('utf-16'),
              b'{"Float64": 1e999999}', b'{"Float64": ' + b'9' * 5000 + b'}',
              b'{"Float64": ' + b'9' * 400 + b'}', b'{"List": [' + b'{},' * 20_000 + b'{}]}']


def raw_body(i: int) -> bytes:
    return RAW_BODIES[i]


def any_body(kind: str, framed: bool = False) -> st.SearchStrategy[tuple[int, bytes]]:
    """(status, body) a simulator might answer for a topic of ``kind``: anything. ``framed``:
    no 204, whose body (a 204 has none) would break the HTTP framing on a real connection: a
    transport failure, which the reconnect tests cover, not a bad value."""
    keyed = st.dictionaries(st.sampled_from([*ALIAS_KEYS.get(kind, ()), 'Float64', 'List',
                                             'String', 'Int32', 'bogus', ''])
                            | st.text(max_size=6), json_value, max_size=4).map(dumps)
    raw = st.integers(0, len(RAW_BODIES) - 1).map(raw_body)     # a short repr
    body = keyed | json_value.map(dumps) | raw | st.binary(max_size=60)
    status = st.sampled_from([200] * 8 + [201, 301, 400, 404, 409, 500, 503, 999]
                             + ([] if framed else [204]))
    return st.tuples(status, body)


def reply(kind: str, value: Any, names: tuple[str, ...] | None = None) -> bytes:
    return dumps({n: value for n in (names or ALIAS_KEYS[kind])})


names_of = {kind: st.lists(st.sampled_from(ALIAS_KEYS[kind]), min_size=1, max_size=3,
                           unique=True).map(tuple) for kind in ALIAS_KEYS}


def number_encodings(x: float) -> st.SearchStrategy[Any]:
    """The same number as a simulator may write it: float, int when integral, a string."""
    options = [x, repr(x)]
    if float(x).is_integer() and abs(x) < 2 ** 53:
        options += [int(x), str(int(x))]
    return st.sampled_from(options)


# --- /time and the pose -------------------------------------------------------------------
PARSE = {c.TIME: v.parse_time, **{t: (lambda val, t=t: v.parse_pose(t, val))
                                  for t in FLOAT_TOPICS[1:]}}
BOUND = {c.TIME: (0.0, v.MAX_TIME_S), c.X_POSITION: (-v.POSE_LIMIT_FT, v.POSE_LIMIT_FT),
         c.Y_POSITION: (-v.POSE_LIMIT_FT, v.POSE_LIMIT_FT),
         c.ANGLE_POSITION: (-v.ANGLE_LIMIT_RAD, v.ANGLE_LIMIT_RAD),
         c.DISPLACEMENT: (-v.POSE_LIMIT_FT, v.POSE_LIMIT_FT)}


def good_float(topic: str) -> st.SearchStrategy[float]:
    low, high = BOUND[topic]
    return st.floats(low, high) | st.sampled_from([low, high, 0.0, 0.1])


def judged(topic: str, kind: str, status: int, body: bytes, parse,
           preferred: str | None = None) -> tuple[str, Any]:
    """('ok', value) | ('none', None) | ('refused', reason): nothing else may come out."""
    try:
        raw = v.decode_reply(status, body, kind, preferred)
        if raw is None:
            return 'none', None
        return 'ok', parse(raw)
    except v.RefusedError as exc:
        reason = str(exc)
        assert reason.strip(), 'a refusal without a reason'
        return 'refused', reason


# Each example below is one case for every Float64 topic (one reply judged as each).
@settings(FAST, max_examples=examples(2000))
@given(reply_=any_body(p.FLOAT64))
def test_a_float_reply_is_refused_with_a_reason_or_passes_within_bounds(reply_):
    for topic in FLOAT_TOPICS:
        verdict, value = judged(topic, p.FLOAT64, *reply_, PARSE[topic])
        if verdict == 'ok':
            low, high = BOUND[topic]
            assert type(value) is float and math.isfinite(value) and low <= value <= high


@settings(FAST, max_examples=examples(1000))
@given(data=st.data())
def test_a_good_float_reply_passes_exactly(data):
    for topic in FLOAT_TOPICS:
        x = data.draw(good_float(topic))
        body = reply(p.FLOAT64, data.draw(number_encodings(x)), data.draw(names_of[p.FLOAT64]))
        assert judged(topic, p.FLOAT64, 200, body, PARSE[topic]) == ('ok', x)


@settings(FAST, max_examples=examples(1000))
@given(bad=st.sampled_from([math.nan, math.inf, -math.inf, 10 ** 400, True, False, 'abc',
                            '３.５', '٣', '1_000', '0x10', 'NaN', '1e400', [1.0], {'x': 1}])
       | st.floats(allow_nan=False, allow_infinity=False).filter(lambda x: abs(x) > 1e7)
       | st.floats(-1e6, -1e-9), names=names_of[p.FLOAT64])
def test_a_bad_float_is_refused_naming_the_topic(bad, names):
    for topic in FLOAT_TOPICS:
        x = bad
        if topic != c.TIME and isinstance(x, float) and -1e5 <= x < 0:
            x = -x * 1e12 - 1e6        # a negative pose is fine: make it absurd instead
        if topic == c.ANGLE_POSITION and isinstance(x, float) and abs(x) <= v.ANGLE_LIMIT_RAD:
            x = math.copysign(2 * v.ANGLE_LIMIT_RAD, x)
        verdict, reason = judged(topic, p.FLOAT64, 200, reply(p.FLOAT64, x, names),
                                 PARSE[topic])
        assert verdict == 'refused', (topic, x, reason)
        assert topic in reason or 'number' in reason or 'JSON' in reason, reason


# --- /algorithm -----------------------------------------------------------------------------
@settings(FAST, max_examples=examples(2000))
@given(data=st.data())
def test_an_algorithm_reply_is_exactly_fcfs_fifo_or_edf(data):
    if data.draw(st.booleans()):
        status, body = data.draw(any_body(p.STRING))
        text = None
    else:
        text = data.draw(st.text(max_size=10) | st.sampled_from(ODD_TEXT) | st.sampled_from(
            ['FCFS', 'fifo', 'EDF', ' edf ', 'Fcfs', 'EDF\n']) | leaf)
        status, body = 200, reply(p.STRING, text, data.draw(names_of[p.STRING]))
    verdict, value = judged(c.ALGORITHM, p.STRING, status, body, v.parse_algorithm)
    if verdict == 'ok':
        assert value in c.ALGORITHMS
    if isinstance(text, str) and text:
        core = text.strip(' \t\r\n')   # apds_ros2.algorithm's one rule
        plain = core.upper() if core.isascii() and len(text) <= 16 else None
        expected = {'FCFS': c.FCFS, 'FIFO': c.FCFS, 'EDF': c.EDF}.get(plain)
        assert (verdict, value) == (('ok', expected) if expected else ('refused', value)), text


# --- /request -------------------------------------------------------------------------------
@st.composite
def good_entry(draw, pid: int | None = None) -> tuple[dict[str, Any], dict[str, Any]]:
    """(the course Dictionary as a simulator writes it, the PackageRequest fields due)."""
    house = draw(st.sampled_from(sorted(HOUSES)))
    dt = draw(st.floats(0, v.MAX_DELIVERY_TIME_S) | st.sampled_from([0.0, 1.0, 3600.0]))
    deadline = draw(st.floats(0, v.MAX_TIME_S) | st.sampled_from([0.0, 140.0, 1e7]))
    pid = draw(st.integers(1, p.MAX_ID)) if pid is None else pid
    hx, hy = HOUSES[house]
    entry = {'houseNumber': draw(number_encodings(float(house))),
             'delivery_time': draw(number_encodings(dt)),
             'deadline': draw(number_encodings(deadline)), 'id': draw(number_encodings(pid))}
    where = draw(st.sampled_from(['house', 'zero', 'absent', 'null']))
    if where == 'house':
        entry['locationX'], entry['locationY'] = (draw(number_encodings(hx)),
                                                  draw(number_encodings(hy)))
    elif where in ('zero', 'null'):
        entry['locationX'] = entry['locationY'] = 0 if where == 'zero' else None
    extra = draw(st.text(max_size=5))
    if extra not in p.COURSE_KEYS:
        entry[extra] = draw(json_value)                      # a key the bridge ignores
    fields = {'id': pid, 'house_number': house, 'location_x': hx, 'location_y': hy,
              'delivery_time': dt, 'deadline': deadline}
    return entry, fields


@st.composite
def good_queue(draw, max_size: int = 6) -> tuple[Any, list[dict[str, Any]]]:
    ids = draw(st.lists(st.integers(1, p.MAX_ID), max_size=max_size, unique=True))
    pairs = [draw(good_entry(pid)) for pid in ids]
    entries: list[Any] = [e for e, _ in pairs]
    if entries and draw(st.booleans()):
        i = draw(st.integers(0, len(entries) - 1))
        entries[i] = json.dumps(entries[i])                  # an entry JSON-encoded
    value: Any = entries
    if draw(st.integers(0, 4)) == 0:
        value = json.dumps(entries)                          # the whole list JSON-encoded
    return value, [f for _, f in pairs]


def _away_from_road(house: int, distance: float) -> tuple[float, float]:
    h = TRACK.houses[house]
    ux, uy = h.x - h.stop_x, h.y - h.stop_y
    norm = math.hypot(ux, uy) or 1.0
    return h.x + distance * ux / norm, h.y + distance * uy / norm


MUTATIONS = ['drop_id', 'drop_house', 'drop_dt', 'drop_deadline', 'bad_leaf', 'unknown_house',
             'far_location', 'off_road', 'negative_dt', 'long_dt', 'negative_deadline',
             'late_deadline', 'duplicate_id', 'huge_id', 'negative_id', 'fraction_id',
             'not_a_dict', 'oversized']
FIELD_KEYS = ['id', 'houseNumber', 'delivery_time', 'deadline', 'locationX', 'locationY']
BAD_LEAVES = [math.nan, math.inf, -math.inf, 10 ** 400, True, 'abc', '３', [1], {'a': 1}]


@st.composite
def bad_queue(draw) -> tuple[Any, str]:
    """A queue with exactly one defect the bridge must refuse the whole reading for."""
    ids = draw(st.lists(st.integers(1, 10 ** 6), min_size=1, max_size=5, unique=True))
    entries = [draw(good_entry(pid))[0] for pid in ids]
    for e in entries:     # plain dicts with house coordinates, so one defect is the only one
        house = int(float(e['houseNumber']))
        e['locationX'], e['locationY'] = HOUSES[house]
    i = draw(st.integers(0, len(entries) - 1))
    e = entries[i]
    house = int(float(e['houseNumber']))
    what = draw(st.sampled_from(MUTATIONS))
    if what.startswith('drop_'):
        del e[{'drop_id': 'id', 'drop_house': 'houseNumber', 'drop_dt': 'delivery_time',
               'drop_deadline': 'deadline'}[what]]
    elif what == 'bad_leaf':
        e[draw(st.sampled_from(FIELD_KEYS))] = draw(st.sampled_from(BAD_LEAVES))
    elif what == 'unknown_house':
        e['houseNumber'] = draw(st.sampled_from([0, 4, 99, -1, 2.5, 2 ** 40, 10 ** 30]))
    elif what == 'far_location':
        e['locationX'] = e['locationX'] + draw(st.floats(46, 1e6))
    elif what == 'off_road':
        e['locationX'], e['locationY'] = _away_from_road(house, draw(st.floats(20, 44)))
    elif what == 'negative_dt':
        e['delivery_time'] = draw(st.floats(-1e9, -1e-6))
    elif what == 'long_dt':
        e['delivery_time'] = draw(st.floats(3600.001, 1e12))
    elif what == 'negative_deadline':
        e['deadline'] = draw(st.floats(-1e9, -1e-6))
    elif what == 'late_deadline':
        e['deadline'] = draw(st.floats(1e7 + 1, 1e300))
    elif what == 'duplicate_id':
        entries.append(dict(entries[i]))
    elif what == 'huge_id':
        e['id'] = draw(st.sampled_from([p.MAX_ID + 1, 2 ** 63, 2 ** 64, 10 ** 400, 1e300]))
    elif what == 'negative_id':
        e['id'] = draw(st.integers(-10 ** 20, -1))
    elif what == 'fraction_id':
        e['id'] = draw(st.floats(0.001, 0.999)) + 3
    elif what == 'not_a_dict':
        entries[i] = draw(st.sampled_from([None, 3, 'x', [], '[1]', True]))
    elif what == 'oversized':
        entries = [entries[0]] * (v.MAX_QUEUE_ENTRIES + 1)
    return entries, what


def judged_queue(status: int, body: bytes) -> tuple[str, Any]:
    return judged(c.REQUEST, p.LIST, status, body, lambda val: v.parse_queue(val, TRACK))


@settings(FAST, max_examples=examples(1000))
@given(reply_=any_body(p.LIST))
def test_a_queue_reply_never_escapes_and_every_accepted_entry_is_deliverable(reply_):
    verdict, value = judged_queue(*reply_)
    if verdict == 'ok':
        ids = [f['id'] for f, _ in value]
        assert len(ids) == len(set(ids))
        for f, course in value:
            assert v.package_problem(f, TRACK) is None and 0 <= f['id'] <= p.MAX_ID
            assert course['id'] == f['id']


@settings(FAST, max_examples=examples(1000))
@given(queue=good_queue(), names=names_of[p.LIST])
def test_a_good_queue_passes_exactly(queue, names):
    value, expected = queue
    verdict, got = judged_queue(200, reply(p.LIST, value, names))
    assert verdict == 'ok', got
    assert [f for f, _ in got] == expected
    for (_, course), f in zip(got, expected, strict=True):
        assert set(course) <= set(p.COURSE_KEYS) and course['id'] == f['id']


@settings(FAST, max_examples=examples(1000))
@given(queue=bad_queue(), names=names_of[p.LIST])
def test_a_queue_with_one_bad_entry_is_refused_whole_with_the_reason(queue, names):
    entries, what = queue
    if what == 'oversized':             # the list itself: a 1 MB body per case costs seconds
        with pytest.raises(v.RefusedError) as refused:
            v.parse_queue(entries, TRACK)
        verdict, reason = 'refused', str(refused.value)
    else:
        verdict, reason = judged_queue(200, reply(p.LIST, entries, names))
    assert verdict == 'refused', (what, entries[:3])
    if what == 'duplicate_id':
        assert 'same id' in reason
    elif what in ('unknown_house',):
        assert 'house' in reason
    elif what in ('far_location', 'off_road'):
        assert 'location' in reason
    elif what == 'oversized':
        assert str(v.MAX_QUEUE_ENTRIES) in reason


# --- GET / (the probe) ----------------------------------------------------------------------
def fresh_link() -> ShimLink:
    return ShimLink('http://127.0.0.1:9', track=TRACK, settle_period=0.0)


@settings(FAST, max_examples=examples(1000))
@given(reply_=any_body('table') | st.dictionaries(
    st.sampled_from(list(p.topic_table())) | st.text(max_size=8),
    st.sampled_from([*p.NUMBER_NAMES, *p.ALIASES[p.LIST], 'String', 'bogus']) | json_value,
    max_size=20).map(lambda d: (200, dumps(d))))
def test_a_topic_table_connects_or_fails_as_a_transport_error(reply_):
    link = fresh_link()
    link.http.request = lambda method, target: reply_
    try:
        link._connected(link._probe())
    except LinkError as exc:
        assert str(exc)
        return
    assert link.state == CONNECTED
    for topic in (c.X_VELOCITY, c.Y_VELOCITY, c.ANGULAR_VELOCITY, c.PICKUP, c.DELIVERED):
        assert isinstance(link._names[topic], str)


# --- the clock across restarts, the ids across worlds ----------------------------------------
@settings(FAST, max_examples=examples(1000))
@given(steps=st.lists(st.floats(0.01, 5.0), min_size=3, max_size=30),
       glitch_at=st.integers(1, 29), glitch=st.floats(0, 1e7) | st.sampled_from([0.0, 0.1]))
def test_one_glitch_of_the_clock_is_refused_and_never_taken_for_a_restart(steps, glitch_at,
                                                                          glitch):
    clock = v.SimClock()
    t, out = 10.0, []
    for i, dt in enumerate(steps):
        if i == glitch_at % len(steps):
            verdict, reason = clock.observe(glitch)
            assert verdict != v.RESTART
            if verdict == v.REFUSED:
                assert reason
            elif verdict == v.NEW:
                t = glitch              # a plausible step ahead: accepted as the new time
                out.append(t + clock.offset)
        t += dt
        verdict, _ = clock.observe(t)
        assert verdict == v.NEW
        out.append(t + clock.offset)
    assert all(b > a for a, b in itertools.pairwise(out))
    assert clock.offset == 0.0


@settings(FAST, max_examples=examples(1000))
@given(before=st.lists(st.floats(0.01, 2.0), min_size=1, max_size=20),
       after=st.lists(st.floats(0.01, 2.0), min_size=v.RESTART_CONFIRM, max_size=20),
       start=st.floats(0, 5), lost=st.booleans())
def test_a_restart_is_found_and_the_apds_clock_runs_on(before, after, start, lost):
    clock = v.SimClock()
    t, seen = 50.0, []
    for dt in before:
        t += dt
        assert clock.observe(t)[0] == v.NEW
        seen.append(t + clock.offset)
    if lost:
        clock.lost()
    t2, verdicts = start, []
    for dt in after:
        verdict, _ = clock.observe(t2)
        verdicts.append(verdict)
        if verdict in (v.NEW, v.RESTART):
            seen.append(t2 + clock.offset)
        t2 += dt
    need = 1 if lost else v.RESTART_CONFIRM
    assert verdicts[:need - 1] == [v.REFUSED] * (need - 1)
    assert verdicts[need - 1] == v.RESTART and verdicts[need:] == [v.NEW] * (len(after) - need)
    assert all(b > a for a, b in itertools.pairwise(seen))


@settings(FAST, max_examples=examples(1000))
@given(worlds=st.lists(st.lists(st.integers(0, p.MAX_ID) | st.integers(0, 20), max_size=12),
                       min_size=1, max_size=5))
def test_each_world_gets_ids_no_earlier_world_used_and_maps_back(worlds):
    ids = v.WorldIds()
    previous: set[int] = set()
    for n, raws in enumerate(worlds):
        if n:
            ids.new_world()
        mine: dict[int, int] = {}
        for raw in raws:
            try:
                pid = ids.apds(raw)
            except v.RefusedError as exc:       # world 0: raw 0 and MAX_ID both queued
                assert n == 0 and str(exc)
                continue
            assert mine.setdefault(raw, pid) == pid and 1 <= pid <= p.MAX_ID
            assert ids.raw(pid) == raw
        assert len(set(mine.values())) == len(mine)
        if n == 0:
            assert all(pid == raw for raw, pid in mine.items() if raw != 0)
        else:
            assert not set(mine.values()) & previous
            assert all(ids.raw(pid) is None for pid in previous)
        previous |= set(mine.values())


# --- the worker's read cycle, its HTTP answered from memory --------------------------------
GOOD_ROUTE = {c.TIME: (200, reply(p.FLOAT64, 1.0)), c.X_POSITION: (200, reply(p.FLOAT64, 52.5)),
              c.Y_POSITION: (200, reply(p.FLOAT64, 267.5)),
              c.ANGLE_POSITION: (200, reply(p.FLOAT64, 1.5)),
              c.DISPLACEMENT: (200, reply(p.FLOAT64, 0.0)),
              c.REQUEST: (200, reply(p.LIST, [])), c.ALGORITHM: (200, reply(p.STRING, 'FCFS'))}
cycle_route = st.fixed_dictionaries({
    c.TIME: any_body(p.FLOAT64) | good_float(c.TIME).map(lambda x: (200, reply(p.FLOAT64, x))),
    **{t: any_body(p.FLOAT64) | good_float(t).map(lambda x: (200, reply(p.FLOAT64, x)))
       for t in FLOAT_TOPICS[1:]},
    c.REQUEST: any_body(p.LIST) | good_queue().map(lambda q: (200, reply(p.LIST, q[0]))),
    c.ALGORITHM: any_body(p.STRING) | st.sampled_from(['FCFS', 'EDF', 'FIFO', 'ＥＤＦ']).map(
        lambda s: (200, reply(p.STRING, s)))})


@settings(FAST, max_examples=examples(1000))
@given(route=cycle_route)
def test_the_read_cycle_hands_over_only_values_the_checks_accept(route):
    link = fresh_link()
    link._connected({})
    link.http.request = lambda method, target: route[target.split('?')[0]]
    before = link.clock.last
    link._cycle()                     # nothing but LinkError may escape; the fake never fails
    time_ok = judged(c.TIME, p.FLOAT64, *route[c.TIME], v.parse_time)
    if time_ok[0] != 'ok':
        assert not link.inbox and link.clock.last == before
        assert (time_ok[0] == 'none') == (c.TIME not in link.unparsed)
        return
    [frame] = list(link.inbox)
    assert frame.time == time_ok[1]
    for topic in FLOAT_TOPICS[1:]:
        verdict, x = judged(topic, p.FLOAT64, *route[topic], PARSE[topic])
        assert frame.pose.get(topic) == (x if verdict == 'ok' else None)
        assert (topic in link.unparsed) == (verdict == 'refused' or route[topic][0] == 404)
    verdict, q = judged_queue(*route[c.REQUEST])
    expected = [{**f, 'id': f['id'] if f['id'] else p.MAX_ID} for f, _ in q] if (
        verdict == 'ok') else None
    if verdict == 'ok' and any(f['id'] == 0 for f, _ in q) and p.MAX_ID in {
            f['id'] for f, _ in q}:
        expected = None                          # raw 0 and MAX_ID clash: refused
    assert frame.queue == expected
    verdict, alg = judged(c.ALGORITHM, p.STRING, *route[c.ALGORITHM], v.parse_algorithm)
    assert frame.algorithm == (alg if verdict == 'ok' else None)
    for topic, reason in link.notices:
        assert topic in link.unparsed and reason


@pytest.mark.unit
def test_known_defects_are_refused_not_raised():
    """The replies that once escaped the worker's decoding (and restarted it with a 5 s
    pause) or reached the APDS: deep nesting, numbers too large for a float, look-alike
    digits and algorithm names, absurd house numbers."""
    link = fresh_link()
    link._connected({})
    cases = {c.TIME: [b'[' * 100_000, b'{"Float64": ' + b'9' * 400 + b'}',
                      reply(p.FLOAT64, '３.５'), reply(p.FLOAT64, '1_000'), reply(p.FLOAT64, -3)],
             c.REQUEST: [reply(p.LIST, [{'id': 1, 'houseNumber': 10 ** 400, 'delivery_time': 1,
                                         'deadline': 9}]),
                         reply(p.LIST, [{'id': 1, 'houseNumber': 2 ** 40, 'delivery_time': 1,
                                         'deadline': 9}]),
                         reply(p.LIST, [{'id': 1, 'houseNumber': 1, 'delivery_time': 10 ** 400,
                                         'deadline': 9}])],
             c.ALGORITHM: [reply(p.STRING, 'ﬁfo'), reply(p.STRING, 'ＥＤＦ')]}
    field = {c.REQUEST: 'queue', c.ALGORITHM: 'algorithm'}
    for topic, bodies in cases.items():
        for body in bodies:
            link.last_problem.clear()
            n = len(link.inbox)
            route = dict(GOOD_ROUTE)
            route[c.TIME] = (200, reply(p.FLOAT64, 5.0 + n))
            route[topic] = (200, body)
            link.http.request = lambda method, target, r=route: r[target]
            link._cycle()
            assert link.last_problem.get(topic), (topic, body[:40])
            if topic == c.TIME:
                assert len(link.inbox) == n
            else:
                assert getattr(link.inbox[-1], field[topic]) is None


@pytest.mark.unit
def test_posts_go_to_their_own_world_only():
    link = fresh_link()
    link._connected({})
    posted: list[str] = []

    def answer(method: str, target: str) -> tuple[int, bytes]:
        if method == 'POST':
            posted.append(urllib.parse.unquote(target))
            return 200, b'{}'
        return route[target]
    link.http.request = answer
    route = dict(GOOD_ROUTE)
    package = {'delivery_time': 2, 'deadline': 300, 'locationX': 575, 'locationY': 265,
               'houseNumber': 1, 'id': 1}
    route[c.REQUEST] = (200, reply(p.LIST, [package]))
    route[c.TIME] = (200, reply(p.FLOAT64, 40.0))
    link._cycle()
    assert link.inbox[-1].queue[0]['id'] == 1
    link.outbox.put(c.PICKUP, {'id': 1}, stream=False)
    link._flush()
    assert json.loads(posted[-1].split('=', 1)[1]) == package
    for t in (0.0, 0.1, 0.2):                        # a fresh simulator under the same URL
        route[c.TIME] = (200, reply(p.FLOAT64, t))
        link._cycle()
    assert link.counts['restarts'] == 1 and link.inbox[-1].time == pytest.approx(40.1)
    new_id = link.inbox[-1].queue[0]['id']
    assert new_id != 1
    link.outbox.put(c.DELIVERED, {'id': 1, 'time': 40.0}, stream=False)     # the old world's
    link.outbox.put(c.DELIVERED, {'id': new_id, 'time': 40.3}, stream=False)
    link._flush()
    assert link.counts['stale_posts'] == 1 and len(posted) == 2
    assert json.loads(posted[-1].split('=', 1)[1]) == {**package, 'time': pytest.approx(0.4)}
    assert any(topic == c.DELIVERED and 'not posted' in reason
               for topic, reason in link.notices)


@settings(FAST, max_examples=examples(1000))
@given(posts=st.lists(st.tuples(st.sampled_from([c.X_VELOCITY, c.Y_VELOCITY,
                                                 c.ANGULAR_VELOCITY, c.PICKUP, c.DELIVERED]),
                                st.floats() | st.sampled_from([0.0, 1e308, -0.0]),
                                st.integers(0, p.MAX_ID) | st.sampled_from([1, 2])),
                      max_size=8))
def test_what_the_apds_publishes_is_posted_or_refused_with_a_reason(posts):
    """The other way: the values the bridge receives from the APDS (ROS messages, typed, but
    any float and any id). A velocity is posted iff finite; a report of a package of this
    world is posted with the simulator's id, its time if finite; nothing raises."""
    link = fresh_link()
    link._connected({})
    sent: list[tuple[str, str]] = []

    def answer(method: str, target: str) -> tuple[int, bytes]:
        if method == 'POST':
            path, query = target.split('?', 1)
            sent.append((path, urllib.parse.parse_qsl(query)[0][1]))
            return 200, b'{}'
        return GOOD_ROUTE[target]
    link.http.request = answer
    for topic, x, pid in posts:
        stream = topic in (c.X_VELOCITY, c.Y_VELOCITY, c.ANGULAR_VELOCITY)
        value = x if stream else ({'id': pid} if topic == c.PICKUP else {'id': pid, 'time': x})
        link.outbox.put(topic, value, stream=stream)
        link._flush()
        if stream:
            assert (sent[-1:] == [(topic, repr(float(x)))]) == math.isfinite(x) or not sent
            if not math.isfinite(x):
                assert 'non-finite' in link.last_problem[topic]
        elif pid == p.MAX_ID:           # world 0's id for the simulator's 0: none queued
            assert link.counts['stale_posts'] and 'not posted' in link.notices[-1][1]
        else:
            posted = json.loads(sent[-1][1])
            assert sent[-1][0] == topic and posted['id'] == pid
            assert posted.get('time') == (x if topic == c.DELIVERED and math.isfinite(x)
                                          else None)
    assert len(link.outbox) == 0


# --- a real bridge node on a real HTTP server ------------------------------------------------
HEARD = {c.TIME: Float64, c.X_POSITION: Float64, c.Y_POSITION: Float64,
         c.ANGLE_POSITION: Float64, c.ANGLE_POSITION_SPEC: Float64, c.DISPLACEMENT: Float64,
         c.REQUEST: PackageQueue, c.ALGORITHM: String, c.APDS_EVENTS: SimEvent}


class Listener(kit_nodes.Listener):
    """Everything the bridge publishes to the APDS."""

    def __init__(self, context: Context) -> None:
        super().__init__(context, HEARD, 'fuzz_bridge_listener')

    def values(self, topic: str) -> list[Any]:
        msgs = self.messages(topic)
        if topic == c.REQUEST:
            return [queue_fields(m) for m in msgs]
        if topic == c.APDS_EVENTS:
            return msgs
        return [m.data for m in msgs]


def queue_fields(msg: PackageQueue) -> list[dict[str, Any]]:
    return [{'id': q.id, 'house_number': q.house_number, 'location_x': q.location_x,
             'location_y': q.location_y, 'delivery_time': q.delivery_time,
             'deadline': q.deadline} for q in msg.packages]


wait = functools.partial(wait_until, interval=0.002)     # the bridge polls every 2 ms


@pytest.fixture(scope='module')
def live() -> Iterator[dict[str, Any]]:
    """A bridge node polling a FuzzSim, and a listener, spun for the whole module."""
    ctx = Context()
    rclpy.init(context=ctx)
    sim = CourseServer(GOOD_ROUTE, table=p.topic_table()).start()
    bridge = RosShimBridgeNode(context=ctx, url=f'http://127.0.0.1:{sim.server_port}',
                               parameter_overrides=[
                                   Parameter('poll_period', value=0.002),
                                   Parameter('drain_period', value=0.001),
                                   Parameter('settle_period', value=0.05),
                                   Parameter('request_period', value=1000.0)])
    listener = Listener(ctx)
    spinner = Spinner(ctx, [bridge, listener]).start()
    try:
        wait(lambda: listener.values(c.TIME), 10, 'the first /time')
        yield {'sim': sim, 'bridge': bridge, 'listener': listener,
               'model': {topic: None for topic in (*FLOAT_TOPICS, c.REQUEST, c.ALGORITHM)},
               'good': {topic: [] for topic in (*FLOAT_TOPICS, c.REQUEST, c.ALGORITHM)},
               'steps': 0}
    finally:
        spinner.stop()
        sim.close()
        if ctx.ok():
            rclpy.shutdown(context=ctx)


FRAMED = {kind: any_body(kind, framed=True) for kind in (p.FLOAT64, p.LIST, p.STRING)}
node_step = st.fixed_dictionaries({
    'time': st.sampled_from(['good'] * 6 + ['negative', 'nan', 'text', 'back', 'bool',
                                            'absurd', 'deep', 'http500', 'null']),
    **{t: FRAMED[p.FLOAT64] | good_float(t).map(lambda x: (200, reply(p.FLOAT64, x)))
       for t in FLOAT_TOPICS[1:]},
    c.REQUEST: FRAMED[p.LIST] | good_queue(4).map(lambda q: (200, reply(p.LIST, q[0])))
    | bad_queue().filter(lambda q: q[1] != 'oversized').map(
        lambda q: (200, reply(p.LIST, q[0]))),
    c.ALGORITHM: FRAMED[p.STRING] | st.sampled_from(
        ['FCFS', 'EDF', 'FIFO', 'fifo', 'ＥＤＦ', 'ﬁfo']).map(
        lambda s: (200, reply(p.STRING, s)))}).filter(
    lambda s: all(s[t][0] != 404 for t in s if t != 'time'))     # a 404 means "never again"
BAD_TIME = {'negative': reply(p.FLOAT64, -1.0), 'nan': reply(p.FLOAT64, math.nan),
            'text': reply(p.FLOAT64, 'soon'), 'bool': reply(p.FLOAT64, True),
            'absurd': reply(p.FLOAT64, 1e12), 'deep': b'[' * 50_000,
            'http500': b'{"error": "boom"}', 'null': reply(p.FLOAT64, None)}


LIVE_STEPS = examples(150)


@pytest.mark.graph
@settings(FAST, max_examples=LIVE_STEPS)
@given(step=node_step)
def test_a_live_bridge_publishes_only_good_values_and_each_exactly(live, step):
    sim, bridge, listener = live['sim'], live['bridge'], live['listener']
    model, good = live['model'], live['good']
    last = listener.values(c.TIME)[-1]
    n_time = len(listener.values(c.TIME))
    routes = {t: step[t] for t in step if t != 'time'}
    kind = step['time']
    n_refused = bridge.stats()['unparsed'].get(c.TIME, 0)
    if kind != 'good':
        body = (reply(p.FLOAT64, last - 0.5) if kind == 'back' else BAD_TIME[kind])
        routes[c.TIME] = (500 if kind == 'http500' else 200, body)
        sim.set(routes)
        polls = sim.count(c.TIME)
        wait(lambda: sim.count(c.TIME) >= polls + 3, 5, 'polls of a bad /time')
        assert len(listener.values(c.TIME)) == n_time, f'a bad /time ({kind}) got through'
        if kind != 'null':
            assert bridge.stats()['unparsed'].get(c.TIME, 0) > n_refused, kind
    t = round(last + 0.1, 6)
    routes[c.TIME] = (200, reply(p.FLOAT64, t))
    before = sim.count(c.ALGORITHM)
    sim.set(routes)
    wait(lambda: t in listener.values(c.TIME), 5, f'/time {t}')
    assert sim.count(c.ALGORITHM) > before, 'the step was not read whole'
    live['steps'] += 1
    for topic in (*FLOAT_TOPICS[1:], c.REQUEST, c.ALGORITHM):
        parse = {c.REQUEST: lambda val: v.parse_queue(val, TRACK),
                 c.ALGORITHM: v.parse_algorithm}.get(topic, PARSE.get(topic))
        kind_ = {c.REQUEST: p.LIST, c.ALGORITHM: p.STRING}.get(topic, p.FLOAT64)
        verdict, value = judged(topic, kind_, *routes[topic], parse, p.TABLE_NAME[kind_])
        if verdict == 'ok':
            if topic == c.REQUEST:
                value = [{**f, 'id': f['id'] or p.MAX_ID} for f, _ in value]
            model[topic] = value
            good[topic].append(value)
    # Published after /time's step: wait until the last good value of each topic is the
    # latest, then check that nothing else was ever published.
    for topic in (c.X_POSITION, c.Y_POSITION, c.ANGLE_POSITION, c.DISPLACEMENT, c.REQUEST,
                  c.ALGORITHM):
        if model[topic] is not None:
            wait(lambda topic=topic: listener.values(topic)[-1:] == [model[topic]], 2,
                 f'{topic} = the last good value')
    for topic in (c.X_POSITION, c.Y_POSITION, c.ANGLE_POSITION, c.DISPLACEMENT):
        assert set(listener.values(topic)) <= {*good[topic], 52.5, 267.5, 1.5, 0.0}
    assert set(listener.values(c.ANGLE_POSITION_SPEC)) <= {*good[c.ANGLE_POSITION], 1.5}
    assert all(q in [*good[c.REQUEST], []] for q in listener.values(c.REQUEST))
    assert set(listener.values(c.ALGORITHM)) <= {*good[c.ALGORITHM], 'FCFS'}
    times = listener.values(c.TIME)
    assert all(b > a for a, b in itertools.pairwise(times))
    stats = bridge.stats()
    assert stats['state'] == CONNECTED and stats['losses'] == 0 and stats['restarts'] == 0
    assert bridge.published['errors'] == 0


@pytest.mark.graph
def test_a_live_bridge_says_why_on_apds_events(live):
    """Runs after the fuzz above (same module fixture): each topic that got a bad value has
    its refusal on /apds/events, naming the topic and the reason."""
    bridge, listener = live['bridge'], live['listener']
    assert live['steps'] >= LIVE_STEPS // 2
    wait(lambda: listener.values(c.APDS_EVENTS), 5, 'an event')
    events = listener.values(c.APDS_EVENTS)
    assert all(e.kind == SimEvent.KIND_REFUSED and e.reason and e.detail == c.BRIDGE_NODE
               for e in events)
    refused = {e.topic for e in events}
    assert refused == set(bridge.stats()['unparsed']), (refused, bridge.stats()['unparsed'])
    assert {c.TIME, c.REQUEST, c.ALGORITHM} <= refused
    print(f'\nlive bridge: {live["steps"]} fuzzed steps, refusals per topic '
          f'{bridge.stats()["unparsed"]}, {len(events)} events')


@pytest.mark.unit
def test_an_empty_frame_has_no_queue():
    assert Frame(time=None).queue is None
