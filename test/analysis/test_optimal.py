"""The service model (apds_ros2/analysis/service.py) and the optimum (optimal.py): the
one composition (apds_ros2/system/composition.py) against run_offline, the one-step links,
both models against the simulated Table 1, the exact model and the optimum with the tracker,
branch and bound against brute force, never worse than FCFS/EDF, and Jackson's rule where the
model meets its assumptions."""

from __future__ import annotations

import random

import pytest

from apds_ros2 import constants as c
from apds_ros2.analysis import calibration as cal
from apds_ros2.analysis import optimal as op
from apds_ros2.analysis import service as sv
from apds_ros2.delivery.machine import DsParams
from apds_ros2.ecs.world import results_json
from apds_ros2.package import Package
from apds_ros2.scheduler.machine import SsInputs
from apds_ros2.system.composition import Composition
from apds_ros2.system.offline import OfflineOptions, results_equal, run_offline
from apds_ros2.track.geometry import CCW, CW

# docs/scheduling.md: the exact model reproduces every simulated drop-off of Table 1 to the
# tick; the table model's largest residuals are what docs/scheduling.md states (its legs
# scatter by several seconds each and add up: FCFS's fourth leg came back from house 1 in
# 57.0 s against the calibration's mean of 75.1 s, sd 8.8 s).
POSE_TOLERANCE_S = 0.2
TABLE_RESIDUAL_S = {c.FCFS: 28.0, c.EDF: 8.5}


@pytest.fixture(scope='module')
def table1() -> dict[str, dict]:
    return sv.table1_results()


@pytest.fixture(scope='module')
def table1_compositions() -> dict[str, Composition]:
    comps = {}
    for alg in c.ALGORITHMS:
        comp = Composition(OfflineOptions(algorithm=alg))
        comp.run()
        comps[alg] = comp
    return comps


def random_jobs(rng: random.Random, n: int, window: int = 200, at_zero: bool = False,
                slack: tuple[int, int] = (50, 600)) -> list[sv.Job]:
    jobs = []
    for i in range(n):
        release = 0.0 if at_zero else float(rng.randint(0, window))
        jobs.append(sv.Job(id=i + 1, house=rng.choice((1, 2, 3)), release=release,
                           deadline=release + rng.randint(*slack),
                           delivery_time=float(rng.randint(1, 6))))
    return jobs


def same_objective(a: op.Solution, b: op.Solution) -> bool:
    return (abs(a.max_lateness - b.max_lateness) <= 1e-6
            and abs(a.timeline.latest_drop - b.timeline.latest_drop) <= 1e-6)


# --- the composition and the links -----------------------------------------------------------
@pytest.mark.system
def test_composition_reproduces_run_offline(table1, table1_compositions):
    for alg in c.ALGORITHMS:
        assert results_equal(table1_compositions[alg].results(), table1[alg]), alg
        assert results_json(table1_compositions[alg].results()) == results_json(table1[alg])


@pytest.mark.system
def test_leg_records_show_the_one_step_links_and_the_ds_rule_s_directions(
        table1_compositions):
    direction, back = sv.rule_directions()
    for comp in table1_compositions.values():
        records = cal.leg_records(comp)
        assert len(records) == 8
        for r in records:
            assert r.pickup_lag == 0.0          # pickup = max(avail + 0.2, arrival + 0.1)
            assert r.way == direction[(r.side, r.house)]
            if r.back is not None:
                assert r.back_way == back[(r.way, r.house)]
        assert records[0].side == sv.START and records[0].waited is False


@pytest.mark.unit
def test_fixed_order_scheduler_waits_for_the_next_in_its_order():
    ss = sv.FixedOrderScheduler(c.FCFS, sequence=(2, 1))
    p1 = Package(1, 1, 0, 0, 1.0, 100.0, 0.0)
    p2 = Package(2, 2, 0, 0, 1.0, 50.0, 0.0)
    assert ss.react(SsInputs(t=0.1, queue=[p1], available=True)).selected is None
    out = ss.react(SsInputs(t=0.2, queue=[p1, p2]))
    assert out.selected.id == 2
    assert ss.react(SsInputs(t=0.3, available=True)).selected.id == 1


