"""Bad input at the other entries, thousands of generated cases each, no ROS: scenario files
and the simulator's parameters (the checks the simulator node runs at start), /algorithm
values (the lifecycle manager's parser), and the recovery checkpoints and selections the APDS
nodes accept (DS checkpoint, SS snapshot, the SS machine's queue input)."""

from __future__ import annotations

import math
import string
from dataclasses import replace
from types import SimpleNamespace

import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from kit.fuzz import examples

from apds_interfaces.msg import DeliveryStatus, PackageRequest
from apds_ros2 import constants as c
from apds_ros2.algorithm import parse_algorithm
from apds_ros2.delivery import machine as dm
from apds_ros2.ecs import world as w
from apds_ros2.ecs.config import PARAMETERS, ConfigError, SimConfig, checked_config
from apds_ros2.ecs.scenario import (
    MAX_SCENARIO_REQUESTS,
    ScenarioError,
    ScenarioRunner,
    load_inputs,
    parse_scenario,
)
from apds_ros2.messages import (
    message_problem,
    package_from_msg,
    state_from_status,
    status_msg,
)
from apds_ros2.scheduler.machine import SchedulerMachine, SsInputs

pytestmark = pytest.mark.fuzz

FAST = settings(deadline=None, suppress_health_check=list(HealthCheck), derandomize=True)
EXTREMES = [0, -1, 1e300, -1e300, math.inf, -math.inf, math.nan, 10 ** 30, 10 ** 400, 5e-324,
            2 ** 63, True, None, '', '12', 'two', [], {}]
odd_text = st.text(max_size=12) | st.sampled_from(
    ['ＥＤＦ', 'ﬁfo', 'EDF\u200b', 'FCFS\x00', 'é' * 5000, '\ud7ff', '🚚', 'FCFS '])
leaf = st.floats() | st.integers(-10, 60) | st.sampled_from(EXTREMES) | odd_text


def value_of(keys: list[str]) -> st.SearchStrategy:
    """A mapping with mostly the right keys (some missing, some wrong) and any leaves."""
    return st.dictionaries(st.sampled_from([*keys, 'bogus', '']) | st.text(max_size=6),
                           leaf, max_size=len(keys) + 1) | st.fixed_dictionaries(
        {k: leaf for k in keys})


request = (st.fixed_dictionaries({'at': leaf, 'house': st.sampled_from([1, 2, 3]) | leaf,
                                  'delivery_time': leaf, 'deadline': leaf},
                                 optional={'location': value_of(['x', 'y'])})
           | value_of(['at', 'house', 'delivery_time', 'deadline']))
good_request = st.fixed_dictionaries({
    'at': st.floats(0, 500), 'house': st.sampled_from([1, 2, 3]),
    'delivery_time': st.floats(0, 10), 'deadline': st.floats(0, 2000)})
scenario = st.fixed_dictionaries(
    {'end': value_of(['max_time', 'all_delivered']) | st.just({'max_time': 100})},
    optional={'requests': st.lists(good_request | request, max_size=4) | leaf,
              'switches': st.lists(value_of(['at', 'algorithm']), max_size=3),
              'random': value_of(['count', 'seed', 'start', 'period']),
              'start': value_of(['x', 'y', 'theta']) | st.just({'x': 52.5, 'y': 267.5,
                                                                 'theta': 1.5}),
              'algorithm': st.sampled_from(['FCFS', 'EDF']) | leaf, 'name': leaf,
              'description': leaf, 'bogus': leaf})
raw_text = (st.text(max_size=80) | st.binary(max_size=80)
            | st.integers(1, 300).map(lambda n: '[' * n + ']' * n)
            | st.sampled_from(['requests: [*a]', 'end: {max_time: 1e400}', ':\n  - ]',
                               'a: &a [*a]', '\x00\x01', 'end:\n max_time: ' + '9' * 5000]))


def dump(data) -> str:
    return yaml.safe_dump(data, allow_unicode=True)


