"""The property tests' cases, as run: every property test (``./apds test -m fuzz``) at one
APDS_FUZZ_SCALE, each one's cases counted from hypothesis' own statistics (not its
``max_examples`` cap; test/kit/fuzz.py), with what the DDS tests count of their own
(messages sent, accepted, refused). Writes fuzz.json and fuzz.md through
apds_ros2/tools/bench.py's write_result; with --docs also the table of docs/reliability.md
between its ``<!-- figures:fuzz -->`` markers.

    python bench/bench_fuzz.py --out bench/results --docs     # scale 1: the quoted figures
    python bench/bench_fuzz.py --quick --out out/bench        # scale 0.3 (CI's): a smoke run
    python bench/bench_fuzz.py --scale 0.01 test/system/test_fuzz_inputs.py   # some tests

Exit status 1 when a property test failed or a property test ran no case.
"""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
import tempfile
from collections import defaultdict
from pathlib import Path
from typing import Any

from apds_ros2.tools.bench import (
    DEFAULT_OUT,
    ROOT,
    figure,
    load_now,
    markdown_table,
    measured,
    write_result,
)
from apds_ros2.tools.options import command_parser, exit_guarded, positive

NAME = 'fuzz'
DOCS = ROOT / 'docs' / 'reliability.md'
BEGIN, END = '<!-- figures:fuzz -->', '<!-- /figures -->'
QUICK_SCALE = 0.3              # CI's: some properties need that many cases to tell


def run_suite(scale: float, paths: list[str]) -> tuple[int, dict[str, Any]]:
    """``./apds test -m fuzz [paths]`` at ``scale`` (its own DDS domain); pytest's status and
    the report."""
    with tempfile.TemporaryDirectory(prefix='apds-fuzz-') as tmp:
        report = Path(tmp) / 'cases.json'
        env = {**os.environ, 'APDS_FUZZ_SCALE': f'{scale:g}', 'APDS_FUZZ_REPORT': str(report)}
        rc = subprocess.run(['bash', str(ROOT / 'scripts' / 'run_tests.sh'), '-m', 'fuzz', '-q',
                             '-p', 'no:cacheprovider', *paths], cwd=ROOT, env=env).returncode
        return rc, (json.loads(report.read_text()) if report.is_file() else {'tests': {}})


def label(nodeid: str) -> tuple[str, str]:
    """'test/x/test_y.py::test_z[p]' -> ('test/x/test_y.py', 'z [p]')."""
    module, _, test = nodeid.partition('::')
    test = test.replace('::runTest', '').removeprefix('test_')
    name, _, param = test.partition('[')
    text = name.replace('_', ' ')
    return module, text + (f' [{param.rstrip("]")}]' if param else '')


def noted(figures: dict[str, Any]) -> str:
    """A test's own figures, e.g. '/addRequest 721 accepted / 1636 refused, steps 900'."""
    parts = []
    for key, value in sorted(figures.items()):
        if isinstance(value, dict):
            parts.append(f'{key} ' + ' / '.join(f'{v:,} {k}' for k, v in sorted(value.items())))
        else:
            parts.append(f'{key.replace("_", " ")} {value:,}')
    return '; '.join(parts)


def messages(tests: dict[str, Any]) -> int:
    """The messages the DDS property tests sent (every count they noted as accepted or
    refused)."""
    total = 0
    for run in tests.values():
        for value in run.get('noted', {}).values():
            if isinstance(value, dict):
                total += sum(v for k, v in value.items() if k in ('accepted', 'refused'))
        if {'refused', 'switched', 'unchanged'} <= set(run.get('noted', {})):
            total += sum(run['noted'][k] for k in ('refused', 'switched', 'unchanged'))
    return total


def cap_of(stopped_because: str) -> int | None:
    """The cap of a property run inside a test (hypothesis says 'settings.max_examples=N')."""
    found = re.search(r'max_examples=(\d+)', stopped_because)
    return int(found.group(1)) if found else None