@pytest.mark.system
def test_replaying_a_simulated_order_reproduces_the_run(table1):
    edf = table1[c.EDF]
    replay = sv.simulate_order(sv.simulated_order(edf), OfflineOptions(algorithm=c.FCFS))
    drops = {p['id']: p['dropped_off'] for p in edf['packages']}
    assert {p['id']: p['dropped_off'] for p in replay['packages']} == drops


@pytest.mark.system
def test_jobs_from_the_scenario_are_the_ecs_packages(table1):
    assert sv.jobs_from_scenario('') == sv.jobs_from_results(table1[c.FCFS])
    jobs = sv.jobs_from_scenario({'end': {'max_time': 10}, 'requests': [
        {'at': 5, 'delivery_time': 1, 'house': 1, 'deadline': 9},
        {'at': 0.05, 'delivery_time': 2, 'house': 2, 'deadline': 9}]})
    assert [(j.id, j.house, j.release) for j in jobs] == [(1, 2, 0.1), (2, 1, 5.0)]


@pytest.mark.unit
def test_ticks():
    assert sv.tick_of(2) == 20 and sv.tick_of(2.05) == 21 and sv.tick_of(0) == 0
    assert [sv.wait_ticks(d) for d in (0, 0.1, 1, 6, 1.25)] == [1, 1, 10, 60, 13]


# --- the models against the simulator -------------------------------------------------------
@pytest.mark.system
def test_pose_model_reproduces_table1(table1):
    model = sv.PoseModel()
    for alg in c.ALGORITHMS:
        r = sv.residuals(model, table1[alg])
        assert r['max_abs_drop_residual'] <= POSE_TOLERANCE_S, (alg, r)
        assert abs(r['max_lateness_predicted'] - r['max_lateness_simulated']) <= 1e-6
        assert abs(r['makespan_predicted'] - r['makespan_simulated']) <= 1e-6
        for row in r['packages']:
            assert abs(row['pickup_predicted'] - row['pickup_simulated']) <= 1e-6
    assert model.legs_run == 14   # FCFS: 8 legs; EDF shares its first two houses (3, 2)


# --- the tracker: the exact model and the optimum take the options' controller -------------
TRACKER = OfflineOptions(controller='tracker')


@pytest.mark.system
def test_pose_model_with_the_tracker_has_the_trackers_legs():
    """The tracker's legs are not the spec AGV's (it drives the centreline, much faster): its
    exact model reproduces the tracker's Table 1 runs to the tick, the spec's misses by
    minutes, and a fixed-order replay under the tracker options is the tracker's run."""
    runs = sv.table1_results(TRACKER)
    tracker, spec = sv.PoseModel(TRACKER), sv.PoseModel()
    assert (tracker.controller, spec.controller) == ('tracker', 'spec')
    for alg in c.ALGORITHMS:
        r = sv.residuals(tracker, runs[alg])
        assert r['max_abs_drop_residual'] <= POSE_TOLERANCE_S, (alg, r)
        assert abs(r['makespan_predicted'] - r['makespan_simulated']) <= 1e-6
        assert sv.residuals(spec, runs[alg])['max_abs_drop_residual'] > 60.0, alg
    first = sv.Job(1, 3, 0.0, 100.0, 1.0)
    assert tracker.leg((), first, 0.0)[0] != spec.leg((), first, 0.0)[0]
    edf = runs[c.EDF]
    replay = sv.simulate_order(sv.simulated_order(edf),
                               OfflineOptions(algorithm=c.FCFS, controller='tracker'))
    assert ({p['id']: p['dropped_off'] for p in replay['packages']}
            == {p['id']: p['dropped_off'] for p in edf['packages']})


@pytest.mark.system
def test_the_trackers_optimum_is_computed_and_replayed_with_the_tracker():
    """What ``./apds demo --controller tracker`` reports (report.build.optimal_comparison ->
    compare with the run's options): every schedule's prediction on the exact model is
    what its replay under the tracker gives."""
    scenario = {'name': 'three', 'end': {'all_delivered': True, 'max_time': 2000},
                'requests': [{'at': 0, 'house': 1, 'delivery_time': 2, 'deadline': 150},
                             {'at': 5, 'house': 3, 'delivery_time': 1, 'deadline': 60},
                             {'at': 10, 'house': 2, 'delivery_time': 3, 'deadline': 90}]}
    options = OfflineOptions(scenario=scenario, controller='tracker')
    runs = {alg: run_offline(OfflineOptions(scenario=scenario, controller='tracker',
                                            algorithm=alg)) for alg in c.ALGORITHMS}
    result = op.compare(runs, options=options)
    for name in (c.FCFS, c.EDF, op.OPTIMAL):
        predicted, simulated = result[name]['predicted'], result[name]['simulated']
        for metric in ('max_lateness', 'makespan'):
            assert abs(predicted[metric] - simulated[metric]) <= 1e-6, (name, result[name])
    assert result[op.OPTIMAL]['simulated']['max_lateness'] < runs[c.FCFS]['max_lateness']


