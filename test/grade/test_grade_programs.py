"""Whole grades, for real: `./apds grade` on course-style programs (test/grade/programs/,
fixtures written for these tests, importing the project's own ros_shim client) and on the
project's own APDS through the bridge, graded as a command. Each program runs unmodified in
its sandbox against a fresh simulator per case at 2x real time.

The grades run as subprocesses in waves (the cases of a grade side by side, the grades of a
wave side by side): the flood alone; the faulty programs, each on the cases that show its
fault, beside the correct program on all five; then the project's APDS on all five, alone.
Waves, not one: each case costs about half a core (a course program polls ~500 requests/s),
and these programs pace themselves on the wall clock.
"""

from __future__ import annotations

import json
import math
import os
import re
import shutil
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from apds_ros2 import constants as c
from apds_ros2.grade import cases as gc
from apds_ros2.grade.judging import FLOOD_REFUSALS
from apds_ros2.system.offline import OfflineOptions, run_offline
from apds_ros2.track.geometry import default_track

pytestmark = [pytest.mark.system, pytest.mark.slow]

ROOT = Path(__file__).resolve().parents[2]
PROGRAMS = Path(__file__).resolve().parent / 'programs'
# name -> (program or None for APDS, arguments): the faulty wave, then the full one.
# The flood first and alone: a flooder starved of CPU by a dozen other cases cannot flood.
FLOOD = {'floods': ('floods.py', ['--cases', '1'])}
# Wall --timeouts only where the reason is the same whenever it comes: never_moves (0 ft
# covered), and the first delivery attempt of no_stop and wrong_house (~40 s of simulated time,
# in every run so far by 50 s of wall time). no_stop's lap (case 1) is judged on simulated time
# alone: a 50 s --timeout once cut it short at 1,364 of 1,514 ft on a loaded machine. Those
# that poll for long load the wave (a program of this wave lost the road when no_stop and
# wrong_house polled for 120 s instead of 50), hence short timeouts where they do not matter.
FAULTY = {
    'never_moves': ('never_moves.py', ['--cases', '1,2', '--timeout', '40']),
    'no_stop': ('no_stop.py', ['--cases', '1']),
    'no_stop_delivering': ('no_stop.py', ['--cases', '2', '--timeout', '50']),
    'wrong_house': ('wrong_house.py', ['--cases', '2', '--timeout', '50']),
    'ignores_algorithm': ('ignores_algorithm.py', ['--cases', '5']),
    'crash_at_start': ('crash_at_start.py', ['--cases', '1,2']),
    'hangs': ('hangs.py', ['--cases', '1']),
    'never_connects': ('never_connects.py', ['--cases', '1']),
    'reaches_host': ('reaches_host.py', ['--cases', '1']),
    'writes_outside': ('writes_outside.py', ['--cases', '1']),
    'older_style': ('apds_course_old.py', ['--cases', '2', '--record']),   # and its bag
    'interrupted': ('hangs.py', ['--cases', '1,2']),     # Ctrl-C'd after INTERRUPT_AFTER_S
}
INTERRUPT_AFTER_S = 12.0
CORRECT = {'correct': ('apds_course.py', [])}
# The project's APDS alone: its bridge and five nodes per case, started at once beside a
# dozen other cases, were starved long enough (their HTTP loop lagging) to lose the road.
APDS = {'apds': (None, ['--apds'])}


def grade_argv(program: str | None, args: list[str], out: Path) -> list[str]:
    target = [program if Path(program).is_absolute() else str(PROGRAMS / program)] \
        if program else []
    return [sys.executable, '-m', 'apds_ros2.tools.cli', 'grade', *args, '--out', str(out),
            '--no-plots', *target]


