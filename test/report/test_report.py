"""The demo end to end on a small scenario (real ROS, lockstep, FCFS then EDF): every report
file is there, its numbers are the simulator's own, the captured graph has the composition's
nodes and arcs, the diagram is well-formed with a box per machine, the pictures are PNGs."""

from __future__ import annotations

import contextlib
import csv
import io
import json
import xml.etree.ElementTree as ET
from pathlib import Path

import matplotlib.image
import numpy as np
import pytest
import yaml

from apds_ros2.analysis.phases import phases
from apds_ros2.report import composition, diagram, plots
from apds_ros2.report.graph import edges, is_infrastructure_service, is_infrastructure_topic
from apds_ros2.tools import cli

pytestmark = pytest.mark.system

ALGORITHMS = ('FCFS', 'EDF')
# Three packages to the two houses nearest the station; the deadlines run against arrival
# order, so FCFS and EDF deliver in different orders.
REQUESTS = [
    {'at': 0, 'delivery_time': 2, 'house': 3, 'deadline': 400},
    {'at': 1, 'delivery_time': 1, 'house': 2, 'deadline': 300},
    {'at': 2, 'delivery_time': 1, 'house': 3, 'deadline': 150},
]
PICTURES = ([f'{kind}-{alg}.png' for kind in ('track', 'displacement', 'gantt')
             for alg in ALGORITHMS] + ['lateness.png', 'diagram.png'])
SVG = '{http://www.w3.org/2000/svg}'


@pytest.fixture(scope='module')
def demo(tmp_path_factory):
    """One ./apds demo run: (report folder, exit status, what it printed)."""
    tmp = tmp_path_factory.mktemp('demo')
    scenario = tmp / 'three.yaml'
    scenario.write_text(yaml.safe_dump({
        'name': 'three', 'algorithm': 'FCFS', 'requests': REQUESTS,
        'end': {'all_delivered': True, 'max_time': 900}}))
    out = tmp / 'report'
    printed = io.StringIO()
    with contextlib.redirect_stdout(printed):
        status = cli.demo(['--scenario', str(scenario), '--out', str(out), '--mode', 'lockstep',
                           '--no-record'])   # the bags: test/replay/test_demo_bags.py
    return out, status, printed.getvalue()


def sim(out: Path, alg: str) -> dict:
    return json.loads((out / f'sim-{alg}.json').read_text())


def by_arrival(packages: list[dict]) -> list[dict]:
    return sorted(packages, key=lambda p: (p['arrival'], p['id']))


def test_every_file_is_written(demo):
    out, status, printed = demo
    assert status == 0, printed
    names = ['results.json', 'timing.json', 'table.md', 'table.csv', 'report.md', 'graph.json',
             'diagram.svg', *PICTURES, *(f'sim-{a}.json' for a in ALGORITHMS)]
    for name in names:
        assert (out / name).is_file() and (out / name).stat().st_size > 0, name
        assert str(out / name) in printed, f'{name} not in the list of files printed'


def test_results_are_the_simulators_records(demo):
    out, _, _ = demo
    results = json.loads((out / 'results.json').read_text())
    for alg in ALGORITHMS:
        mine, theirs = results[alg], sim(out, alg)
        assert theirs['complete'] and theirs['delivered'] == len(REQUESTS)
        for key in ('max_lateness', 'makespan', 'latest_drop_off', 'earliest_arrival',
                    'complete'):
            assert mine[key] == theirs[key], (alg, key)
        assert mine['sim_time'] == theirs['time']
        assert mine['max_abs_displacement'] == theirs['displacement']['max_abs']
        expected = [{k: p[k] for k in ('id', 'house', 'arrival', 'deadline', 'delivery_time',
                                       'picked_up', 'dropped_off', 'lateness')}
                    for p in by_arrival(theirs['packages'])]
        assert mine['packages'] == expected
    # The scenario is one where the two orders differ.
    order = {alg: [p['id'] for p in sorted(sim(out, alg)['packages'],
                                           key=lambda p: p['picked_up'])] for alg in ALGORITHMS}
    assert order['FCFS'] != order['EDF']


