"""The scheduling service (apds_ros2.scheduler.machine) and its orders (policies) without ROS:
idle/serving, arrival stamping, non-preemptive selection, FCFS and EDF orders (Table 1),
withdrawals, the FCFS <-> EDF hand-over, HeapOrder against NaiveScan."""

from __future__ import annotations

import itertools
import math
import random
from dataclasses import replace

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from kit.fuzz import examples

from apds_ros2 import constants as c
from apds_ros2.package import Package
from apds_ros2.scheduler.machine import DsView, SchedulerMachine, SsInputs, SsMode, SsSnapshot
from apds_ros2.scheduler.policies import KEYS, HeapOrder, edf_key, fcfs_key

pytestmark = pytest.mark.unit

FAST = settings(max_examples=examples(150), deadline=None, database=None, derandomize=True)


class NaiveScan(HeapOrder):
    """HeapOrder's contract by a linear scan per pop: the reference it is checked against."""

    def push(self, p: Package) -> None:
        if p.id in self._live:
            raise ValueError(f'package {p.id} is already waiting')
        self._live[p.id] = p

    def peek(self) -> Package | None:
        return min(self._live.values(), key=self._key) if self._live else None

    def pop(self) -> Package | None:
        p = self.peek()
        if p is not None:
            self.remove(p.id)
        return p


def pkg(pid: int, deadline: float = 100.0, house: int = 1, delivery_time: float = 1.0,
        arrival_time: float = math.nan) -> Package:
    return Package(id=pid, house_number=house, location_x=10.0 * house, location_y=5.0,
                   delivery_time=delivery_time, deadline=deadline, arrival_time=arrival_time)


@pytest.fixture(params=list(c.ALGORITHMS))
def ss(request) -> SchedulerMachine:
    return SchedulerMachine(request.param)


# --- Fig. 4: idle, pending, request ---------------------------------------------------------
def test_initial_state(ss):
    assert ss.mode is SsMode.IDLE
    assert ss.pending == 0
    assert ss.agv_available is False
    out = ss.react(SsInputs(t=0.0))
    assert out.selected is None
    assert out.pending == 0
    assert out.mode is SsMode.IDLE
    assert out.arrived == ()
    assert out.withdrawn == ()


def test_request_stamps_arrival_time_with_the_ticks_time(ss):
    out = ss.react(SsInputs(t=4.5, queue=[pkg(1, arrival_time=999.0), pkg(2)]))
    assert [p.id for p in out.arrived] == [1, 2]
    assert [p.arrival_time for p in out.arrived] == [4.5, 4.5]
    assert out.pending == 2
    assert out.selected is None
    assert out.mode is SsMode.IDLE
    # every other field is kept as it came
    assert replace(out.arrived[0], arrival_time=999.0) == pkg(1, arrival_time=999.0)
    snap = ss.snapshot()
    assert [p.arrival_time for p in snap.pending] == [4.5, 4.5]


def test_ids_already_known_are_not_added_again(ss):
    ss.react(SsInputs(t=1.0, queue=[pkg(1)]))
    out = ss.react(SsInputs(t=2.0, queue=[pkg(1, arrival_time=0.0), pkg(2)]))
    assert [p.id for p in out.arrived] == [2]
    assert out.pending == 2
    out = ss.react(SsInputs(t=3.0, queue=[pkg(1), pkg(2)]))
    assert out.arrived == ()
    assert out.pending == 2
    assert {p.id: p.arrival_time for p in ss.snapshot().pending} == {1: 1.0, 2: 2.0}


def test_duplicate_id_within_one_queue_is_added_once(ss):
    out = ss.react(SsInputs(t=1.0, queue=[pkg(7), pkg(7)]))
    assert [p.id for p in out.arrived] == [7]
    assert out.pending == 1


def test_dispatched_ids_still_in_the_queue_are_not_added_again(ss):
    ss.react(SsInputs(t=1.0, queue=[pkg(1)], available=True))
    out = ss.react(SsInputs(t=2.0, queue=[pkg(1)]))
    assert out.arrived == ()
    assert out.pending == 0
    out = ss.react(SsInputs(t=3.0, queue=[pkg(1)], available=True))
    assert out.selected is None, 'a dispatched package was selected again'


