"""The grade's files read back by independent readers: grade.json by json, junit.xml by
junitparser (what CI dashboards use), summary.csv by csv; and the command line's refusals."""

from __future__ import annotations

import csv
import json
import subprocess
import sys
from pathlib import Path

import pytest
from junitparser import Failure, JUnitXml

from apds_ros2.grade.report import grade_record, write_grade, write_summary
from apds_ros2.tools.grade import submissions

pytestmark = pytest.mark.unit


def record(case: int, passed: bool, points: int, reason: str) -> dict:
    return {'case': case, 'title': f'title {case}', 'max_points': points, 'passed': passed,
            'points': points if passed else 0, 'reason': reason, 'decided_at': 12.5,
            'exit': 'exited with status 0', 'endpoint': {'requests': 100},
            'evidence': {'packages': [], 'max_abs_e': 3.0}, 'files': ['events.txt'],
            'folder': f'case{case}'}


def test_grade_json_junit_and_report_say_the_same(tmp_path: Path) -> None:
    grade = grade_record('student.py', [record(2, False, 10, 'package 1 was never delivered'),
                                        record(1, True, 10, 'a full lap')])
    write_grade(tmp_path, grade)
    data = json.loads((tmp_path / 'grade.json').read_text())
    assert data['program'] == 'student.py' and data['points'] == 10
    assert data['max_points'] == 55
    assert [(c['case'], c['passed'], c['points']) for c in data['cases']] == [
        (1, True, 10), (2, False, 0)]
    assert all(c['reason'] for c in data['cases'])
    xml = JUnitXml.fromfile(str(tmp_path / 'junit.xml'))
    [suite] = list(xml)
    cases = list(suite)
    assert len(cases) == 2 and suite.tests == 2 and suite.failures == 1
    failed = [tc for tc in cases if tc.result]
    assert len(failed) == 1 and failed[0].name.startswith('case2')
    assert isinstance(failed[0].result[0], Failure)
    assert failed[0].result[0].message == 'package 1 was never delivered'
    md = (tmp_path / 'report.md').read_text()
    assert '**10 of 55 points**' in md and 'cases 3, 4, 5 not run' in md
    assert '| 2 | title 2 | FAIL | 0/10 | package 1 was never delivered |' in md


def test_a_folder_of_submissions_gives_one_csv(tmp_path: Path) -> None:
    grades = [grade_record('a/', [record(1, True, 10, 'lap')]),
              grade_record('b/', [record(1, False, 10, 'the program ended')])]
    text = write_summary(tmp_path, grades)
    rows = list(csv.DictReader((tmp_path / 'summary.csv').open()))
    assert [(r['program'], r['points'], r['case1'], r['case2']) for r in rows] == [
        ('a/', '10', '10', ''), ('b/', '0', '0', '')]
    assert rows[1]['case1_reason'] == 'the program ended'
    assert '| a/ | 10 | - | - | - | - | 10/55 |' in text


def test_which_file_a_folder_runs(tmp_path: Path) -> None:
    one = tmp_path / 'one'
    one.mkdir()
    (one / 'ros_shim.py').write_text('')
    (one / 'apds.py').write_text('')
    args = type('A', (), {'command': '', 'programs': [str(one)], 'entry': '', 'apds': False})()
    [sub] = submissions(args)
    assert sub.entry == 'apds.py' and sub.whole
    (one / 'helper.py').write_text('')
    with pytest.raises(ValueError, match=r'which file is the program.*apds\.py, helper\.py'):
        submissions(args)
    args.entry = 'apds.py'
    assert submissions(args)[0].entry == 'apds.py'
    args.programs, args.entry = [str(one / 'apds.py')], ''
    [sub] = submissions(args)
    assert sub.entry == 'apds.py' and not sub.whole


@pytest.mark.parametrize('argv, says', [
    ([], 'no PROGRAM given'),
    (['nothing-here.py'], 'nothing-here.py: no such file or folder'),
    (['--cases', '1,9', 'x.py'], 'no case 9: the cases are 1-5'),
    (['--cases', 'all', 'x.py'], '--cases: a comma-separated list'),
    (['--timeout', '-3', 'x.py'], '--timeout'),
    (['--command', 'true', 'x.py'], 'give one of PROGRAMs, --command CMD or --apds'),
    (['--apds', 'x.py'], 'give one of PROGRAMs, --command CMD or --apds'),
    (['README.md'], 'README.md: not a .py file'),
])
def test_bad_command_lines_get_one_line_and_status_2(argv: list[str], says: str) -> None:
    root = Path(__file__).resolve().parents[2]
    p = subprocess.run([sys.executable, '-m', 'apds_ros2.tools.cli', 'grade', *argv],
                       capture_output=True, text=True, cwd=root, timeout=60)
    assert p.returncode == 2, p.stderr
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and says in lines[0], p.stderr
    assert 'Traceback' not in p.stderr