def test_tables_match_the_records(demo):
    out, _, printed = demo
    records = {alg: by_arrival(sim(out, alg)['packages']) for alg in ALGORITHMS}
    lines = (out / 'table.md').read_text().splitlines()
    body = []
    for line in lines[2:]:
        if not line.startswith('|'):
            break
        body.append([cell.strip() for cell in line.strip('|').split('|')])
    assert len(body) == len(REQUESTS)
    for i, cells in enumerate(body):
        p = records['FCFS'][i]
        assert cells[:4] == [f'{p["arrival"]:.1f}', f'{p["delivery_time"]:.1f}',
                             str(p['house']), f'{p["deadline"]:.1f}']
        for j, alg in enumerate(ALGORITHMS):
            q = records[alg][i]
            assert cells[4 + 2 * j:6 + 2 * j] == [f'{q["dropped_off"]:.1f}',
                                                  f'{q["lateness"]:.1f}']
    rows = list(csv.DictReader(io.StringIO((out / 'table.csv').read_text())))
    assert len(rows) == len(REQUESTS)
    for i, row in enumerate(rows):
        for alg in ALGORITHMS:
            q = records[alg][i]
            assert int(row[f'{alg}_id']) == q['id']
            for key in ('picked_up', 'dropped_off', 'lateness'):
                assert float(row[f'{alg}_{key}']) == pytest.approx(q[key], abs=1e-6)
    for alg in ALGORITHMS:
        r = sim(out, alg)
        assert (f'{alg}: max lateness {r["max_lateness"]:.1f} s, '
                f'makespan {r["makespan"]:.1f} s') in printed
        # Beside the table: how the judge says the run ended, and its turn-arounds.
        assert (f'{r["turn_arounds"]} turn-arounds; end: all delivered at '
                f'{r["end"]["time"]:.1f} s') in printed
    latest = max(sim(out, alg)['latest_drop_off'] for alg in ALGORITHMS)
    assert f'latest drop-off: {latest:.1f} s' in printed


def test_report_md_shows_the_table_and_every_picture(demo):
    out, _, _ = demo
    text = (out / 'report.md').read_text()
    assert (out / 'table.md').read_text().splitlines()[0] in text
    for alg in ALGORITHMS:
        r = sim(out, alg)
        assert f'maximum lateness **{r["max_lateness"]:.1f} s**' in text
        assert f'makespan **{r["makespan"]:.1f} s**' in text
    for name in PICTURES:
        assert f']({name})' in text, name
    assert '](diagram.svg)' in text and '](graph.json)' in text


def edge_set(graph: dict) -> set[tuple[str, str, str]]:
    return {(e['topic'], e['from'], e['to']) for e in graph['edges']}


def test_graph_has_the_composition(demo):
    out, _, _ = demo
    graph = json.loads((out / 'graph.json').read_text())
    names = {n['name'] for n in graph['nodes']}
    assert {'agv', 'ss_fcfs', 'ss_edf', 'ds', 'ecs_sim'} <= names
    got = edge_set(graph)
    wanted = {('/apds/selected', 'ss_fcfs', 'ds'), ('/apds/selected', 'ss_edf', 'ds'),
              ('/apds/available', 'ds', 'ss_fcfs'), ('/apds/available', 'ds', 'ss_edf'),
              ('/apds/cmd', 'ds', 'agv'), ('/AGVxVelocity', 'agv', 'ecs_sim'),
              ('/request', 'ecs_sim', 'ss_fcfs'), ('/request', 'ecs_sim', 'ss_edf'),
              ('/request', 'ecs_sim', 'ds'), ('/pickup', 'ds', 'ecs_sim'),
              ('/delivered', 'ds', 'ecs_sim')}
    assert wanted <= got, wanted - got
    types = {e['topic']: e['types'] for e in graph['edges']}
    assert types['/apds/cmd'] == ['apds_interfaces/msg/AgvCommand']
    assert types['/AGVxVelocity'] == ['std_msgs/msg/Float64']
    for node in graph['nodes']:
        for entry in node['publishes'] + node['subscribes']:
            assert not is_infrastructure_topic(entry['name']), entry
        for entry in node['services']:
            assert not is_infrastructure_service(entry['name']), entry
    # The edges are what the node lists say.
    assert edges(graph['nodes']) == graph['edges']