# --- non-preemptive selection ---------------------------------------------------------------
def test_no_selection_before_the_ds_reports_available(ss):
    for k in range(5):
        out = ss.react(SsInputs(t=float(k), queue=[pkg(1), pkg(2)]))
        assert out.selected is None
    out = ss.react(SsInputs(t=5.0, available=False))
    assert out.selected is None
    assert ss.pending == 2


def test_exactly_one_selection_per_availability(ss):
    ss.react(SsInputs(t=1.0, queue=[pkg(1), pkg(2), pkg(3)]))
    out = ss.react(SsInputs(t=2.0, available=True))
    assert out.selected is not None
    assert out.pending == 2
    assert ss.agv_available is False
    assert out.mode is SsMode.SERVING
    assert ss.mode is SsMode.SERVING
    selected = [out.selected.id]
    for k in range(3, 8):     # more requests and empty ticks do not select
        out = ss.react(SsInputs(t=float(k), queue=[pkg(1), pkg(2), pkg(3)]))
        assert out.selected is None
        out = ss.react(SsInputs(t=k + 0.5))
        assert out.selected is None
    out = ss.react(SsInputs(t=9.0, available=False))
    assert out.selected is None
    out = ss.react(SsInputs(t=10.0, available=True))
    selected.append(out.selected.id)
    out = ss.react(SsInputs(t=11.0, available=True))
    selected.append(out.selected.id)
    assert out.pending == 0
    assert sorted(selected) == [1, 2, 3]


def test_serving_to_idle_when_available_with_nothing_pending(ss):
    ss.react(SsInputs(t=1.0, queue=[pkg(1)]))
    out = ss.react(SsInputs(t=2.0, available=True))
    assert out.selected.id == 1
    assert out.mode is SsMode.SERVING
    out = ss.react(SsInputs(t=20.0, available=True))
    assert out.selected is None
    assert out.mode is SsMode.IDLE
    assert ss.agv_available is True
    # the AGV waits at the station: the next request is selected on arrival
    out = ss.react(SsInputs(t=25.0, queue=[pkg(1), pkg(2)]))
    assert out.selected.id == 2
    assert out.selected.arrival_time == 25.0
    assert out.mode is SsMode.SERVING
    assert ss.agv_available is False


def test_queue_and_availability_in_one_tick_consider_the_new_arrivals():
    ss = SchedulerMachine(c.EDF)
    ss.react(SsInputs(t=1.0, queue=[pkg(1, deadline=500)]))
    out = ss.react(SsInputs(t=2.0, queue=[pkg(1, deadline=500), pkg(2, deadline=50)],
                            available=True))
    assert out.selected.id == 2


def test_unknown_algorithm_raises():
    with pytest.raises(ValueError, match='unknown algorithm'):
        SchedulerMachine('SJF')
    with pytest.raises(ValueError):
        SchedulerMachine('fcfs')


# --- orders ----------------------------------------------------------------------------------
def drain(ss: SchedulerMachine, t: float = 1000.0) -> list[int]:
    ids = []
    while True:
        out = ss.react(SsInputs(t=t, available=True))
        if out.selected is None:
            return ids
        ids.append(out.selected.id)
        t += 1.0


def test_fcfs_order_is_arrival_order_ties_by_id():
    ss = SchedulerMachine(c.FCFS)
    ss.react(SsInputs(t=1.0, queue=[pkg(5, deadline=1), pkg(3, deadline=2)]))
    ss.react(SsInputs(t=2.0, queue=[pkg(5), pkg(3), pkg(1, deadline=0), pkg(9)]))
    ss.react(SsInputs(t=3.0, queue=[pkg(5), pkg(3), pkg(1), pkg(9), pkg(2)]))
    assert drain(ss) == [3, 5, 1, 9, 2]


def test_edf_order_is_deadline_then_arrival_then_id():
    ss = SchedulerMachine(c.EDF)
    ss.react(SsInputs(t=1.0, queue=[pkg(8, deadline=300), pkg(4, deadline=200)]))
    ss.react(SsInputs(t=2.0, queue=[pkg(8), pkg(4), pkg(2, deadline=200), pkg(6, deadline=50)]))
    ss.react(SsInputs(t=3.0, queue=[pkg(8), pkg(4), pkg(2), pkg(6), pkg(1, deadline=300),
                                    pkg(3, deadline=300)]))
    # 6 (50); 4 (200, t1) before 2 (200, t2); 8 (300, t1); 1 and 3 (300, t3) by id
    assert drain(ss) == [6, 4, 2, 8, 1, 3]


