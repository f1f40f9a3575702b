"""The many-workload experiment (apds_ros2/analysis/experiment.py) and the epsilon measurement
(epsilon.py): a tiny experiment runs, is deterministic for its seed whatever --jobs, and its
numbers are the simulator's; eps1 = eps2 switches more than the spec's 7/10 ft."""

from __future__ import annotations

import json

import pytest

from apds_ros2 import constants as c
from apds_ros2.agv.machine import AgvParams
from apds_ros2.analysis import epsilon as eps
from apds_ros2.analysis import experiment as ex
from apds_ros2.analysis import optimal as op
from apds_ros2.analysis import service as sv
from apds_ros2.system.composition import Composition
from apds_ros2.system.offline import OfflineOptions, run_offline
from apds_ros2.tools import epsilon as eps_cli
from apds_ros2.tools import experiment as ex_cli
from apds_ros2.tools.options import CommandLineError

TINY = ex.Settings(workloads=3, packages=4, seed=5, model='table')


@pytest.fixture(scope='module')
def tiny(tmp_path_factory) -> tuple[dict, dict]:
    out = tmp_path_factory.mktemp('experiment')
    code = ex_cli.main(['--workloads', '3', '--packages', '4', '--seed', '5', '--model', 'table',
                    '--jobs', '2', '--out', str(out)])
    assert code == 0
    doc = json.loads((out / 'experiment.json').read_text())
    return doc, {'out': out}


@pytest.mark.unit
def test_workloads_follow_their_settings():
    s = ex.Settings(workloads=2, packages=30, seed=9)
    w = ex.workload(s, 1)
    assert w == ex.workload(s, 1) and w != ex.workload(s, 0)
    assert len(w['requests']) == 30
    for r in w['requests']:
        assert 0 <= r['at'] <= s.window and r['house'] in (1, 2, 3)
        assert 1 <= r['delivery_time'] <= 6
        assert s.slack_min <= r['deadline'] - r['at'] <= s.slack_max
    assert [r['at'] for r in w['requests']] == sorted(r['at'] for r in w['requests'])


@pytest.mark.system
def test_tiny_experiment_writes_its_files(tiny):
    doc, where = tiny
    out = where['out']
    assert (out / 'summary.md').read_text().startswith('# FCFS vs EDF vs the optimum')
    assert (out / 'experiment.png').stat().st_size > 10_000
    assert len(doc['workloads']) == 3
    s = doc['summary']
    assert s['workloads'] == 3
    # FCFS serves in arrival order (ties by id); the count of workloads where EDF chose
    # another order is the summary's, in the report's words; where the orders agree the
    # simulated runs are the same run.
    differ = 0
    for w in doc['workloads']:
        arrival = [p['id'] for p in sorted(w['packages'], key=lambda p: (p['arrival'], p['id']))]
        fcfs, edf = w['policies']['FCFS'], w['policies']['EDF']
        assert fcfs['order'] == arrival, w['index']
        assert w['differ'] == (edf['order'] != arrival)
        differ += w['differ']
        if not w['differ']:
            assert (fcfs['max_lateness'], fcfs['makespan']) == (edf['max_lateness'],
                                                                edf['makespan'])
    assert s['differ'] == differ
    assert all(sum(h.values()) == differ for h in s['fcfs_vs_edf'].values())
    assert f"different orders on {differ} of 3 workloads" in (out / 'summary.md').read_text()
    for name in ex.POLICIES:
        assert set(s['stats'][name]) == set(ex.METRICS)


@pytest.mark.system
def test_tiny_experiment_is_deterministic(tiny):
    """Workloads 0 and 1 again, in one process and as an experiment of two: the same
    records as the three-workload run on two processes."""
    doc, _ = tiny
    again = ex.run(ex.Settings(**{**TINY.__dict__, 'workloads': 2}), jobs=1)
    assert json.loads(json.dumps(again['workloads'])) == doc['workloads'][:2]