def _rects_around(root: ET.Element, x: float, y: float) -> list[tuple[float, float, float, float]]:
    out = []
    for r in root.iter(f'{SVG}rect'):
        rx, ry = float(r.get('x')), float(r.get('y'))
        rw, rh = float(r.get('width')), float(r.get('height'))
        if rx < x < rx + rw and ry < y < ry + rh and (rw, rh) != (float(root.get('width')),
                                                                 float(root.get('height'))):
            out.append((rx, ry, rw, rh))
    return sorted(out, key=lambda r: r[2] * r[3])


def _inside(inner: tuple, outer: tuple) -> bool:
    return (outer[0] <= inner[0] and outer[1] <= inner[1]
            and inner[0] + inner[2] <= outer[0] + outer[2]
            and inner[1] + inner[3] <= outer[1] + outer[3])


def test_diagram_svg_has_a_box_per_machine(demo):
    out, _, _ = demo
    root = ET.parse(out / 'diagram.svg').getroot()
    assert root.tag == f'{SVG}svg'
    texts = {t.text: (float(t.get('x')), float(t.get('y'))) for t in root.iter(f'{SVG}text')}
    boxes = {}
    for key in ('AGV', 'SS', 'DS', 'ECS', 'APDS'):
        title = next(t for t in texts if t and t.startswith(f'{key}: '))
        around = _rects_around(root, *texts[title])
        assert around, f'no box around {title!r}'
        boxes[key] = around[0]
    for key in ('AGV', 'SS', 'DS'):
        assert _inside(boxes[key], boxes['APDS']), key
    assert not _inside(boxes['ECS'], boxes['APDS'])
    # The machines' states and every arc's topic and type are written on it.
    from apds_ros2.agv.machine import Mode
    from apds_ros2.delivery.machine import Phase
    from apds_ros2.scheduler.machine import SsMode
    for state in [*Mode, *Phase, *SsMode]:
        assert state.value in texts, state
    all_text = '\n'.join(t for t in texts if t)
    graph = json.loads((out / 'graph.json').read_text())
    for a in composition.arcs(graph):
        assert a.topic in all_text and a.type in all_text, a
    # Same graph, same picture.
    assert diagram.svg(diagram.layout(graph)) == (out / 'diagram.svg').read_text()


def test_pictures_are_png_images(demo, tmp_path):
    out, _, _ = demo
    for name in PICTURES:
        data = (out / name).read_bytes()
        assert data[:8] == b'\x89PNG\r\n\x1a\n', name
        image = matplotlib.image.imread(out / name)
        assert image.shape[0] > 200 and image.shape[1] > 200, name
        assert float(np.std(image)) > 0.01, f'{name} is blank'
    # Deterministic: drawing again gives the same bytes.
    by_alg = {alg: sim(out, alg) for alg in ALGORITHMS}
    again = plots.lateness_plot(by_alg, tmp_path / 'lateness.png')
    assert again.read_bytes() == plots.lateness_plot(by_alg, tmp_path / 'again.png').read_bytes()


def test_gantt_phases_follow_the_trace(demo):
    out, _, _ = demo
    for alg in ALGORITHMS:
        r = sim(out, alg)
        for row in phases(r):
            assert row['arrival'] <= row['picked_up'] <= row['at_house'] <= row['dropped_off']
            # At the house at least delivery_time before the drop-off, and within 45 ft then.
            assert row['dropped_off'] - row['at_house'] >= row['delivery_time'] - 1e-6
            _, x, y = min(r['trace'], key=lambda s: abs(s[0] - row['at_house']))[:3]
            p = next(p for p in r['packages'] if p['id'] == row['id'])
            assert np.hypot(x - p['location_x'], y - p['location_y']) <= 45.0