def test_keys():
    a = pkg(2, deadline=10, arrival_time=5)
    b = pkg(1, deadline=20, arrival_time=5)
    assert fcfs_key(b) < fcfs_key(a)
    assert edf_key(a) < edf_key(b)
    assert {c.FCFS: fcfs_key, c.EDF: edf_key} == KEYS


# Table 1 of the spec: (arrival, delivery time, house, deadline); ids 1..8 in table order.
TABLE_1 = [(2, 3, 3, 140), (3, 5, 2, 1005), (6, 1, 2, 250), (11, 6, 1, 700),
           (12, 2, 3, 900), (13, 1, 3, 1500), (20, 1, 2, 1500), (22, 2, 1, 5000)]


def run_table_1(algorithm: str, travel: float = 5.0) -> list[tuple[int, float, float]]:
    """Drive the SS with Table 1 at 1 s ticks and a fake DS/ECS: a package takes
    ``travel`` + its delivery time from selection until the AGV is available again.
    Returns (id, selection time, completion time) in selection order."""
    ss = SchedulerMachine(algorithm)
    requests = {i + 1: pkg(i + 1, deadline=d, house=h, delivery_time=dt)
                for i, (_, dt, h, d) in enumerate(TABLE_1)}
    arrivals = {i + 1: a for i, (a, *_) in enumerate(TABLE_1)}
    ecs_queue: list[Package] = []
    busy_until, on_board = 0.0, None
    log = []
    t = 0
    while len(log) < len(TABLE_1) and t < 1000:
        available = None
        for pid, a in arrivals.items():
            if a == t:
                ecs_queue.append(requests[pid])
        if on_board is not None and t >= busy_until:
            ecs_queue = [p for p in ecs_queue if p.id != on_board.id]   # delivered
            on_board = None
        if on_board is None:
            available = True
        out = ss.react(SsInputs(t=float(t), queue=list(ecs_queue), available=available))
        if out.selected is not None:
            assert out.selected.arrival_time == arrivals[out.selected.id]
            on_board = out.selected
            busy_until = t + travel + out.selected.delivery_time
            log.append((out.selected.id, float(t), busy_until))
        t += 1
    return log


def test_table_1_fcfs_order():
    log = run_table_1(c.FCFS)
    assert [pid for pid, *_ in log] == [1, 2, 3, 4, 5, 6, 7, 8]


def test_table_1_edf_order():
    log = run_table_1(c.EDF)
    # 1 alone at t=2; then 3 (250) before 2 (1005); 4 (700), 5 (900), 2 (1005);
    # 6 and 7 share 1500: arrival order; 8 (5000) last.
    assert [pid for pid, *_ in log] == [1, 3, 4, 5, 2, 6, 7, 8]
    # the decision points: at t=10 only 2 and 3 had arrived, at t=16 also 4, 5, 6
    assert log == [(1, 2.0, 10.0), (3, 10.0, 16.0), (4, 16.0, 27.0), (5, 27.0, 34.0),
                   (2, 34.0, 44.0), (6, 44.0, 50.0), (7, 50.0, 56.0), (8, 56.0, 63.0)]


def test_table_1_selections_only_when_available():
    for algorithm in c.ALGORITHMS:
        log = run_table_1(algorithm)
        for (_, _, done), (_, start, _) in itertools.pairwise(log):
            assert start >= done, f'{algorithm}: a selection preempted a delivery'


# --- withdrawals -------------------------------------------------------------------------------
def test_withdrawn_packages_are_dropped_and_reported(ss):
    ss.react(SsInputs(t=1.0, queue=[pkg(1), pkg(2), pkg(3)]))
    out = ss.react(SsInputs(t=2.0, queue=[pkg(1), pkg(3)]))
    assert out.withdrawn == (2,)
    assert out.pending == 2
    out = ss.react(SsInputs(t=3.0, queue=[pkg(1), pkg(3)]))
    assert out.withdrawn == ()
    out = ss.react(SsInputs(t=4.0, queue=[]))
    assert out.withdrawn == (1, 3)
    assert out.pending == 0
    assert ss.react(SsInputs(t=5.0, available=True)).selected is None


def test_withdrawn_package_is_never_selected(ss):
    ss.react(SsInputs(t=1.0, queue=[pkg(1, deadline=10), pkg(2, deadline=20)]))
    ss.react(SsInputs(t=2.0, queue=[pkg(2, deadline=20)]))
    assert drain(ss) == [2]


