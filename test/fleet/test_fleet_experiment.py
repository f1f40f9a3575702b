"""The fleet experiment (apds_ros2/analysis/fleet_experiment.py, `./apds experiment
--vehicles`): its workloads are the one-vehicle experiment's, the model's jobs and errors are
what the calibration and the runs say, and the --quick run writes every N and both policies
with numbers, and fails when it recorded nothing."""

from __future__ import annotations

import json

import pytest

from apds_ros2 import constants as c
from apds_ros2.analysis import experiment as one
from apds_ros2.analysis import fleet_experiment as fx
from apds_ros2.analysis import fleet_optimum as fo
from apds_ros2.tools import experiment as ex_cli
from apds_ros2.tools import fleet_experiment as fx_cli
from apds_ros2.tools.options import CommandLineError
from apds_ros2.track.geometry import default_track

CAL = fx.Calibration(track='course', lag=0.1, to_drop={1: 70.0, 2: 40.0, 3: 110.0},
                     busy={1: 130.0, 2: 140.0, 3: 140.0}, free_at={2: (0.0, 5.0)})


@pytest.mark.unit
def test_workloads_are_the_one_vehicle_generator_with_a_wider_window():
    s = fx.FleetSettings(workloads=2, packages=100, seed=3)
    assert s.one().window == fx.WINDOW_PER_PACKAGE * 100
    w = fx.workload(s, 1)
    assert w == one.workload(s.one(), 1) and len(w['requests']) == 100
    assert max(r['at'] for r in w['requests']) <= s.one().window
    assert fx.FleetSettings(window=50).one().window == 50


@pytest.mark.unit
def test_a_package_becomes_a_job_with_its_stand_added():
    job = CAL.job({'id': 4, 'house': 3, 'arrival': 12.0, 'deadline': 300.0,
                   'delivery_time': 2.5})
    # delivery_time 0 stands one tick (the calibration's); 2.5 s stands 25 ticks
    assert job == fo.FleetJob(id=4, release=12.0, deadline=300.0,
                              to_drop=pytest.approx(110.0 + 2.4),
                              busy=pytest.approx(140.0 + 2.4))


@pytest.mark.unit
def test_the_model_error_is_model_minus_run():
    jobs = [CAL.job({'id': i, 'house': h, 'arrival': float(a), 'deadline': 200.0,
                     'delivery_time': 1.0}) for i, h, a in ((1, 2, 0), (2, 1, 0), (3, 3, 10))]
    s = fo.simulate_policy(jobs, c.FCFS, CAL.free_at[2], CAL.lag)
    results = {'makespan': s.makespan - 3.0, 'max_lateness': s.max_lateness + 1.0,
               'packages': [{'id': i, 'dropped_off': s.drop[i] + (2.0 if i == 2 else 0.0),
                             'vehicle': s.vehicle[i] if i != 3 else 3 - s.vehicle[i]}
                            for i in (1, 2, 3)]}
    err = fx.model_error(s, results)
    assert err['makespan'] == pytest.approx(3.0) and err['max_lateness'] == pytest.approx(-1.0)
    assert err['max_abs_drop'] == pytest.approx(2.0)
    assert err['mean_abs_drop'] == pytest.approx(2.0 / 3)
    assert err['same_vehicle'] == pytest.approx(2 / 3)


@pytest.mark.unit
def test_utilisation_is_the_round_trip_within_the_makespan():
    track = default_track()
    sx, sy = track.pickup.x, track.pickup.y
    away = (sx + 500.0, sy)
    # one vehicle: picked up at 10, away from 11 to 49, back at the station at 50
    trace = [[t, *(away if 11 <= t <= 49 else (sx, sy)), 0.0, 0.0] for t in range(0, 81)]
    results = {'packages': [{'id': 1, 'picked_up': 10.0, 'dropped_off': 30.0, 'vehicle': None}],
               'makespan': 30.0, 'earliest_arrival': 0.0, 'latest_drop_off': 30.0,
               'time': 80.0, 'trace': trace}
    u = fx.utilisation(results, track)
    assert u['carrying_utilisation'] == pytest.approx(20.0 / 30.0)
    assert u['utilisation'] == pytest.approx(20.0 / 30.0)     # clipped at the last drop-off
    results['latest_drop_off'] = results['makespan'] = 60.0
    assert fx.utilisation(results, track)['utilisation'] == pytest.approx(40.0 / 60.0)


@pytest.mark.unit
@pytest.mark.parametrize('text, expected', [('1..5', (1, 2, 3, 4, 5)), ('2', (2,)),
                                            ('1,2,3', (1, 2, 3)), ('3..3', (3,))])
def test_vehicle_ranges(text, expected):
    assert fx_cli.vehicle_range(text) == expected


@pytest.mark.unit
@pytest.mark.parametrize('text', ['0..2', '5..1', '1,1', '3,2', 'a', '', '1..40'])
def test_bad_vehicle_ranges_are_refused(text):
    with pytest.raises(CommandLineError, match='--vehicles'):
        ex_cli.main(['--vehicles', text, '--out', '/nonexistent/never'])


@pytest.mark.unit
def test_nothing_to_record_fails():
    with pytest.raises(RuntimeError, match='nothing to record'):
        fx.run(fx.FleetSettings(workloads=0))
    with pytest.raises(RuntimeError, match='nothing to record'):
        fx.run(fx.FleetSettings(vehicles=()))


@pytest.mark.unit
def test_the_command_fails_if_it_recorded_nothing(tmp_path, monkeypatch):
    monkeypatch.setattr(fx, 'run', lambda settings, jobs=1, progress=None: {
        'settings': {'vehicles': [1]}, 'calibration': {}, 'records': []})
    assert ex_cli.main(['--vehicles', '1', '--quick', '--no-plots', '--out',
                        str(tmp_path)]) == 1


@pytest.fixture(scope='module')
def quick(tmp_path_factory) -> tuple[dict, object]:
    out = tmp_path_factory.mktemp('fleet')
    assert ex_cli.main(['--vehicles', '1..2', '--quick', '--jobs', '2', '--out', str(out)]) == 0
    return json.loads((out / 'fleet_experiment.json').read_text()), out


@pytest.mark.system
def test_the_quick_run_records_every_n_and_both_policies(quick):
    doc, out = quick
    assert doc['settings']['vehicles'] == [1, 2] and doc['settings']['packages'] == 10
    assert len(doc['records']) == 4
    for n in ('1', '2'):
        runs = doc['summary'][n]['runs']
        for alg in (c.FCFS, c.EDF):
            for metric in ('makespan', 'max_lateness', 'utilisation', 'carrying_utilisation'):
                assert isinstance(runs[alg][metric], float), (n, alg, metric)
            assert runs[alg]['complete'] == 2 and runs[alg]['stalls'] == 0
            assert runs[alg]['safety_violations'] == 0
    assert 'skipped' in doc['summary']['1']['model']
    model = doc['summary']['2']['model']
    assert model['proven'] == 2
    assert model[fx.OPTIMAL]['max_lateness'] <= model[c.FCFS]['max_lateness']
    assert model[fx.OPTIMAL]['max_lateness'] <= model[c.EDF]['max_lateness']
    assert set(model['error']) == {c.FCFS, c.EDF}
    text = (out / 'fleet_experiment.md').read_text()
    assert '## N = 1' in text and '## N = 2' in text and 'Model error' in text
    for png in ('fleet_vs_n.png', 'fleet_paths.png'):
        assert (out / png).stat().st_size > 10_000
    assert 'wall_s' in json.loads((out / 'timing.json').read_text())
    assert 'wall' not in json.dumps(doc)