def test_the_report_renders_the_optimum_it_is_given(demo, tmp_path):
    """write_report computes nothing: the optimum's comparison is data (or a function giving
    it), written into results.json and report.md as given; None leaves it out."""
    from apds_ros2.report.build import write_report
    out, _, _ = demo
    by_alg = {alg: {**sim(out, alg), 'wall_time': 1.0} for alg in ALGORITHMS}
    given = {'model': 'given', 'note': 'not computed here'}
    calls: list[int] = []

    def optimum() -> dict:
        calls.append(1)
        return given
    write_report(tmp_path / 'a', by_alg, plots=False, optimal=optimum)
    assert calls == [1]
    assert json.loads((tmp_path / 'a' / 'results.json').read_text())['optimal'] == given
    # A wall-clock figure goes to timing.json, never into results.json.
    given = {**given, 'timing': {'search_seconds': 12.5}}
    write_report(tmp_path / 'c', by_alg, plots=False, optimal=given)
    assert json.loads((tmp_path / 'c' / 'results.json').read_text())['optimal'] == {
        'model': 'given', 'note': 'not computed here'}
    assert json.loads((tmp_path / 'c' / 'timing.json').read_text()) == {
        'optimal': {'search_seconds': 12.5}, 'run_wall_seconds': {'FCFS': 1.0, 'EDF': 1.0}}
    assert '| note | not computed here |' in (tmp_path / 'a' / 'report.md').read_text()
    write_report(tmp_path / 'b', by_alg, plots=False, optimal=None)
    assert 'optimal' not in json.loads((tmp_path / 'b' / 'results.json').read_text())
    assert 'Not computed' in (tmp_path / 'b' / 'report.md').read_text()
    # The tables are the runs' whatever the optimum.
    assert (tmp_path / 'a' / 'table.md').read_text() == (out / 'table.md').read_text()


def test_a_second_demo_writes_the_same_results_byte_for_byte(demo, tmp_path):
    """Lockstep: results.json and the simulator's records are the same bytes run after run
    (the optimum's search time and the runs' wall times are in timing.json)."""
    out, _, _ = demo
    again = tmp_path / 'again'
    with contextlib.redirect_stdout(io.StringIO()):
        status = cli.demo(['--scenario', str(out.parent / 'three.yaml'), '--out', str(again),
                           '--no-plots'])
    assert status == 0
    for name in ('results.json', *(f'sim-{a}.json' for a in ALGORITHMS)):
        assert (again / name).read_bytes() == (out / name).read_bytes(), name
    assert 'seconds' not in (out / 'results.json').read_text()
    assert 'search_seconds' in json.loads((out / 'timing.json').read_text())['optimal']


def test_demo_under_the_run_clock_ends_each_run_lost(tmp_path):
    """``./apds demo --turn-clock run``: the judge declares the AGV lost in each run, the
    simulator's results say so, and the demo prints it beside the table (exit status 1)."""
    out = tmp_path / 'lost'
    printed = io.StringIO()
    with contextlib.redirect_stdout(printed):
        status = cli.demo(['--turn-clock', 'run', '--out', str(out), '--no-plots'])
    text = printed.getvalue()
    assert status == 1, text
    results = json.loads((out / 'results.json').read_text())
    for alg in ALGORITHMS:
        r = sim(out, alg)
        assert r['end']['reason'] == 'lost' and not r['complete']
        assert abs(r['lost']['e']) > r['displacement']['lost_limit']
        assert results[alg]['end'] == r['end']
        assert f'[{alg}] the run did not complete: lost at {r["end"]["time"]:.1f} s' in text
        assert f'turn-arounds; end: lost at {r["end"]["time"]:.1f} s' in text
    assert 'optimal' not in results        # no optimum for workloads not delivered


def test_the_report_says_where_the_makespan_difference_comes_from():
    """report.md's arithmetic: the difference of the makespans, the turn-arounds' share at
    8 s each, and the order's share (Table 1 under the old rule: EDF 18.4 s the shorter,
    two fewer turn-arounds, 2.4 s of order)."""
    from apds_ros2.report.document import makespan_source
    runs = {'FCFS': {'complete': True, 'makespan': 654.1, 'turn_arounds': 12},
            'EDF': {'complete': True, 'makespan': 635.7, 'turn_arounds': 10}}
    text = ' '.join(makespan_source(runs))
    assert 'EDF is 18.4 s the shorter and made 2 fewer turn-arounds' in text
    assert '16.0 s of the difference are turn-arounds, 2.4 s the order itself' in text
    runs['EDF'] = {'complete': True, 'makespan': 632.2, 'turn_arounds': 7}
    runs['FCFS'] = {'complete': True, 'makespan': 613.8, 'turn_arounds': 9}
    text = ' '.join(makespan_source(runs))
    assert 'FCFS is 18.4 s the shorter and made 2 more turn-arounds' in text
    assert '-16.0 s of the difference are turn-arounds, 34.4 s the order itself' in text
    runs['EDF']['complete'] = False          # an unfinished run has no makespan to explain
    assert makespan_source(runs) == []