# --- scenario files, as the simulator reads them at start ------------------------------------
@settings(FAST, max_examples=examples(1200))
@given(content=scenario.map(dump) | raw_text)
def test_a_scenario_file_runs_or_is_refused_naming_file_and_field(tmp_path_factory, content):
    path = tmp_path_factory.getbasetemp() / 'fuzz_scenario.yaml'
    if isinstance(content, bytes):
        path.write_bytes(content)
    else:
        try:
            path.write_text(content, encoding='utf-8', errors='strict')
        except UnicodeEncodeError:
            path.write_bytes(content.encode('utf-8', 'surrogatepass'))
    cfg = SimpleNamespace(track_file='', scenario_file=str(path))
    try:
        track, sc = load_inputs(cfg)
    except ScenarioError as exc:
        assert str(exc).startswith(f'{path}: '), str(exc)
        assert len(str(exc)) <= 500
        return
    # Accepted: the run can be built and stepped, and no request of it will be refused.
    world = w.World(track, algorithm=sc.algorithm, pose=sc.start)
    runner = ScenarioRunner(sc, world)
    for t in (0.0, 1.0, 100.0, sc.max_time, math.inf):
        runner.apply_due(t)
        runner.ended(t)
    assert [e for e in world.events if e.kind == w.REFUSED] == []
    assert runner.issued_all


@pytest.mark.unit
@pytest.mark.parametrize(('text', 'problem'), [
    ('end: {max_time: 10}\nstart: {x: 1' + '0' * 400 + ', y: 1, theta: 0}',
     'start.x: must be a finite number, got an integer of 1329 bits'),
    ('end: {max_time: 10}\nrandom: {count: 4294967296}', 'more than the 100000'),
    ('[' * 20000 + ']' * 20000, 'nested deeper than a scenario can be (20000 brackets'),
    ('a:\n' + ''.join(' ' * (2 * i) + f'k{i}:\n' for i in range(1, 200)), 'nested deeper'),
    ('end: {max_time: 1.0e+300}', 'end.max_time: must be <= 1e+06 s'),
    ('end: {max_time: 10}\nrequests: [{at: 1, house: 1, delivery_time: 1, deadline: -5}]',
     'requests[0]: deadline must be between 0'),
    ('end: {max_time: 10}\nrequests: [{at: 1, house: 1, delivery_time: 1, deadline: 5, '
     'location: {x: 575, y: 320}}]', 'requests[0]: location (575, 320) is 55.0 ft from house 1'),
    ('end: {max_time: 10}\nstart: {x: 300, y: 300, theta: 0}', 'start: (300, 300) is '),
])
def test_scenario_defects_found_by_fuzzing_are_refused_at_start(tmp_path, text, problem):
    """Each of these once crashed the simulator with a traceback, hung it (four billion
    random requests; minutes in the YAML parser for 20 000 nested brackets), or started a run
    whose requests were refused mid-run so that it could never complete."""
    path = tmp_path / 'bad.yaml'
    path.write_text(text)
    with pytest.raises(ScenarioError) as err:
        load_inputs(SimpleNamespace(track_file='', scenario_file=str(path)))
    assert str(err.value).startswith(f'{path}: ') and problem in str(err.value)


@pytest.mark.unit
@pytest.mark.parametrize('big', [10 ** 400, -(10 ** 400), 10 ** 5000],
                         ids=['1e400', '-1e400', '1e5000'])
def test_a_number_too_large_for_a_float_is_refused_naming_the_field(big):
    """The parser itself (not only the simulator's start checks) refuses an integer no float
    can hold, naming the field, without printing it (Python refuses to print an int of over
    4,300 digits)."""
    with pytest.raises(ScenarioError, match=r'^<scenario>: start\.x: must be a finite number, '
                                            r'got an integer of \d+ bits$'):
        parse_scenario({'end': {'max_time': 10}, 'start': {'x': big, 'y': 1, 'theta': 0}})
    with pytest.raises(ScenarioError, match=r'end\.max_time: must be a finite number'):
        parse_scenario({'end': {'max_time': big}})
    ok = parse_scenario({'end': {'max_time': 10}, 'start': {'x': 10 ** 20, 'y': 1, 'theta': 0}})
    assert ok.start == (1e20, 1.0, 0.0)


