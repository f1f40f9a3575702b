"""What a grade leaves behind: grade.json (the machine's record), report.md (the student's),
junit.xml (one testcase per case, for a course's CI), and for a folder of submissions one
summary table and CSV. Pure formatting of the case records; the files are written here.
"""

from __future__ import annotations

import csv
import json
import xml.etree.ElementTree as ET
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from apds_ros2.grade.cases import CASES, MAX_POINTS

Record = dict[str, Any]


def grade_record(program: str, records: Sequence[Record]) -> dict[str, Any]:
    """grade.json's content: the program, its points of 55, a record per case run."""
    cases = sorted(records, key=lambda r: r['case'])
    return {'program': program, 'points': sum(r['points'] for r in cases),
            'max_points': MAX_POINTS, 'cases_run': [r['case'] for r in cases],
            'cases': [{'case': r['case'], 'title': r['title'], 'passed': r['passed'],
                       'points': r['points'], 'max_points': r['max_points'],
                       'reason': r['reason'], 'decided_at': r.get('decided_at'),
                       **{k: r[k] for k in ('wall_s', 'exit', 'endpoint', 'evidence', 'files',
                                            'folder')
                          if k in r}}
                      for r in cases]}


def table(grade: dict[str, Any]) -> str:
    """The table printed at the end and put in report.md (markdown)."""
    rows = ['| case | what | verdict | points | reason |', '|---|---|---|---|---|']
    for r in grade['cases']:
        rows.append(f'| {r["case"]} | {r["title"]} | {"PASS" if r["passed"] else "FAIL"} | '
                    f'{r["points"]}/{r["max_points"]} | {_cell(r["reason"])} |')
    rows.append(f'| | **total** | | **{grade["points"]}/{grade["max_points"]}** | '
                f'{_run_note(grade)} |')
    return '\n'.join(rows)


def _cell(text: str) -> str:
    return text.replace('|', '\\|').replace('\n', ' ')


def _run_note(grade: dict[str, Any]) -> str:
    missing = [c.number for c in CASES if c.number not in grade['cases_run']]
    return f'cases {", ".join(map(str, missing))} not run' if missing else ''


def report_md(grade: dict[str, Any]) -> str:
    """report.md: the table, then per case the spec's words, the evidence and its files."""
    spec = {c.number: c for c in CASES}
    out = [f'# Grade: {grade["program"]}', '',
           f'**{grade["points"]} of {grade["max_points"]} points** for functionality, the '
           "spec's five test cases (docs/grading.md has the rules).", '', table(grade), '']
    for r in grade['cases']:
        c = spec[r['case']]
        ev = r.get('evidence', {})
        out += [f'## Case {c.number}: {c.title} ({r["points"]}/{r["max_points"]})', '',
                f'> {c.spec}', '',
                f'- verdict: **{"PASS" if r["passed"] else "FAIL"}** at '
                f'{_num(r.get("decided_at"))} s: {r["reason"]}',
                f'- the program: {r.get("exit", "?")}; requests answered '
                f'{r.get("endpoint", {}).get("requests", 0):,}',
                f'- max |e| {_num(ev.get("max_abs_e"))} ft; '
                f'{_num(ev.get("time_beyond_half_width"))} s beyond the half-width; '
                f'refusals {ev.get("refusals", 0)}']
        for p in ev.get('packages', []):
            out.append(f'  - package {p["id"]} to house {p["house"]}: arrived {_num(p["arrival"])}'
                       f' s, picked up {_num(p["picked_up"])} s, delivered '
                       f'{_num(p["dropped_off"])} s (deadline {_num(p["deadline"])} s)')
        folder = r.get('folder', f'case{c.number}')
        files = ', '.join(f'[{f}]({folder}/{f})' for f in r.get('files', []))
        out += [f'- files: {files}', '']
    return '\n'.join(out)


def _num(v: Any) -> str:
    return '-' if v is None else f'{v:.1f}' if isinstance(v, float) else str(v)


def junit_xml(grade: dict[str, Any]) -> str:
    """One testsuite (in the usual testsuites root), one testcase per case; a failed case
    carries its reason as the failure's message."""
    cases = grade['cases']
    failures = sum(not r['passed'] for r in cases)
    root = ET.Element('testsuites', name='apds-grade', tests=str(len(cases)),
                      failures=str(failures), errors='0')
    suite = ET.SubElement(root, 'testsuite', name='apds-grade', tests=str(len(cases)),
                          failures=str(failures), errors='0')
    suite.set('points', str(grade['points']))
    suite.set('max_points', str(grade['max_points']))
    for r in cases:
        tc = ET.SubElement(suite, 'testcase', classname=f'apds_grade.{_ident(grade["program"])}',
                           name=f'case{r["case"]}: {r["title"]}',
                           time=f'{float(r.get("wall_s") or 0.0):.1f}')
        if not r['passed']:
            f = ET.SubElement(tc, 'failure', message=r['reason'])
            f.text = r['reason']
        else:
            out = ET.SubElement(tc, 'system-out')
            out.text = r['reason']
    ET.indent(root)
    return '<?xml version="1.0" encoding="utf-8"?>\n' + ET.tostring(root, 'unicode') + '\n'


def _ident(text: str) -> str:
    return ''.join(ch if ch.isalnum() else '_' for ch in Path(text).name or text)[:60] or 'program'


def write_grade(out: Path, grade: dict[str, Any]) -> None:
    out.mkdir(parents=True, exist_ok=True)
    (out / 'grade.json').write_text(json.dumps(grade, indent=1) + '\n')
    (out / 'report.md').write_text(report_md(grade) + '\n')
    (out / 'junit.xml').write_text(junit_xml(grade))


def summary_rows(grades: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    rows = []
    for g in grades:
        row: dict[str, Any] = {'program': g['program'], 'points': g['points'],
                               'max_points': g['max_points']}
        by_case = {r['case']: r for r in g['cases']}
        for c in CASES:
            r = by_case.get(c.number)
            row[f'case{c.number}'] = '' if r is None else r['points']
            row[f'case{c.number}_reason'] = '' if r is None else r['reason']
        rows.append(row)
    return rows


def write_summary(out: Path, grades: Sequence[dict[str, Any]]) -> str:
    """summary.csv (a row per program) and summary.md; returns the table printed."""
    rows = summary_rows(grades)
    out.mkdir(parents=True, exist_ok=True)
    with open(out / 'summary.csv', 'w', newline='') as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]) if rows else ['program'])
        w.writeheader()
        w.writerows(rows)
    head = '| program | ' + ' | '.join(f'case {c.number} ({c.points})' for c in CASES) + \
        ' | points |'
    lines = [head, '|---' * (len(CASES) + 2) + '|']
    for r in rows:
        cells = ' | '.join(str(r[f'case{c.number}']) if r[f'case{c.number}'] != '' else '-'
                           for c in CASES)
        lines.append(f'| {r["program"]} | {cells} | {r["points"]}/{r["max_points"]} |')
    text = '\n'.join(lines)
    (out / 'summary.md').write_text(text + '\n')
    return text