def render(doc: dict[str, Any]) -> str:
    """The table of every property test's cases (docs/reliability.md, fuzz.md)."""
    run = doc['runs'][0]
    tests = run['tests']
    rows = []
    for nodeid in sorted(tests):
        t = tests[nodeid]
        module, text = label(nodeid)
        cap = t.get('max_examples') or cap_of(t.get('stopped_because', ''))
        hypothesis = bool(t.get('properties'))
        rows.append((text, f'{t["cases"]:,}' if hypothesis else '-', f'{cap:,}' if cap else '-',
                     f'{t["invalid"]:,}' if hypothesis else '-',
                     noted(t.get('noted', {})) or '-', f'`{module}`'))
    head = (f'Every property test at APDS_FUZZ_SCALE={run["scale"]:g}, fixed seeds: the cases '
            f'each ran, from hypothesis\' statistics (`{doc["command"]}`; '
            f'bench/results/fuzz.json).\n\n')
    return head + markdown_table(
        ('property', 'cases run', 'at most', 'invalid (discarded)', 'its own counts', 'test'),
        rows)


def replace_block(text: str, block: str) -> str:
    """``text`` with what lies between the fuzz markers replaced by ``block``."""
    pattern = re.compile(re.escape(BEGIN) + r'.*?' + re.escape(END), re.S)
    if not pattern.search(text):
        raise ValueError(f'{DOCS}: no {BEGIN} ... {END} block')
    return pattern.sub(lambda _: f'{BEGIN}\n{block}{END}', text, count=1)


def problems(rc: int, tests: dict[str, Any]) -> list[str]:
    """Why the run cannot stand as figures: no test, a failure, a property that ran no case."""
    if not tests:
        return ['no property test reported its cases']
    out = [f'{t}: {r.get("outcome")}' for t, r in tests.items() if r.get('outcome') != 'passed']
    out += [f'{t}: ran no case' for t, r in tests.items() if r.get('properties') and
            not r.get('cases')]
    if rc != 0:
        out.append(f'pytest exit status {rc}')
    return out


def main(argv: list[str] | None = None, prog: str = 'python bench/bench_fuzz.py') -> int:
    p = command_parser(prog, __doc__.split('\n\n')[0])
    p.add_argument('--out', default=str(DEFAULT_OUT),
                   help=f'write fuzz.json and fuzz.md here (default {DEFAULT_OUT})')
    p.add_argument('--quick', action='store_true',
                   help=f'a smoke run: APDS_FUZZ_SCALE={QUICK_SCALE:g} unless --scale is given')
    p.add_argument('--scale', type=positive, default=None,
                   help='APDS_FUZZ_SCALE (default 1: the case counts the docs quote)')
    p.add_argument('--docs', action='store_true',
                   help=f'also write the table into {DOCS.relative_to(ROOT)} (every test only)')
    p.add_argument('paths', nargs='*', metavar='test',
                   help='only these test files or ids (default: every property test)')
    args = p.parse_args(argv)
    if args.docs and args.paths:
        p.error('argument --docs: the docs quote every property test; name no test')
    scale = args.scale or (QUICK_SCALE if args.quick else 1.0)
    started = load_now()
    rc, report = run_suite(scale, args.paths)
    tests = report.get('tests', {})
    cmd = ' '.join(['python bench/bench_fuzz.py', *(argv if argv is not None else sys.argv[1:])])
    by_module: dict[str, int] = defaultdict(int)
    for nodeid, t in tests.items():
        by_module[label(nodeid)[0]] += t.get('cases', 0)
    total = sum(by_module.values())
    properties = sum(1 for t in tests.values() if t.get('properties'))
    figures = [
        figure(f'property-test cases run ({properties} properties, fixed seeds, scale '
               f'{scale:g}; no crash, every refusal with its reason)', total, 'cases', cmd,
               readme='reliability'),
        figure('messages sent over DDS by the property tests (/addRequest, /pickup, '
               '/delivered, velocities, /algorithm)', messages(tests), 'messages', cmd,
               readme='reliability'),
        *(figure(f'property-test cases run, {module}', n, 'cases', cmd)
          for module, n in sorted(by_module.items()))]
    doc = {'command': cmd, 'figures': figures,
           'runs': [measured({'scale': scale, 'pytest_exit': rc, 'tests': tests}, started)]}
    markdown = '## Property tests: the cases run\n\n' + render(doc)
    write_result(args.out, NAME, doc, markdown)
    wrong = problems(rc, tests)
    if args.docs and not wrong:        # a failed run is recorded, never quoted
        DOCS.write_text(replace_block(DOCS.read_text(), render(doc)))
    if wrong:
        print(f'{prog}: {len(wrong)} problem(s): {"; ".join(wrong[:5])}', file=sys.stderr)
        return 1
    return 0


if __name__ == '__main__':
    exit_guarded(main, 'python bench/bench_fuzz.py')