def test_a_dispatched_package_leaving_the_queue_is_not_a_withdrawal(ss):
    ss.react(SsInputs(t=1.0, queue=[pkg(1), pkg(2)], available=True))
    out = ss.react(SsInputs(t=2.0, queue=[pkg(2)]))      # 1 delivered
    assert out.withdrawn == ()
    assert out.pending == 1


def test_bug_withdrawn_then_requeued_package_is_ordered_by_its_stale_arrival():
    """BUG (policies.HeapOrder lazy removal): a package withdrawn from the ECS queue and seen
    again later is re-stamped with the later arrival time (``arrived`` says so), but its stale
    heap entry still carries the old key and surfaces first, so FCFS serves it ahead of a
    package that arrived before its re-arrival. NaiveScan gives the correct answer."""
    ss = SchedulerMachine(c.FCFS)
    ss.react(SsInputs(t=1.0, queue=[pkg(5)]))
    ss.react(SsInputs(t=2.0, queue=[pkg(6)]))                  # 5 withdrawn; 6 arrives at 2
    out = ss.react(SsInputs(t=3.0, queue=[pkg(6), pkg(5)]))    # 5 back, stamped 3
    assert [(p.id, p.arrival_time) for p in out.arrived] == [(5, 3.0)]
    assert drain(ss) == [6, 5], 'FCFS served 5 (arrival 3) before 6 (arrival 2)'


# --- hand-over FCFS <-> EDF ------------------------------------------------------------------
def test_snapshot_load_round_trip_fcfs_to_edf():
    fcfs = SchedulerMachine(c.FCFS)
    fcfs.react(SsInputs(t=1.0, queue=[pkg(1, deadline=900), pkg(2, deadline=100)]))
    out = fcfs.react(SsInputs(t=2.0, queue=[pkg(1), pkg(2), pkg(3, deadline=50)],
                              available=True))
    assert out.selected.id == 1
    fcfs.react(SsInputs(t=3.0, queue=[pkg(1), pkg(2), pkg(3), pkg(4, deadline=75)]))
    snap = fcfs.snapshot()
    assert [p.id for p in snap.pending] == [2, 3, 4]           # arrival order
    assert [p.arrival_time for p in snap.pending] == [1.0, 2.0, 3.0]
    assert snap.dispatched_ids == (1,)
    assert snap.agv_available is False

    edf = SchedulerMachine(c.EDF)
    edf.load(snap)
    assert edf.snapshot() == snap
    assert edf.pending == 3
    assert edf.mode is SsMode.SERVING
    # the ECS queue still lists 1 (on board): neither re-added nor re-stamped
    out = edf.react(SsInputs(t=4.0, queue=[pkg(1), pkg(2), pkg(3), pkg(4)]))
    assert out.arrived == ()
    assert out.selected is None
    assert drain(edf) == [3, 4, 2]


def test_snapshot_carries_availability():
    fcfs = SchedulerMachine(c.FCFS)
    fcfs.react(SsInputs(t=1.0, available=True))
    snap = fcfs.snapshot()
    assert snap == SsSnapshot(pending=(), dispatched_ids=(), agv_available=True)
    edf = SchedulerMachine(c.EDF)
    edf.load(snap)
    out = edf.react(SsInputs(t=2.0, queue=[pkg(9)]))
    assert out.selected.id == 9


def test_load_replaces_the_previous_state():
    edf = SchedulerMachine(c.EDF)
    edf.react(SsInputs(t=1.0, queue=[pkg(1), pkg(2)], available=True))
    edf.load(SsSnapshot(pending=(pkg(3, arrival_time=0.5),), dispatched_ids=(7,)))
    assert edf.pending == 1
    assert edf.dispatched == {7}
    assert edf.agv_available is False
    assert drain(edf) == [3]


ops = st.lists(st.one_of(
    st.tuples(st.just('request'), st.integers(0, 3), st.integers(0, 4)),  # n new, deadline
    st.tuples(st.just('withdraw'), st.integers(0, 10)),
    st.tuples(st.just('deliver')),      # the AGV drops its package: the ECS dequeues it
    st.tuples(st.just('return')),       # the AGV is back: the DS announces available once
    st.tuples(st.just('switch')),
    st.tuples(st.just('tick')),
), max_size=60)