def _hear_ctrl_c() -> None:
    """SIGINT as a terminal's Ctrl-C gives it: a suite started in the background of a
    non-interactive shell has it ignored, and the grade would inherit that."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def start_wave(wave: dict, tmp: Path) -> dict[str, tuple[subprocess.Popen, Path]]:
    """Every grade of ``wave`` started at once (the one named 'interrupted' Ctrl-C'd after
    INTERRUPT_AFTER_S)."""
    procs = {}
    for name, (program, args) in wave.items():
        out = tmp / name
        procs[name] = (subprocess.Popen(grade_argv(program, args, out), cwd=ROOT,
                                        stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                        text=True, preexec_fn=_hear_ctrl_c), out)
    if 'interrupted' in procs:
        time.sleep(INTERRUPT_AFTER_S)
        procs['interrupted'][0].send_signal(signal.SIGINT)
    return procs


def finish(procs: dict[str, tuple[subprocess.Popen, Path]]) -> dict[str, dict]:
    """Each grade of ``procs`` once it ends: name -> {'rc', 'stdout', 'grade', 'out'}."""
    done = {}
    for name, (proc, out) in procs.items():
        stdout, _ = proc.communicate(timeout=900)
        grade = json.loads((out / 'grade.json').read_text()) if (out / 'grade.json').exists() \
            else None
        done[name] = {'rc': proc.returncode, 'stdout': stdout, 'grade': grade, 'out': out}
    return done


def uid_processes() -> list[str]:
    """Processes on the host running as a sandbox uid (61000-61999)."""
    found = []
    for status in Path('/proc').glob('[0-9]*/status'):
        try:
            text = status.read_text()
        except OSError:
            continue
        m = re.search(r'^Uid:\s+(\d+)', text, re.M)
        if m and 61000 <= int(m.group(1)) <= 61999:
            found.append(status.parent.name)
    return found


@pytest.fixture(scope='module')
def grades(tmp_path_factory: pytest.TempPathFactory) -> Iterator[dict[str, dict]]:
    if os.geteuid() != 0:
        pytest.fail('./apds grade needs root (network namespaces, users): run ./apds test as '
                    'root')
    tmp = tmp_path_factory.mktemp('grades')
    listener = socket.socket()
    listener.bind(('127.0.0.1', 0))       # a listener on the host's loopback, a free port
    listener.listen(8)
    listener.setblocking(False)
    # reaches_host.py is graded from a copy of the programs' folder that tells it the port.
    probe = tmp / 'reaches_host_program'
    shutil.copytree(PROGRAMS, probe, ignore=shutil.ignore_patterns('__pycache__'))
    (probe / 'host_port.py').write_text(f'HOST_PORT = {listener.getsockname()[1]}\n')
    faulty = {**FAULTY, 'reaches_host': (str(probe / 'reaches_host.py'),
                                         FAULTY['reaches_host'][1])}
    try:
        done = finish(start_wave(FLOOD, tmp))
        done.update(finish(start_wave({**faulty, **CORRECT}, tmp)))
        # The APDS alone: even beside the correct program's last two cases (Table 1) its
        # bridge's HTTP loop lagged enough, twice, to lose the road in case 1.
        done.update(finish(start_wave(APDS, tmp)))
        try:
            listener.accept()
            done['host_listener_reached'] = {'reached': True}
        except BlockingIOError:
            done['host_listener_reached'] = {'reached': False}
    finally:
        listener.close()
    yield done


def verdicts(g: dict) -> dict[int, tuple[bool, str]]:
    assert g['grade'] is not None, g['stdout']
    return {r['case']: (r['passed'], r['reason']) for r in g['grade']['cases']}


@pytest.mark.timeout(1200)
def test_the_correct_program_passes_all_five(grades: dict) -> None:
    g = grades['correct']
    v = verdicts(g)
    assert all(ok for ok, _ in v.values()), v
    assert g['grade']['points'] == 55 and g['rc'] == 0
    assert '55/55 points' in g['stdout']
    for case in gc.CASES:                 # the evidence of every case is there
        folder = g['out'] / f'case{case.number}'
        for f in ('verdict.json', 'results.json', 'events.txt', 'program.stdout',
                  'program.stderr', 'scenario.yaml'):
            assert (folder / f).is_file(), (case.number, f)
    assert (g['out'] / 'junit.xml').is_file() and (g['out'] / 'report.md').is_file()
    # Hidden from the program: where the submissions lie, where the grades go.
    spec = json.loads((g['out'] / 'case1' / 'spec.json').read_text())
    assert str(PROGRAMS) in spec['hidden'] and str(g['out'].resolve()) in spec['hidden']


def test_the_projects_apds_through_the_bridge_passes_all_five(grades: dict) -> None:
    g = grades['apds']
    v = verdicts(g)
    assert all(ok for ok, _ in v.values()), v
    assert g['grade']['points'] == 55
    # Table 1 through the bridge (cases 4, 5) agrees with the direct path: every package
    # once, the same order, each drop-off at its house and near the direct one.
    for number, algorithm_switch in ((4, None), (5, gc.EDF_BUTTON_AT_S)):
        r = json.loads((g['out'] / f'case{number}' / 'results.json').read_text())
        direct = run_offline(OfflineOptions(scenario=gc.scenario(gc.case(number)),
                                            controller='tracker'))     # as --apds runs it
        assert r['delivered'] == direct['delivered'] == 8 and r['refusals'] == 0
        order = [p['id'] for p in sorted(r['packages'], key=lambda p: p['picked_up'])]
        assert order == [p['id'] for p in sorted(direct['packages'],
                                                  key=lambda p: p['picked_up'])]
        ref = {p['id']: p for p in direct['packages']}
        houses = default_track().houses
        for p in r['packages']:
            row = min(r['trace'], key=lambda row: abs(row[0] - p['dropped_off']))
            assert math.dist(row[1:3], (houses[p['house']].x, houses[p['house']].y)) <= \
                c.ARRIVAL_RADIUS_FT
            # the bridge tolerance of test/bridge/test_bridge.py, plus the program's start
            assert abs(p['dropped_off'] - ref[p['id']]['dropped_off']) <= \
                60.0 + 0.05 * ref[p['id']]['dropped_off'], (number, p['id'])
        assert r['displacement']['max_abs'] < c.ARRIVAL_RADIUS_FT
        assert algorithm_switch is None or r['algorithm'] == 'EDF'


@pytest.mark.parametrize('name, expected', [
    ('never_moves', {1: 'the AGV covered 0 of 1,514 ft of a lap (it never moved)',
                     2: 'package 1 was never picked up: no /pickup was posted for it (the AGV '
                        'never moved)'}),
    ('no_stop', {1: None}),
    ('no_stop_delivering', {2: 'refused: the AGV has stood still at house 1 for 0.'}),
    ('wrong_house', {2: 'ft from house 1 at (575, 265); the limit is 45 ft'}),
    ('ignores_algorithm', {5: 'under EDF, but EDF picks package 3 first (deadline 250 s'}),
    ('crash_at_start', {1: 'the program ended at', 2: 'the program ended at'}),
    ('hangs', {1: 'the program hangs: it is running but has sent no request for 20 s'}),
    ('floods', {1: 'the program flooded the endpoint: '}),
    ('never_connects', {1: 'the program never connected to http://localhost:3000: no request '
                           'in 30 s'}),
    ('reaches_host', {1: None}),
    ('writes_outside', {1: None}),
    ('older_style', {2: None}),
])
def test_each_program_fails_exactly_the_cases_it_should_with_the_reason(
        grades: dict, name: str, expected: dict[int, str | None]) -> None:
    """None: the case passes; text: it fails, its reason containing the text."""
    v = verdicts(grades[name])
    assert sorted(v) == sorted(expected)
    for number, text in expected.items():
        passed, reason = v[number]
        if text is None:
            assert passed, (name, number, reason)
        else:
            assert not passed and text in reason, (name, number, reason)
    assert grades[name]['rc'] == (0 if all(t is None for t in expected.values()) else 1)


def test_a_crash_says_how_the_program_ended(grades: dict) -> None:
    for _, reason in verdicts(grades['crash_at_start']).values():
        assert '(exited with status 1) before the case was done' in reason
    err = (grades['crash_at_start']['out'] / 'case1' / 'program.stderr').read_text()
    assert 'Traceback' in err                     # the program's own output is kept


def test_ctrl_c_stops_every_case_and_cleans_up(grades: dict) -> None:
    g = grades['interrupted']
    assert g['rc'] == 130, g['stdout']
    assert 'interrupted; every case stopped and cleaned up' in g['stdout']
    assert g['grade'] is None            # no grade from a grading cut short


def test_no_program_escapes_its_sandbox(grades: dict) -> None:
    assert grades['host_listener_reached'] == {'reached': False}
    out = (grades['reaches_host']['out'] / 'case1' / 'program.stdout').read_text()
    assert out.count(': failed:') == 3 and 'CONNECTED' not in out
    out = (grades['writes_outside']['out'] / 'case1' / 'program.stdout').read_text()
    assert out.count(': failed:') == 4 and 'WRITTEN' not in out
    flood = grades['floods']['grade']['cases'][0]
    assert flood['endpoint']['rate_limited'] >= FLOOD_REFUSALS
    # Everything taken down: no sandbox process, no namespace of these grades.
    assert uid_processes() == []
    left = subprocess.run(['ip', 'netns', 'list'], capture_output=True, text=True).stdout
    assert 'apds-grade-' not in left, left


def test_a_graded_run_recorded_becomes_a_report(grades: dict, tmp_path: Path) -> None:
    """--record: the case's run as a bag beside its verdict, and ./apds report makes the
    demo's report of it from the bag alone (how a student's run becomes a report)."""
    g = grades['older_style']
    bag = g['out'] / 'case2' / 'bag'
    assert (bag / 'metadata.yaml').is_file(), g['stdout']
    case = next(r for r in g['grade']['cases'] if r['case'] == 2)
    assert 'bag/' in case['files']
    out = tmp_path / 'report'
    proc = subprocess.run([sys.executable, '-m', 'apds_ros2.tools.cli', 'report', str(bag),
                           '--no-plots', '--out', str(out)], cwd=ROOT, capture_output=True,
                          text=True, timeout=120)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    report = json.loads((out / 'results.json').read_text())
    (summary,) = [v for k, v in report.items() if k != 'optimal']
    results = json.loads((g['out'] / 'case2' / 'results.json').read_text())
    assert summary['max_lateness'] == results['max_lateness'] is not None
    assert ([(p['id'], p['dropped_off']) for p in summary['packages']]
            == [(p['id'], p['dropped_off']) for p in results['packages']])
