"""The SS machine works from the change in ids of each /request (scheduler/machine.py): it must
answer exactly as the naive machine that scans the whole queue (bench/bench_scheduler.py's
reference), on any sequence of messages; and the benchmark's smoke run."""

from __future__ import annotations

import importlib.util
import json
import math
import sys
from dataclasses import replace
from pathlib import Path
from types import ModuleType

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from kit.fuzz import examples

from apds_ros2 import constants as c
from apds_ros2.delivery.machine import Phase
from apds_ros2.package import Package, package_problem
from apds_ros2.scheduler.machine import DsView, SchedulerMachine, SsInputs, queue_change

pytestmark = pytest.mark.unit

ROOT = Path(__file__).resolve().parents[2]


def bench_module() -> ModuleType:
    """bench/bench_scheduler.py (a script, not a package module)."""
    name = 'bench_scheduler'
    if name not in sys.modules:
        spec = importlib.util.spec_from_file_location(name, ROOT / 'bench' / f'{name}.py')
        module = importlib.util.module_from_spec(spec)
        sys.modules[name] = module
        spec.loader.exec_module(module)
    return sys.modules[name]


def pkg(pid: int, deadline: float = 100.0, arrival_time: float = math.nan) -> Package:
    return Package(id=pid, house_number=1 + pid % 3, location_x=1.0, location_y=2.0,
                   delivery_time=1.0, deadline=deadline, arrival_time=arrival_time)


def test_queue_change_reads_new_and_gone_ids():
    change = queue_change({1, 2, 3}, [pkg(2), pkg(3), pkg(4), pkg(5)])
    assert (change.new, change.gone, change.repeated) == ({4, 5}, {1}, False)
    change = queue_change({1, 2}, [pkg(1), pkg(2), pkg(2)])
    assert (change.new, change.gone, change.repeated) == (set(), set(), True)
    assert queue_change({1, 2}, []).gone == {1, 2}


def test_a_package_added_in_the_middle_and_an_id_given_twice_arrive_in_queue_order():
    for m in (SchedulerMachine(c.FCFS), bench_module().NaiveMachine(c.FCFS)):
        m.react(SsInputs(t=1.0, queue=[pkg(1), pkg(5)]))
        out = m.react(SsInputs(t=2.0, queue=[pkg(1), pkg(3), pkg(4), pkg(3, 7.0), pkg(5)]))
        assert [(p.id, p.deadline) for p in out.arrived] == [(3, 100.0), (4, 100.0)]


DS_VIEWS = (None, DsView(phase=Phase.AT_STATION, announced=True),
            DsView(phase=Phase.AT_STATION), DsView(phase=Phase.TO_HOUSE, package_id=1),
            DsView(phase=Phase.AT_STATION, waiting_id=2, announced=True))

message = st.fixed_dictionaries({
    'add': st.lists(st.integers(1, 30), max_size=3),       # ids (again: a re-arrival)
    'at': st.sampled_from(('tail', 'front', 'middle')),   # where the ECS puts them
    'remove': st.lists(st.integers(0, 1000), max_size=3),  # positions
    'twice': st.booleans(),                                # one id given twice
    'broken': st.booleans(),                               # a package that cannot be scheduled
    'deadline': st.integers(0, 3),
    'seen': st.sampled_from(('same', 'copy', 'none')),     # as the node gives it, or not
    'queue': st.booleans(),                                # False: seen alone, or nothing
    'available': st.sampled_from((None, True, False)),
    'ds': st.integers(0, len(DS_VIEWS) - 1),
    'dt': st.sampled_from((0.1, 0.5, 1.0, 2.0)),
    'then': st.sampled_from(('react',) * 6 + ('observe', 'switch', 'activated')),
})


@pytest.mark.fuzz
@settings(max_examples=examples(300), deadline=None, database=None, derandomize=True)
@given(messages=st.lists(message, min_size=1, max_size=40),
       start=st.sampled_from(c.ALGORITHMS), resend_after=st.sampled_from((0.0, 1.0)))