@pytest.mark.fuzz
@FAST
@given(ops=ops, start=st.sampled_from(c.ALGORITHMS))
def test_property_switches_lose_nothing_and_select_nothing_twice(ops, start):
    """Random requests, withdrawals, deliveries, returns and FCFS<->EDF hand-overs against a
    fake ECS and DS (availability announced once per return, as the DS does): every package
    is selected at most once, only while the AGV is free, in its policy's order; none is lost,
    and the AGV is never left waiting at the station while packages are pending."""
    ss = SchedulerMachine(start)
    ecs: dict[int, Package] = {}
    next_id, t = 1, 0.0
    arrival: dict[int, float] = {}
    selected: list[int] = []
    withdrawn: set[int] = set()
    on_board: int | None = None       # the fake DS's package
    away = False                      # the AGV is out (delivered, not yet back)

    def react(**kw):
        nonlocal t, on_board
        t += 0.5
        before = {p.id: p for p in ss.snapshot().pending}
        out = ss.react(SsInputs(t=t, **kw))
        for p in out.arrived:
            assert p.id not in arrival
            arrival[p.id] = p.arrival_time
        withdrawn.update(out.withdrawn)
        if out.selected is not None:
            s = out.selected
            assert s.id not in selected, f'{s.id} selected twice'
            assert on_board is None and not away, f'{s.id} selected while the AGV was busy'
            assert s.arrival_time == arrival[s.id]
            candidates = [p for pid, p in before.items() if pid not in out.withdrawn]
            candidates += list(out.arrived)
            best = min(candidates, key=KEYS[ss.algorithm])
            assert s.id == best.id, f'{ss.algorithm} chose {s.id}, expected {best.id}'
            selected.append(s.id)
            on_board = s.id
        return out

    def come_back():
        nonlocal away
        away = False
        react(available=True)

    react(available=True)       # the DS's first announcement at the station
    for op in ops:
        kind = op[0]
        if kind == 'request':
            for _ in range(op[1]):
                ecs[next_id] = pkg(next_id, deadline=100.0 * op[2])
                next_id += 1
            react(queue=list(ecs.values()))
        elif kind == 'withdraw':
            waiting = [pid for pid in ecs if pid not in selected]
            if waiting:
                del ecs[waiting[op[1] % len(waiting)]]
            react(queue=list(ecs.values()))
        elif kind == 'deliver':
            if on_board is not None:
                del ecs[on_board]
                on_board, away = None, True
                react(queue=list(ecs.values()))
        elif kind == 'return':
            if away:
                come_back()
        elif kind == 'switch':
            other = c.EDF if ss.algorithm == c.FCFS else c.FCFS
            snap = ss.snapshot()
            ss = SchedulerMachine(other)
            ss.load(snap)
            assert ss.snapshot() == snap
        else:
            react()
    # Run the fake system to the end: deliver and come back while anything is selected.
    react(queue=list(ecs.values()))
    for _ in range(next_id + 1):
        if on_board is not None:
            del ecs[on_board]
            on_board, away = None, True
            react(queue=list(ecs.values()))
        if away:
            come_back()
        else:
            react()
    assert ss.pending == 0, 'packages left waiting while the AGV stood at the station'
    assert set(selected) | withdrawn == set(range(1, next_id))
    assert not set(selected) & withdrawn
    assert len(selected) == len(set(selected))


# --- HeapOrder against NaiveScan -------------------------------------------------------------
heap_ops = st.lists(st.one_of(
    st.tuples(st.just('push'), st.integers(1, 40), st.randoms(use_true_random=False)),
    st.tuples(st.just('remove'), st.integers(0, 10_000)),
    st.tuples(st.just('remove_unknown'), st.integers(10_000, 20_000)),
    st.tuples(st.just('purge'), st.integers(1, 4)),     # remove all but every k-th
    st.tuples(st.just('pop')),
    st.tuples(st.just('peek')),
), min_size=1, max_size=120)