@pytest.mark.unit
def test_the_bound_on_requests_is_the_documented_one():
    assert MAX_SCENARIO_REQUESTS == 100_000


# --- the simulator's parameters (what a params file or -p can set; rclpy checks the types) ----
def typed(default) -> st.SearchStrategy:
    """Any value of the parameter's ROS type (what reaches the node once rclpy checked it)."""
    if isinstance(default, bool):
        return st.booleans()
    if isinstance(default, int):
        return st.integers(-(2 ** 63), 2 ** 63 - 1) | st.sampled_from([0, 1, 10, 1000, 1001])
    if isinstance(default, float):
        return st.floats() | st.sampled_from([default, 0.0, 1e-3, 60.0, 61.0, 3600.0, 1e9])
    if isinstance(default, list):
        names = st.text(max_size=12) | st.sampled_from(['agv', 'ds', '/ns/node', '9lives',
                                                       'bad name', 'ü', 'a/', '_x'])
        return st.none() | st.lists(names, max_size=6)   # None: an empty YAML list
    return odd_text | st.sampled_from(['', 'lockstep', 'realtime', 'FCFS', 'EDF', '/tmp',
                                       '/nonexistent/x.yaml', '/proc/1/x', 'x' * 5000])


@settings(FAST, max_examples=examples(3000))
@given(values=st.fixed_dictionaries({name: st.just(default) | typed(default)
                                     for name, default, _ in PARAMETERS}))
def test_parameters_are_accepted_or_refused_naming_the_parameter(values):
    try:
        cfg = checked_config(values)
    except ConfigError as exc:
        names = [name for name, _, _ in PARAMETERS]
        assert any(str(exc).startswith(f"parameter '{n}': ") for n in names), str(exc)
        return
    assert isinstance(cfg, SimConfig)
    for name in ('real_time_factor', 'step', 'request_period', 'off_track_limit',
                 'lockstep_ack_timeout'):
        assert math.isfinite(getattr(cfg, name)) and getattr(cfg, name) > 0
    assert 1 <= cfg.physics_substeps <= 1000
    assert len(set(cfg.lockstep_participants)) == len(cfg.lockstep_participants)


@pytest.mark.unit
def test_parameter_defects_found_by_fuzzing():
    base = {name: default for name, default, _ in PARAMETERS}
    for name, value, problem in (
            ('lockstep_participants', None, None),          # [] in a params file: no type
            ('step', 1e300, "parameter 'step': must be between"),
            ('real_time_factor', 1e300, "parameter 'real_time_factor': must be between"),
            ('physics_substeps', 10 ** 9, "parameter 'physics_substeps': must be between"),
            ('lockstep_participants', ['agv', 'bad name'], 'is not a ROS node name'),
            ('results_file', '/proc/1/nope/r.json', "parameter 'results_file': cannot write"),
            ('scenario_file', 'a\x00b', "parameter 'scenario_file': contains a NUL")):
        values = {**base, name: value}
        if problem is None:
            assert checked_config(values).lockstep_participants == ()
        else:
            with pytest.raises(ConfigError, match=problem.replace('(', r'\(')):
                checked_config(values)


# --- /algorithm ----------------------------------------------------------------------------
@settings(FAST, max_examples=examples(10000))
@given(text=odd_text | st.text(alphabet=string.ascii_letters + ' \t\r\n', max_size=8)
       | st.sampled_from(['FCFS', 'EDF', 'edf', ' fcfs\n', 'FIFO', 'fifo', 'Edf', 'EDFX']))
