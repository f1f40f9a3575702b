"""Scenario files: the shipped ones, and the loader's errors (file path + field)."""

from __future__ import annotations

import pytest
from kit.synthetic import course_like_track

from apds_ros2.ecs.scenario import (
    DEFAULT_SCENARIO,
    SCENARIO_DIR,
    RandomBatch,
    Request,
    ScenarioError,
    Switch,
    check_against_track,
    load_scenario,
)
from apds_ros2.track.geometry import DEFAULT_TRACK, load_track

pytestmark = pytest.mark.unit

TABLE1 = [  # arrival, delivery time, house, deadline (spec Table 1)
    (2, 3, 3, 140), (3, 5, 2, 1005), (6, 1, 2, 250), (11, 6, 1, 700),
    (12, 2, 3, 900), (13, 1, 3, 1500), (20, 1, 2, 1500), (22, 2, 1, 5000)]


def test_table1_is_the_default_scenario_and_matches_the_spec():
    s = load_scenario(DEFAULT_SCENARIO)
    assert DEFAULT_SCENARIO.name == 'table1.yaml'
    assert s.name == 'table1'
    assert [(r.at, r.delivery_time, r.house, r.deadline) for r in s.requests] == TABLE1
    assert all(r.location is None for r in s.requests)
    assert (s.algorithm, s.all_delivered, s.total_requests) == ('FCFS', True, 8)


@pytest.mark.parametrize('path', sorted(SCENARIO_DIR.glob('*.yaml')), ids=lambda p: p.stem)
def test_shipped_scenarios_load_and_fit_the_tracks(path):
    s = load_scenario(path)
    assert s.name == path.stem
    tracks = [course_like_track()] + ([load_track(DEFAULT_TRACK)] if DEFAULT_TRACK.is_file()
                                      else [])
    for track in tracks:
        check_against_track(s, track)


def write(tmp_path, text: str):
    path = tmp_path / 'bad.yaml'
    path.write_text(text)
    return path


def test_a_full_scenario_parses(tmp_path):
    s = load_scenario(write(tmp_path, """
name: full
description: every field
algorithm: EDF
end: {all_delivered: false, max_time: 90}
start: {x: 1, y: 2.5, theta: 0}
requests:
  - {at: 1, delivery_time: 0, house: 2, deadline: 30, location: {x: 313, y: 440}}
switches:
  - {at: 5, algorithm: FCFS}
random: {count: 2, seed: 9}
"""))
    assert (s.name, s.algorithm, s.all_delivered, s.max_time) == ('full', 'EDF', False, 90.0)
    assert s.start == (1.0, 2.5, 0.0)
    assert s.requests == (Request(at=1.0, house=2, delivery_time=0.0, deadline=30.0,
                                  location=(313.0, 440.0)),)
    assert s.switches == (Switch(at=5.0, algorithm='FCFS'),)
    assert s.random == RandomBatch(count=2, seed=9, start=0.0, period=10.0)
    assert s.total_requests == 3


@pytest.mark.parametrize(('text', 'message'), [
    ('requests: []', 'end.max_time: is required'),
    ('end: {max_time: 0}', 'end.max_time: must be > 0, got 0'),
    ('end: {max_time: 10, all_delivered: yes please}',
     "end.all_delivered: must be true or false, got 'yes please'"),
    ('end: {max_time: 10}\nalgorithm: LIFO',
     "algorithm: must be FCFS, EDF or FIFO (any case), got 'LIFO'"),
    ('end: {max_time: 10}\nrequest: []', 'unknown field(s) request'),
    ('end: {max_time: 10}\nrequests: {at: 1}', 'requests: must be a list, got dict'),
    ('end: {max_time: 10}\nrequests: [{at: 1, house: 1, deadline: 5}]',
     'requests[0].delivery_time: is required'),
    ('end: {max_time: 10}\nrequests: [{at: -1, house: 1, delivery_time: 1, deadline: 5}]',
     'requests[0].at: must be >= 0, got -1'),
    ('end: {max_time: 10}\nrequests:\n  - {at: 0, house: 1, delivery_time: 1, deadline: 5}\n'
     '  - {at: 1, house: two, delivery_time: 1, deadline: 5}',
     "requests[1].house: must be an integer, got 'two'"),
    ('end: {max_time: 10}\nrequests: [{at: 0, house: 1, delivery_time: .nan, deadline: 5}]',
     'requests[0].delivery_time: must be a finite number, got nan'),
    ('end: {max_time: 10}\nrequests: [{at: 0, house: 1, delivery_time: 1, deadline: 5, '
     'location: {x: 3}}]', 'requests[0].location.y: is required'),
    ('end: {max_time: 10}\nswitches: [{at: 3, algorithm: edfx}]',
     "switches[0].algorithm: must be FCFS, EDF or FIFO (any case), got 'edfx'"),
    ('end: {max_time: 10}\nrandom: {count: -1}', 'random.count: must be >= 0, got -1'),
    ('end: {max_time: 10}\nrandom: {count: 1, period: 0}', 'random.period: must be > 0'),
    ('end: {max_time: 10}\nstart: {x: 1, y: 2}', 'start.theta: is required'),
    ('- just\n- a list', '(top level): must be a mapping, got list'),
    ('end: [unclosed', 'not valid YAML'),
])
def test_loader_errors_name_the_file_and_field(tmp_path, text, message):
    path = write(tmp_path, text)
    with pytest.raises(ScenarioError) as err:
        load_scenario(path)
    assert str(err.value).startswith(f'{path}: ')
    assert message in str(err.value)


def test_missing_file_is_a_scenario_error(tmp_path):
    with pytest.raises(ScenarioError, match=r'nope\.yaml: cannot read the scenario file'):
        load_scenario(tmp_path / 'nope.yaml')


def test_a_house_the_track_does_not_have(tmp_path):
    path = write(tmp_path, 'end: {max_time: 10}\n'
                           'requests: [{at: 0, house: 4, delivery_time: 1, deadline: 5}]')
    with pytest.raises(ScenarioError, match=r"requests\[0\]\.house: track 'course_like' has no "
                                            r'house 4 \(houses: 1, 2, 3\)'):
        check_against_track(load_scenario(path), course_like_track())