@pytest.mark.fuzz
@FAST
@given(ops=heap_ops, algorithm=st.sampled_from(c.ALGORITHMS))
def test_heap_order_agrees_with_naive_scan(ops, algorithm):
    """Same answers for push/remove/pop/peek with fresh ids (many ties, many removals, so the
    lazy entries and the rebuild above 64 stale entries are exercised)."""
    key = KEYS[algorithm]
    heap, naive = HeapOrder(key), NaiveScan(key)
    next_id = 1
    for op in ops:
        if op[0] == 'push':
            for _ in range(op[1]):       # small key ranges: many ties
                p = pkg(next_id, deadline=float(op[2].randint(0, 5)),
                        arrival_time=float(op[2].randint(0, 5)))
                next_id += 1
                heap.push(p)
                naive.push(p)
        elif op[0] in ('remove', 'remove_unknown'):
            live = sorted(naive.ids())
            pid = live[op[1] % len(live)] if live and op[0] == 'remove' else op[1]
            heap.remove(pid)
            naive.remove(pid)
            assert pid not in heap
        elif op[0] == 'purge':
            for i, pid in enumerate(sorted(naive.ids())):
                if i % (op[1] + 1):
                    heap.remove(pid)
                    naive.remove(pid)
        elif op[0] == 'pop':
            assert heap.pop() == naive.pop()
        else:
            assert heap.peek() == naive.peek()
        assert len(heap) == len(naive)
        assert sorted(heap.ids()) == sorted(naive.ids())
    assert list(heap) == list(naive)
    drained = []
    while (p := heap.pop()) is not None:
        assert p == naive.pop()
        drained.append(p)
    assert naive.pop() is None
    assert drained == sorted(drained, key=key)


@pytest.mark.parametrize('cls', [HeapOrder, NaiveScan])
def test_lazy_removal(cls):
    order = cls(fcfs_key)
    rng = random.Random(7)
    arrivals = list(range(1, 201))
    rng.shuffle(arrivals)                  # key order unrelated to insertion order
    for pid, a in enumerate(arrivals, start=1):
        order.push(pkg(pid, arrival_time=float(a)))
    keep = {pid for pid, a in enumerate(arrivals, start=1) if a % 10 == 0}
    for pid in range(1, 201):
        if pid not in keep:
            order.remove(pid)               # 180 stale entries: the heap is rebuilt
    order.remove(999)                       # unknown: no-op
    order.remove(next(iter(set(range(1, 201)) - keep)))   # twice: no-op
    assert len(order) == 20
    assert set(order.ids()) == keep
    assert all(pid in order for pid in keep)
    assert not any(pid in order for pid in set(range(1, 201)) - keep)
    expected = sorted(keep, key=lambda pid: arrivals[pid - 1])
    assert [p.id for p in order] == expected
    assert order.peek().id == expected[0]
    popped = [order.pop().id for _ in range(10)]
    assert popped == expected[:10]
    for pid in expected[10:15]:
        order.remove(pid)
    assert [order.pop().id for _ in range(5)] == expected[15:]
    assert order.pop() is None
    assert order.peek() is None
    assert len(order) == 0


@pytest.mark.parametrize('cls', [HeapOrder, NaiveScan])
def test_push_of_a_waiting_id_raises(cls):
    order = cls(edf_key)
    order.push(pkg(1))
    with pytest.raises(ValueError):
        order.push(pkg(1, deadline=5))
    order.pop()
    order.push(pkg(1, deadline=5))      # after it left, the id may come again
    assert order.peek().deadline == 5


def test_bug_heap_repush_after_remove_uses_the_stale_key():
    """BUG (policies.HeapOrder): remove() leaves the old heap entry behind and push() of the
    same id adds a second one; pop() follows whichever surfaces first, so a re-pushed package
    is ordered by its *old* key. NaiveScan (the reference) orders it by its new key."""
    naive, heap = NaiveScan(fcfs_key), HeapOrder(fcfs_key)
    for order in (naive, heap):
        order.push(pkg(5, arrival_time=1.0))
        order.push(pkg(6, arrival_time=5.0))
        order.remove(5)
        order.push(pkg(5, arrival_time=10.0))
    assert [naive.pop().id, naive.pop().id] == [6, 5]
    assert [heap.pop().id, heap.pop().id] == [6, 5]


# --- recovery: the DS's status and the latest queue seen ------------------------------------
AT_STATION = DsView(phase='at_station', announced=True)


def dispatched_one(ss: SchedulerMachine, t: float = 1.0) -> Package:
    """Package 1 queued and selected at ``t``; the DS idle at the station."""
    ss.react(SsInputs(t=t, queue=[pkg(1)], available=True, ds=AT_STATION, seen=[pkg(1)]))
    assert 1 in ss.dispatched and not ss.agv_available
    return pkg(1)