@pytest.mark.system
def test_table_model_reproduces_table1_to_its_stated_residuals(table1):
    model = sv.calibrated_model()
    for alg in c.ALGORITHMS:
        r = sv.residuals(model, table1[alg])
        assert round(r['max_abs_drop_residual'], 1) == TABLE_RESIDUAL_S[alg], (alg, r)
        assert r['packages'][0]['drop_residual'] == 0.0   # the first leg, from the start pose


@pytest.mark.unit
def test_table_model_knows_the_ways_round():
    m = sv.calibrated_model()
    # Houses 2 and 3 are near the station: to them and back always the shorter way, turning
    # around where need be. House 1 is nearly opposite the station: the AGV goes on the way
    # it faces, to it and back (a turn-around costs more than the ~76 ft it would save).
    assert m.direction[(sv.START, 2)] == CCW and m.direction[(sv.START, 3)] == CW
    assert m.return_direction[(CCW, 2)] == CW and m.return_direction[(CW, 3)] == CCW
    for side in (CCW, CW):
        assert m.direction[(side, 2)] == CCW and m.direction[(side, 3)] == CW
        assert m.direction[(side, 1)] == side and m.return_direction[(side, 1)] == side
    assert m.direction[(sv.START, 1)] == CCW      # the start heading is CCW
    # The old rule takes the shorter way by distance alone: from where the AGV stops, 45 ft
    # short of the station or the house, that is always behind it for house 1.
    old, old_back = sv.rule_directions(DsParams(direction_rule='shorter_way'))
    for side in (CCW, CW):
        assert old[(side, 1)] == -side and old_back[(side, 1)] == -side
    assert old[(sv.START, 1)] == CW


# --- branch and bound -----------------------------------------------------------------------
@pytest.mark.fuzz
def test_branch_and_bound_equals_brute_force():
    rng = random.Random(20240501)
    models = [sv.calibrated_model(), sv.calibrated_model().uniform()]
    checked = 0
    for k in range(300):
        n = 7 if k % 20 == 0 else rng.randint(1, 6)
        jobs = random_jobs(rng, n, at_zero=k % 5 == 0,
                           slack=(50, 600) if k % 3 else (20, 150))
        model = models[k % 2]
        bb = op.branch_and_bound(model, jobs)
        bf = op.brute_force(model, jobs)
        assert same_objective(bb, bf), (jobs, bb.as_dict(), bf.as_dict())
        assert sorted(bb.order) == sorted(j.id for j in jobs)
        checked += 1
    assert checked == 300


@pytest.mark.fuzz
def test_branch_and_bound_equals_brute_force_on_the_exact_model():
    """Houses 2 and 3 only, three packages: the 14 legs are shared by every instance."""
    rng = random.Random(99)
    model = sv.PoseModel()
    for _ in range(25):
        jobs = [sv.Job(j.id, 2 + j.house % 2, j.release, j.deadline, j.delivery_time)
                for j in random_jobs(rng, 3, window=120, slack=(30, 200))]
        bb = op.branch_and_bound(model, jobs)
        bf = op.brute_force(model, jobs)
        assert same_objective(bb, bf), (jobs, bb.as_dict(), bf.as_dict())
    assert model.legs_run <= 14


@pytest.mark.unit
def test_branch_and_bound_never_worse_than_fcfs_or_edf():
    rng = random.Random(7)
    model = sv.calibrated_model()
    for k in range(60):
        jobs = random_jobs(rng, 5 + k % 5)
        best = op.branch_and_bound(model, jobs)
        assert sorted(best.order) == sorted(j.id for j in jobs)
        for alg in op.POLICIES:
            policy = op.evaluate(model, jobs, op.dispatch(model, jobs, alg))
            assert not op.better((policy.max_lateness, policy.timeline.latest_drop),
                                 (best.max_lateness, best.timeline.latest_drop))