@pytest.mark.system
def test_tiny_experiment_numbers_are_the_simulators(tiny):
    doc, _ = tiny
    for rec in doc['workloads']:
        scenario = ex.workload(TINY, rec['index'])
        for alg in (c.FCFS, c.EDF):
            r = run_offline(OfflineOptions(scenario=scenario, algorithm=alg))
            p = rec['policies'][alg]
            assert p['max_lateness'] == pytest.approx(r['max_lateness'], abs=1e-6)
            assert p['makespan'] == pytest.approx(r['makespan'], abs=1e-6)
            assert p['order'] == list(sv.simulated_order(r))
        opt = rec['policies'][op.OPTIMAL]
        replay = sv.simulate_order(opt['order'], OfflineOptions(scenario=scenario))
        assert opt['max_lateness'] == pytest.approx(replay['max_lateness'], abs=1e-6)
        assert opt['makespan'] == pytest.approx(replay['makespan'], abs=1e-6)
        assert rec['differ'] == (rec['policies'][c.FCFS]['order']
                                 != rec['policies'][c.EDF]['order'])
        for alg in (c.FCFS, c.EDF):
            assert rec['gap'][alg]['max_lateness'] == pytest.approx(
                rec['policies'][alg]['max_lateness'] - opt['max_lateness'], abs=1e-6)


@pytest.mark.system
def test_with_the_exact_model_the_optimum_is_never_beaten_in_the_simulator():
    doc = ex.run(ex.Settings(workloads=2, packages=3, seed=2, model='pose'), jobs=1)
    for rec in doc['workloads']:
        best = (rec['policies'][op.OPTIMAL]['max_lateness'],
                rec['policies'][op.OPTIMAL]['makespan'])
        for name in (c.FCFS, c.EDF, ex.TABLE_OPT):
            p = rec['policies'][name]
            assert not op.better((p['max_lateness'], p['makespan']), best)
        for name in ex.POLICIES:
            assert rec['policies'][name]['max_abs_residual'] <= 1e-6
        assert all(rec['model_dispatch_matches'].values())


# --- epsilon --------------------------------------------------------------------------------
@pytest.fixture(scope='module')
def drives() -> dict[tuple[float, float, float], dict]:
    out = {}
    for noise in (0.0, 1.0):
        for pair in ((7.0, 10.0), (10.0, 10.0), (7.0, 7.0)):
            out[(*pair, noise)] = eps.drive(*pair, duration=200.0, noise=noise)
    return out


@pytest.mark.system
def test_eps1_equal_eps2_switches_more_than_the_spec(drives):
    spec = drives[(7.0, 10.0, 0.0)]
    assert spec['laps'] >= 1 and spec['max_abs_e'] > 0
    for noise in (0.0, 1.0):
        spec = drives[(7.0, 10.0, noise)]
        for pair in ((10.0, 10.0), (7.0, 7.0)):
            assert drives[(*pair, noise)]['switches'] > spec['switches'], (pair, noise)


@pytest.mark.system
def test_without_hysteresis_noise_makes_the_machine_chatter(drives):
    spec = drives[(7.0, 10.0, 1.0)]
    for pair in ((10.0, 10.0), (7.0, 7.0)):
        noisy = drives[(*pair, 1.0)]
        assert noisy['chatter'] > 10 * max(1, spec['chatter'])
        assert noisy['switches'] > 2 * spec['switches']


@pytest.mark.unit
def test_modes_read_back_from_the_trace_are_the_agvs():
    comp = Composition(OfflineOptions(scenario={
        'name': 'one', 'end': {'all_delivered': True, 'max_time': 500},
        'requests': [{'at': 1, 'delivery_time': 2, 'house': 3, 'deadline': 100}]}))
    comp.modes = []
    r = comp.run()
    modes = eps.modes_from_trace(r['trace'], AgvParams())
    assert modes == comp.modes[:len(modes)]
    assert {'straight', 'turn_around', 'stop'} <= set(modes)


@pytest.mark.unit
def test_epsilon_main_writes_its_files(tmp_path):
    assert eps_cli.main(['--duration', '30', '--pairs', '7/10,10/10', '--noise', '0',
                     '--out', str(tmp_path)]) == 0
    doc = json.loads((tmp_path / 'epsilon.json').read_text())
    assert [(r['eps1'], r['eps2']) for r in doc['drive']] == [(7.0, 10.0), (10.0, 10.0)]
    assert (tmp_path / 'epsilon.md').read_text().startswith('# eps1 and eps2')
    with pytest.raises(CommandLineError, match=r"argument --pairs: '10/7': need 0 < eps1"):
        eps_cli.main(['--pairs', '10/7'])