def test_a_selection_the_ds_never_took_is_sent_again_after_resend_after(ss):
    dispatched_one(ss, t=1.0)
    assert ss.react(SsInputs(t=1.5, queue=[pkg(1)], seen=[pkg(1)])).resent is None
    out = ss.react(SsInputs(t=2.0, queue=[pkg(1)], seen=[pkg(1)]))
    assert out.resent == pkg(1) and out.selected is None
    assert ss.sent_at[1] == 2.0          # the clock starts again
    assert ss.react(SsInputs(t=2.5)).resent is None
    assert ss.react(SsInputs(t=3.0)).resent == pkg(1)


def test_no_resend_while_the_ds_is_away_or_keeps_a_selection(ss):
    dispatched_one(ss)
    for view in (DsView(phase='to_house', package_id=1), DsView(phase='at_station', waiting_id=1),
                 DsView(phase='returning')):
        assert ss.react(SsInputs(t=9.0, ds=view)).resent is None


def test_no_resend_of_a_package_no_longer_queued_nor_of_an_unschedulable_one(ss):
    dispatched_one(ss)
    assert ss.react(SsInputs(t=5.0, seen=[pkg(2)])).resent is None
    broken = replace(pkg(1), location_x=math.nan)
    assert ss.react(SsInputs(t=6.0, seen=[broken])).resent is None


def test_a_resend_is_the_ticks_selection_the_next_waits(ss):
    """Sending package 1 again takes the tick: package 2, waiting, is not selected with it,
    even with the AGV said available."""
    dispatched_one(ss)
    out = ss.react(SsInputs(t=2.0, queue=[pkg(1), pkg(2)], available=True,
                            seen=[pkg(1), pkg(2)]))
    assert out.resent == pkg(1) and out.selected is None and out.pending == 1
    assert not ss.agv_available


def test_a_package_dispatched_before_activation_counts_as_sent_at_activation(ss):
    ss.load(SsSnapshot(pending=(), dispatched_ids=(1,), agv_available=False))
    ss.activated()
    assert ss.react(SsInputs(t=50.0, ds=AT_STATION, seen=[pkg(1)])).resent is None
    assert ss.active_since == 50.0
    assert ss.react(SsInputs(t=50.9)).resent is None
    assert ss.react(SsInputs(t=51.0)).resent == pkg(1)


def test_availability_is_assumed_when_the_ds_waits_and_nothing_dispatched_is_queued(ss):
    ss.load(SsSnapshot(pending=(pkg(2, arrival_time=3.0),), dispatched_ids=(1,),
                       agv_available=False))
    ss.activated()
    out = ss.react(SsInputs(t=10.0, ds=AT_STATION, seen=[pkg(2)]))
    assert not out.assumed_available and out.selected is None
    out = ss.react(SsInputs(t=11.0))
    assert out.assumed_available and out.selected.id == 2


def test_availability_is_not_assumed_before_the_ds_has_said_so_or_when_told(ss):
    ss.load(SsSnapshot(pending=(), dispatched_ids=(1,), agv_available=False))
    ss.activated()
    quiet = DsView(phase='at_station', announced=False)
    assert not ss.react(SsInputs(t=10.0, ds=quiet)).assumed_available
    assert not ss.react(SsInputs(t=20.0)).assumed_available
    out = ss.react(SsInputs(t=21.0, ds=AT_STATION, available=False))
    assert not out.assumed_available and not ss.agv_available     # the DS's word wins


def test_without_the_recovery_inputs_the_machine_is_the_composition_one(ss):
    """The offline composition gives neither input: nothing is ever re-sent or assumed."""
    out = ss.react(SsInputs(t=0.0, queue=[pkg(1)], available=True))
    assert out.selected.id == 1
    for k in range(1, 100):
        out = ss.react(SsInputs(t=0.1 * k, queue=[pkg(1)]))
        assert out.resent is None and not out.assumed_available and out.selected is None


def test_nothing_to_do_is_said_so(ss):
    out = ss.react(SsInputs(t=0.0))
    assert not out.reacted
    assert ss.react(SsInputs(t=0.1, queue=[])).reacted


def test_a_snapshot_no_ss_could_hold_is_refused_and_the_state_kept(ss):
    ss.react(SsInputs(t=0.0, queue=[pkg(5)]))
    before = ss.snapshot()
    for snap in (SsSnapshot(pending=(pkg(1), pkg(1))),
                 SsSnapshot(pending=(pkg(2),), dispatched_ids=(2,)),
                 SsSnapshot(pending=(replace(pkg(3), deadline=math.inf),))):
        with pytest.raises(ValueError):
            ss.load(snap)
        assert ss.snapshot() == before
