"""The optimum for N vehicles (apds_ros2/analysis/fleet_optimum.py): branch and bound equal to
brute force on seeded small instances, dispatch orders losing no optimum against every
assignment and per-vehicle sequence, never worse than the FCFS/EDF dispatchers, the
dispatcher non-clairvoyant, one vehicle, invalid input, and 100 jobs within the node limit."""

from __future__ import annotations

import itertools
import math
import random
from dataclasses import replace

import pytest

from apds_ros2.analysis import fleet_optimum as fo
from apds_ros2.analysis.fleet_optimum import FleetJob, FleetSchedule

pytestmark = pytest.mark.unit


def instance(rng: random.Random, n: int, m: int, spread: int, slack: int
             ) -> tuple[list[FleetJob], list[float]]:
    """Integer times (exact in floats); releases in 0..spread, deadlines r + to_drop + 0..slack."""
    jobs = []
    for i in range(n):
        r, t = rng.randint(0, spread), rng.randint(10, 60)
        jobs.append(FleetJob(id=i + 1, release=float(r), to_drop=float(t),
                             busy=float(t + rng.randint(0, 60)),
                             deadline=float(r + t + rng.randint(0, slack))))
    return jobs, [float(rng.randint(0, 30)) for _ in range(m)]


def small_instances(count: int, seed: int, max_n: int = 7):
    rng = random.Random(seed)
    for _ in range(count):
        n, m = rng.randint(1, max_n), rng.randint(1, 3)
        jobs, free_at = instance(rng, n, m, rng.choice((0, 60, 200)), rng.choice((0, 40, 150)))
        yield jobs, free_at, rng.choice((0.0, 2.0))


def check_valid(jobs: list[FleetJob], free_at: list[float], lag: float,
                s: FleetSchedule) -> None:
    """A feasible schedule with its objective: every job once, on a vehicle 1..m, picked up
    no sooner than its release and its vehicle's return (+ lag), dropped to_drop later."""
    by_id = {j.id: j for j in jobs}
    assert sorted(s.order) == sorted(by_id)
    assert set(s.vehicle) == set(s.pickup) == set(s.drop) == set(by_id)
    free = dict(enumerate(free_at, 1))
    for jid in sorted(by_id, key=lambda i: (s.vehicle[i], s.pickup[i])):
        j, v = by_id[jid], s.vehicle[jid]
        assert 1 <= v <= len(free_at)
        assert s.pickup[jid] >= max(free[v], j.release) + lag
        assert s.drop[jid] == s.pickup[jid] + j.to_drop
        free[v] = s.pickup[jid] + j.busy
    assert s.max_lateness == max(s.drop[i] - by_id[i].deadline for i in by_id)
    assert s.makespan == max(s.drop.values()) - min(j.release for j in jobs)


def every_schedule_optimum(jobs: list[FleetJob], free_at: list[float],
                           lag: float) -> tuple[float, float]:
    """The optimum over every assignment to vehicles and every sequence on each, each job
    as early as its vehicle allows (no dispatch order, no list rule)."""
    best = None
    m = len(free_at)
    for assign in itertools.product(range(m), repeat=len(jobs)):
        groups = [[j for j, a in zip(jobs, assign, strict=True) if a == v] for v in range(m)]
        for seqs in itertools.product(*(itertools.permutations(g) for g in groups)):
            drops = []
            for v, seq in enumerate(seqs):
                f = free_at[v]
                for j in seq:
                    p = max(f, j.release) + lag
                    drops.append((p + j.to_drop, j))
                    f = p + j.busy
            obj = (max(d - j.deadline for d, j in drops),
                   max(d for d, _ in drops) - min(j.release for j in jobs))
            if fo.better(obj, best):
                best = obj
    assert best is not None
    return best


def test_branch_and_bound_equals_brute_force():
    count = 0
    for jobs, free_at, lag in small_instances(40, seed=16):
        exact = fo.brute_force(jobs, free_at, lag)
        best = fo.branch_and_bound(jobs, free_at, lag)
        assert best.proven and exact.proven
        assert best.objective == exact.objective, (jobs, free_at, lag)
        check_valid(jobs, free_at, lag, best)
        assert best == replace(fo.list_schedule(jobs, best.order, free_at, lag), proven=True,
                               nodes=best.nodes, pruned=best.pruned, dominated=best.dominated)
        count += 1
    assert count >= 30