@pytest.mark.unit
def test_the_search_prunes():
    rng = random.Random(3)
    jobs = random_jobs(rng, 9, slack=(30, 300))
    best = op.branch_and_bound(sv.calibrated_model(), jobs)
    assert best.nodes < 40_000 and best.pruned + best.dominated > 0


def equal_back(model: sv.TableModel) -> sv.TableModel:
    """``model.uniform()`` with every back time the same (Jackson's rule's assumptions)."""
    u = model.uniform()
    return sv.TableModel(out=u.out, back=dict.fromkeys(u.back, 40.0), direction=u.direction,
                         return_direction=u.return_direction, name='equal-back')


@pytest.mark.unit
def test_jackson_edf_is_optimal_for_max_lateness_when_all_released_at_zero():
    """With service independent of the sequence and the same return time for every house,
    1||Lmax: EDF (earliest due date) is optimal. With a return time b_h per house it is
    EDD on d_j + b_h that is (the drop-off comes b_h before the AGV is free again)."""
    rng = random.Random(11)
    equal, uniform = equal_back(sv.calibrated_model()), sv.calibrated_model().uniform()
    for _ in range(150):
        jobs = random_jobs(rng, rng.randint(2, 7), at_zero=True, slack=(20, 400))
        best = op.branch_and_bound(equal, jobs)
        edf = op.evaluate(equal, jobs, op.dispatch(equal, jobs, c.EDF))
        assert abs(edf.max_lateness - best.max_lateness) <= 1e-6
        best_u = op.branch_and_bound(uniform, jobs)
        shifted = sorted(jobs, key=lambda j: (j.deadline + uniform.back[
            (uniform.direction[(sv.START, j.house)], j.house)], j.id))
        edd = op.evaluate(uniform, jobs, [j.id for j in shifted])
        assert abs(edd.max_lateness - best_u.max_lateness) <= 1e-6


@pytest.mark.unit
def test_jackson_can_fail_under_the_calibrated_model():
    """The real service depends on the sequence (turn-arounds) and on the house (return
    time), so plain EDF is not always optimal even with every package at t = 0."""
    rng = random.Random(5)
    model = sv.calibrated_model()
    worse = 0
    for _ in range(200):
        jobs = random_jobs(rng, 6, at_zero=True, slack=(20, 400))
        best = op.branch_and_bound(model, jobs)
        edf = op.evaluate(model, jobs, op.dispatch(model, jobs, c.EDF))
        assert edf.max_lateness >= best.max_lateness - 1e-6
        worse += edf.max_lateness > best.max_lateness + 1e-6
    assert worse > 0


# --- compare ----------------------------------------------------------------------------------
@pytest.mark.system
def test_compare_table1_with_the_table_model(table1):
    result = op.compare(table1, sv.calibrated_model())
    assert set(result) >= {c.FCFS, c.EDF, op.OPTIMAL}
    assert result[c.FCFS]['order'] == list(range(1, 9))
    assert result[c.EDF]['order'] == [1, 3, 4, 5, 2, 6, 7, 8]
    for alg in (c.FCFS, c.EDF):
        gap = result[alg]['gap_to_optimal']
        assert gap['predicted']['max_lateness'] >= 0
        assert 'simulated' in gap
        assert result[alg]['simulated']['max_lateness'] == table1[alg]['max_lateness']
    opt = result[op.OPTIMAL]
    assert len(opt['packages']) == 8 and all(p['drop_simulated'] for p in opt['packages'])
    assert opt['predicted']['max_lateness'] <= result[c.EDF]['predicted']['max_lateness']


@pytest.mark.system
def test_compare_refuses_different_workloads(table1):
    other = run_offline(OfflineOptions(scenario={
        'name': 'one', 'end': {'all_delivered': True, 'max_time': 500},
        'requests': [{'at': 1, 'delivery_time': 1, 'house': 2, 'deadline': 100}]}))
    with pytest.raises(ValueError, match='same workload'):
        op.compare({c.FCFS: table1[c.FCFS], c.EDF: other}, sv.calibrated_model(),
                   replay=False)