def test_algorithm_values_are_exactly_fcfs_edf_or_fifo(text):
    value, problem = parse_algorithm(text)
    core = text.strip(' \t\r\n')
    ok = len(text) <= 16 and core.isascii() and core.upper() in ('FCFS', 'EDF', 'FIFO')
    if ok:
        assert problem is None and value == ('FCFS' if core.upper() == 'FIFO' else core.upper())
    else:
        assert value == '' and problem and len(problem) < 100


# --- recovery inputs: the DS checkpoint, the SS snapshot, the SS machine's queue ----------------
def package_msgs(max_id: int = 8) -> st.SearchStrategy:
    f = st.floats() | st.sampled_from([0.0, 575.0, 265.0, 1.0, -1.0])
    return st.builds(PackageRequest, id=st.integers(0, max_id) | st.just(2 ** 32 - 1),
                     house_number=st.integers(0, 4), location_x=f, location_y=f,
                     delivery_time=f, deadline=f, arrival_time=f)


@settings(FAST, max_examples=examples(2000))
@given(phase=st.sampled_from(['at_station', 'to_house', 'delivering', 'returning', '', 'x']),
       package=package_msgs(), waiting=package_msgs(), reported_at=st.floats(),
       numbers=st.tuples(*[st.integers(0, 2 ** 32 - 1)] * 4), announced=st.booleans())
def test_a_ds_checkpoint_is_loaded_exactly_or_refused(phase, package, waiting, reported_at,
                                                      numbers, announced):
    seq, reports, count, last = numbers
    msg = DeliveryStatus(phase=phase, package=package, waiting=waiting, announced=announced,
                         seq=seq, reports=reports, delivered_count=count,
                         last_delivered_id=last, reported_at=reported_at)
    try:
        s = state_from_status(msg)
    except ValueError as exc:
        assert str(exc)
        return
    for p in (s.package, s.waiting):
        assert p is None or (p.id and math.isfinite(p.delivery_time) and p.delivery_time >= 0)
    assert (s.package is None) == (s.phase in (dm.Phase.AT_STATION, dm.Phase.RETURNING))
    again = state_from_status(status_msg(s, 0.0))        # the round trip is exact
    assert again == s


@pytest.mark.graph
@settings(FAST, max_examples=examples(2000))
@given(pending=st.lists(package_msgs(), max_size=6),
       dispatched=st.lists(st.integers(1, 8), max_size=6), available=st.booleans())
def test_an_ss_snapshot_is_loaded_or_refused(pending, dispatched, available):
    """What the SS node's set_state service does with the message: convert, then load into
    the machine, which refuses (state unchanged) a snapshot no SS could have been in."""
    from apds_interfaces.msg import SchedulerState
    from apds_ros2.messages import snapshot_from_msg
    m = SchedulerMachine('FCFS')
    m.react(SsInputs(t=0.0, queue=[package_from_msg(PackageRequest(
        id=99, house_number=1, location_x=575.0, location_y=265.0, delivery_time=1.0,
        deadline=9.0))]))
    before = m.snapshot()
    ids = [p.id for p in pending]
    sane = (all(message_problem(p) is None for p in pending) and len(set(ids)) == len(ids)
            and not set(ids) & set(dispatched))
    try:
        m.load(snapshot_from_msg(SchedulerState(
            pending=pending, dispatched_ids=dispatched, agv_available=available)))
    except ValueError as exc:
        assert not sane and str(exc)
        assert m.snapshot() == before, 'a refused snapshot leaves the state as it was'
        return
    assert sane
    assert sorted(p.id for p in m.order) == sorted(ids)
    assert m.dispatched == set(dispatched) and m.agv_available == available


@settings(FAST, max_examples=examples(2000))
@given(steps=st.lists(st.tuples(st.none() | st.lists(package_msgs(12), max_size=6),
                                st.none() | st.booleans()), min_size=1, max_size=25),
       algorithm=st.sampled_from(['FCFS', 'EDF']))