def test_dispatch_orders_lose_no_optimum():
    """The module docstring's argument, checked: the best list schedule is the best of all."""
    for jobs, free_at, lag in small_instances(20, seed=7, max_n=5):
        assert fo.brute_force(jobs, free_at, lag).objective == \
            every_schedule_optimum(jobs, free_at, lag), (jobs, free_at, lag)


def test_never_worse_than_the_dispatchers():
    rng = random.Random(3)
    for _ in range(30):
        jobs, free_at = instance(rng, rng.randint(5, 12), rng.randint(1, 4), 300, 80)
        best = fo.branch_and_bound(jobs, free_at, 1.0, node_limit=2_000)
        check_valid(jobs, free_at, 1.0, best)
        for policy in fo.POLICIES:
            s = fo.simulate_policy(jobs, policy, free_at, 1.0)
            check_valid(jobs, free_at, 1.0, s)
            assert not fo.better(s.objective, best.objective)
        worst_order = tuple(reversed(fo.policy_order(jobs, 'EDF')))
        given = fo.branch_and_bound(jobs, free_at, 1.0, incumbents=[worst_order], node_limit=1)
        assert not fo.better(fo.list_schedule(jobs, worst_order, free_at, 1.0).objective,
                             given.objective)


def test_the_dispatcher_is_not_clairvoyant():
    """EDF takes what is released when a vehicle is free; the sort would wait for job 2."""
    jobs = [FleetJob(1, 0.0, 10.0, 20.0, 100.0), FleetJob(2, 1.0, 10.0, 20.0, 12.0)]
    assert fo.policy_order(jobs, 'EDF') == (2, 1)
    edf = fo.simulate_policy(jobs, 'EDF', [0.0])
    assert edf.order == (1, 2)
    assert (edf.pickup, edf.drop) == ({1: 0.0, 2: 20.0}, {1: 10.0, 2: 30.0})
    best = fo.branch_and_bound(jobs, [0.0])
    assert best.order == (2, 1) and best.max_lateness == -1.0 and best.proven
    assert best.pickup == {2: 1.0, 1: 21.0}
    # Everything queued before the first vehicle is free: the dispatcher is the sort.
    rng = random.Random(5)
    jobs, _ = instance(rng, 8, 2, 20, 100)
    for policy in fo.POLICIES:
        s = fo.simulate_policy(jobs, policy, [25.0, 40.0])
        assert s.order == fo.policy_order(jobs, policy)
        assert s == fo.list_schedule(jobs, s.order, [25.0, 40.0])


def test_list_rule_and_ties():
    jobs = [FleetJob(i, 0.0, 5.0, 10.0, 50.0) for i in (1, 2, 3)]
    s = fo.list_schedule(jobs, (3, 1, 2), [4.0, 4.0], lag=1.0)
    assert s.vehicle == {3: 1, 1: 2, 2: 1}          # tie: the lowest number
    assert s.pickup == {3: 5.0, 1: 5.0, 2: 16.0}     # back at 15, + lag
    assert s.drop == {3: 10.0, 1: 10.0, 2: 21.0}
    assert (s.max_lateness, s.makespan) == (-29.0, 21.0)
    later = fo.list_schedule(jobs, (3, 1, 2), [4.0, 0.0])
    assert later.vehicle[3] == 2                     # the vehicle free earliest


def test_one_vehicle():
    rng = random.Random(11)
    for _ in range(10):
        jobs, _ = instance(rng, rng.randint(1, 6), 1, 150, 60)
        best = fo.branch_and_bound(jobs, [5.0], 2.0)
        check_valid(jobs, [5.0], 2.0, best)
        assert set(best.vehicle.values()) == {1}
        pickups = [best.pickup[i] for i in best.order]
        assert pickups == sorted(pickups)            # one vehicle: dispatch order = service
        assert best.objective == fo.brute_force(jobs, [5.0], 2.0).objective