def test_property_the_incremental_machine_answers_as_the_naive_one(messages, start,
                                                                   resend_after):
    """Random ECS queues (arrivals anywhere, withdrawals anywhere, re-arrivals with new
    content, repeated ids, broken packages), seen given as the same list, a copy or not at
    all, the DS's status, hand-overs, observations and activations: the same outputs, the
    same snapshots, the same state, message after message."""
    naive_cls = bench_module().NaiveMachine
    # One pair per algorithm, as the two SS nodes: a hand-over loads the other pair, whose
    # indexes still hold what it saw when it was last active.
    pairs = {alg: [SchedulerMachine(alg, resend_after=resend_after),
                   naive_cls(alg, resend_after=resend_after)] for alg in c.ALGORITHMS}
    machines = pairs[start]
    ecs: list[Package] = []
    t = 0.0
    for m in messages:
        t += m['dt']
        for pid in m['add']:
            ecs = [p for p in ecs if p.id != pid]
            p = pkg(pid, deadline=100.0 * m['deadline'])
            where = {'tail': len(ecs), 'front': 0, 'middle': len(ecs) // 2}[m['at']]
            ecs.insert(where, p)
        for i in m['remove']:
            if ecs:
                del ecs[i % len(ecs)]
        sent = list(ecs)
        if m['twice'] and sent:
            sent.append(replace(sent[0], deadline=sent[0].deadline + 1.0))
        if m['broken']:
            sent.append(pkg(31 + len(sent) % 3, deadline=math.nan))
        valid = [p for p in sent if package_problem(p) is None]
        queue = (sent if len(valid) == len(sent) else valid) if m['queue'] else None
        seen = {'same': sent, 'copy': list(sent), 'none': None}[m['seen']]
        inp = SsInputs(t=t, queue=queue, available=m['available'], ds=DS_VIEWS[m['ds']],
                       seen=seen)
        if m['then'] == 'observe':
            outs = [repr(x.observe(inp)) for x in machines]
        else:
            outs = [repr(x.react(inp)) for x in machines]
        assert outs[0] == outs[1], f'at t={t:.1f}'
        if m['then'] == 'switch':
            snap = machines[0].snapshot()
            machines = pairs[c.EDF if machines[0].algorithm == c.FCFS else c.FCFS]
            for x in machines:
                x.load(snap)
                x.activated()
        elif m['then'] == 'activated':
            for x in machines:
                x.activated()
        a, b = machines
        assert a.snapshot() == b.snapshot()
        assert (a.pending, a.mode, a.agv_available, a.sent_at) == (
            b.pending, b.mode, b.agv_available, b.sent_at)
        assert a.queued_dispatched == a.dispatched & {p.id for p in a.seen}


def test_the_recovery_reads_the_dispatched_package_still_queued_not_the_queue():
    """A lost selection is found among the dispatched packages still queued, with the content
    the latest queue gives it; the AGV is taken as available only once none is queued."""
    ss = SchedulerMachine(c.FCFS, resend_after=1.0)
    first = [pkg(1), pkg(2)]
    ss.react(SsInputs(t=1.0, queue=first, available=True, seen=first))
    assert ss.queued_dispatched == {1}
    later = [pkg(1, deadline=55.0), pkg(2), pkg(3)]
    idle = DsView(phase=Phase.AT_STATION, announced=True)
    out = ss.react(SsInputs(t=2.5, queue=later, seen=later, ds=idle))
    assert out.resent == pkg(1, deadline=55.0)
    after = [pkg(2), pkg(3)]                     # 1 delivered after all
    ss.react(SsInputs(t=3.0, queue=after, seen=after, ds=DsView(phase=Phase.RETURNING)))
    assert ss.queued_dispatched == set()
    assert ss.react(SsInputs(t=5.0, ds=idle)).assumed_available


# --- the benchmark's smoke run ------------------------------------------------------------
def test_bench_scheduler_quick_times_every_message_of_every_kind(tmp_path, capsys):
    bench = bench_module()
    assert bench.main(['--quick', '--out', str(tmp_path)]) == 0
    result = json.loads((tmp_path / 'scheduler.json').read_text())
    assert result['command'] == './apds bench scheduler --quick'
    timed = [r for r in result['runs'] if r['part'] != 'node parse']
    cells = {(r['algorithm'], r['n'], r['part'], r['message']) for r in timed}
    assert len(cells) == len(timed) == (len(c.ALGORITHMS) * len(bench.QUICK_SIZES)
                                        * len(bench.PARTS) * len(bench.KINDS))
    assert all(len(r['us']) == result['repeats'] == 5 for r in timed)
    assert all(v > 0 for r in timed if r['part'] != 'read' for v in r['us'])
    assert {f['figure'] for f in result['figures']} >= {
        f'SS FCFS, {k} at 1,000 waiting: machine / naive' for k in bench.KINDS}


def test_bench_scheduler_that_times_nothing_fails(tmp_path, capsys):
    assert bench_module().main(['--quick', '--repeats', '0', '--out', str(tmp_path)]) == 1
    assert 'timed nothing' in capsys.readouterr().err
    assert not (tmp_path / 'scheduler.json').exists()