def test_the_ss_never_selects_a_package_twice_nor_one_not_queued(steps, algorithm):
    """The SS node's input guard (message_problem) then the machine, as the node feeds it."""
    m = SchedulerMachine(algorithm)
    selected: list[int] = []
    queued: set[int] = set()            # the ids of the latest queue
    for k, (queue, available) in enumerate(steps):
        packages = None
        if queue is not None:
            packages = [package_from_msg(p) for p in queue if message_problem(p) is None]
            queued = {p.id for p in packages}
        out = m.react(SsInputs(t=0.1 * k, queue=packages, available=available))
        if out.selected is not None:
            p = out.selected
            assert p.id not in selected, 'selected twice'
            assert p.id in queued, 'selected a package the ECS queue does not hold'
            assert math.isfinite(p.location_x) and p.delivery_time >= 0
            selected.append(p.id)
        assert len(m.order) == out.pending
        assert not set(m.order.ids()) & m.dispatched


@pytest.mark.unit
def test_ds_selection_guard():
    """A selection is taken once: repeats of the package on board or kept, ones that left the
    queue, and unschedulable ones are ignored; at the station a refused selection makes the DS
    say "available" again, so that the SS does not wait for it. As the DS node does it: the
    message check, then the machine's offer."""
    from apds_ros2.track.geometry import default_track
    params = dm.DsParams()

    def offered(s: dm.DsState, msg: PackageRequest) -> tuple[dm.DsState, dm.Verdict | None]:
        if message_problem(msg) is not None:
            return s, None
        return dm.offer(s, package_from_msg(msg), params)
    good = PackageRequest(id=3, house_number=1, location_x=575.0, location_y=265.0,
                          delivery_time=1.0, deadline=100.0)
    s = dm.see_queue(dm.see_queue(dm.DsState(), frozenset({3})), frozenset())  # 3 left
    s, verdict = offered(s, good)
    assert verdict is dm.Verdict.GONE and not s.held and s.reannounce
    track = default_track()
    station = (track.pickup.x, track.pickup.y, 0.0)
    s, out = dm.react(replace(s, announced=True), dm.DsInputs(1.0, *station), track, params)
    assert out.available is True and not s.reannounce
    fresh = PackageRequest(id=4, house_number=1, location_x=575.0, location_y=265.0,
                           delivery_time=1.0, deadline=100.0)
    verdicts = []
    for _ in range(3):
        s, verdict = offered(s, fresh)
        verdicts.append(verdict)
    assert verdicts == [dm.Verdict.TAKEN, dm.Verdict.REPEAT, dm.Verdict.REPEAT]
    assert [p.id for p in s.held] == [4]
    bad = PackageRequest(id=5, house_number=1, location_x=math.nan, delivery_time=1.0)
    s, verdict = offered(s, bad)
    assert verdict is None and [p.id for p in s.held] == [4]
    s = dm.DsState(phase=dm.Phase.TO_HOUSE, package=package_from_msg(fresh))
    s, verdict = offered(s, fresh)                               # the package on board
    assert verdict is dm.Verdict.REPEAT and not s.held


@pytest.mark.graph
def test_a_flood_of_add_requests_between_steps_is_bounded(context):
    """In lockstep /addRequest waits for the next step; a flood while the world waits (for
    its members to join, say) is refused beyond MAX_PENDING_ADDS, each with a reason."""
    from apds_ros2.ecs.node import MAX_PENDING_ADDS, EcsSimNode
    sim = EcsSimNode(context=context)
    try:
        req = PackageRequest(house_number=1, delivery_time=1.0, deadline=100.0)
        for _ in range(MAX_PENDING_ADDS + 5):
            sim._on_add_request(req)
        assert len(sim._pending_adds) == MAX_PENDING_ADDS
        refused = [e for e in sim.world.events if e.kind == w.REFUSED]
        assert len(refused) == 5 and refused[0].topic == c.ADD_REQUEST
        assert 'wait for the next step' in refused[0].reason
    finally:
        sim.destroy_node()