@pytest.mark.parametrize(('jobs', 'free_at', 'lag', 'message'), [
    ([FleetJob(1, 0.0, 1.0, 2.0, 5.0)], [], 0.0, r'at least one vehicle \(m >= 1\)'),
    ([FleetJob(1, -1.0, 1.0, 2.0, 5.0)], [0.0], 0.0, 'job 1: release must be a finite time'),
    ([FleetJob(1, 0.0, -1.0, 2.0, 5.0)], [0.0], 0.0, 'job 1: to_drop must be'),
    ([FleetJob(1, 0.0, 1.0, 2.0, -5.0)], [0.0], 0.0, 'job 1: deadline must be'),
    ([FleetJob(1, 0.0, 1.0, math.nan, 5.0)], [0.0], 0.0, 'job 1: busy must be a finite'),
    ([FleetJob(1, 0.0, 1.0, 2.0, 5.0)], [0.0, -3.0], 0.0, 'free_at of vehicle 2'),
    ([FleetJob(1, 0.0, 1.0, 2.0, 5.0)], [0.0], -1.0, 'lag must be'),
    ([FleetJob(1, 0.0, 3.0, 2.0, 5.0)], [0.0], 0.0, r'job 1: busy 2.0 s < to_drop 3.0 s'),
    ([FleetJob(1, 0.0, 1.0, 2.0, 5.0), FleetJob(1, 1.0, 1.0, 2.0, 5.0)], [0.0], 0.0,
     'duplicate job id 1'),
    ([], [0.0], 0.0, 'no jobs'),
])
def test_invalid_input(jobs, free_at, lag, message):
    with pytest.raises(ValueError, match=message):
        fo.branch_and_bound(jobs, free_at, lag)
    with pytest.raises(ValueError, match=message):
        fo.brute_force(jobs, free_at, lag)
    with pytest.raises(ValueError, match=message):
        fo.simulate_policy(jobs, 'FCFS', free_at, lag)
    with pytest.raises(ValueError, match=message):
        fo.list_schedule(jobs, [j.id for j in jobs], free_at, lag)


def test_invalid_order_policy_and_limit():
    jobs = [FleetJob(1, 0.0, 1.0, 2.0, 5.0), FleetJob(2, 0.0, 1.0, 2.0, 5.0)]
    with pytest.raises(ValueError, match='not a permutation'):
        fo.list_schedule(jobs, (1, 1), [0.0])
    with pytest.raises(ValueError, match='not a permutation'):
        fo.branch_and_bound(jobs, [0.0], incumbents=[(1,)])
    with pytest.raises(ValueError, match="unknown policy 'SJF'"):
        fo.simulate_policy(jobs, 'SJF', [0.0])
    with pytest.raises(ValueError, match='node_limit'):
        fo.branch_and_bound(jobs, [0.0], node_limit=0)
    with pytest.raises(ValueError, match='at most 9 jobs'):
        fo.brute_force([FleetJob(i, 0.0, 1.0, 2.0, 5.0) for i in range(10)], [0.0])


@pytest.mark.parametrize(('m', 'spread', 'proven', 'nodes'), [
    (3, 500, False, 5_000),   # overloaded: the node limit ends the search, the best found kept
    (4, 3500, True, 382),     # lighter: proven after a search, better than FCFS and EDF
    (5, 2000, True, 668),
])
def test_hundred_jobs_within_the_node_limit(m, spread, proven, nodes):
    rng = random.Random(100 + m)
    jobs, free_at = instance(rng, 100, m, spread, 200)
    limit = 5_000
    best = fo.branch_and_bound(jobs, free_at, 1.0, node_limit=limit)
    assert (best.proven, best.nodes) == (proven, nodes)     # deterministic: counts, not time
    check_valid(jobs, free_at, 1.0, best)
    for policy in fo.POLICIES:
        s = fo.simulate_policy(jobs, policy, free_at, 1.0)
        assert fo.better(best.objective, s.objective) if proven \
            else not fo.better(s.objective, best.objective)


def test_example_runs(capsys):
    assert fo.main() == 0
    out = capsys.readouterr().out
    assert 'OPTIMAL' in out and 'proven optimal' in out
