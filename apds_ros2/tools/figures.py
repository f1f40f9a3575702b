"""README's, docs/performance.md's and docs/scheduling.md's figure tables, generated from the
committed raw results (bench/results/<name>.json, written by
``./apds bench --out bench/results``), so that no figure in them is typed by hand.

A generated block sits between two markers; everything else in a document is left alone:

    <!-- figures:performance -->     every figure whose ``readme`` is 'performance', from every
    ...                              result file (and from the files named after it, all their
    <!-- /figures -->                figures when none of them carries a ``readme``)
    <!-- figures:table1 -->          Table 1 from table1.json, as ./apds demo renders it
    <!-- figures:bench speed -->     every figure of speed.json, with where it was measured
    <!-- figures:details speed -->   speed.json's own tables (its Markdown, less the heading
                                     and the figures table)
    <!-- figures:all -->             for every benchmark of ./apds bench with a result file:
                                     its figures, where they were measured, its own tables

Every file a marker names must exist (the check fails otherwise). A figure row shows the
figure, its value with its unit and note, its target, the 1-minute load it ran at, and the
command that measures it.

    python -m apds_ros2.tools.figures [--check] [--results bench/results]
    ./apds bench --readme            (the same; --check only compares)
"""

from __future__ import annotations

import argparse
import json
import re
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from apds_ros2.tools.bench import BENCHES, RESULTS_DIR, ROOT

DOCUMENTS = ('README.md', 'docs/performance.md', 'docs/scheduling.md')
BLOCK = re.compile(r'(<!-- figures:(?P<spec>[^>]*?) -->\n)(?P<body>.*?)(<!-- /figures -->)',
                   re.S)
# README's order: what a user asks first (how fast, how prompt), then the rest.
README_ORDER = ('speed', 'latency', 'tracking', 'scheduler', 'resources', 'shim', 'realtime')
FIGURES_HEADER = '| figure | value | target | met | command |'   # bench.figures_table's
Results = Mapping[str, Mapping[str, Any]]


class FiguresError(Exception):
    """A marker that cannot be filled: a missing result file, or an unknown kind."""


def load_results(folder: Path) -> dict[str, dict[str, Any]]:
    """Every result file of ``folder`` by name, in ./apds bench's order, then the others."""
    files = {p.stem: p for p in sorted(folder.glob('*.json'))}
    order = [n for n in BENCHES if n in files] + [n for n in files if n not in BENCHES]
    return {n: json.loads(files[n].read_text()) for n in order}


def rank(name: str) -> tuple[int, str]:
    return (README_ORDER.index(name) if name in README_ORDER else len(README_ORDER), name)


def number(value: Any) -> str:
    """A figure's value with the digits it deserves."""
    if value is None:
        return '-'
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return str(value)
    if isinstance(value, int):
        return f'{value:,}'
    magnitude = abs(value)
    digits = 0 if magnitude >= 1000 else 1 if magnitude >= 10 else 2 if magnitude >= 1 else 3
    return f'{value:,.{digits}f}'


def load_text(f: Mapping[str, Any], result: Mapping[str, Any]) -> str:
    lo, hi = f.get('load') or (result['machine']['load_1_5_15_start'][0],
                                result['machine']['load_1_5_15_end'][0])
    lo, hi = min(lo, hi), max(lo, hi)
    return f'{lo:.1f}' if f'{lo:.1f}' == f'{hi:.1f}' else f'{lo:.1f}-{hi:.1f}'


def cell(text: str) -> str:
    return text.replace('|', '\\|').replace('\n', ' ')


def figure_row(f: Mapping[str, Any], result: Mapping[str, Any]) -> str:
    measured = f'{number(f["value"])} {f["unit"]}'.strip()
    if f.get('note'):
        measured += f' ({f["note"]})'
    target = f.get('target') or '-'
    if f.get('met') is not None:
        target += ': met' if f['met'] else ': **not met**'
    return (f'| {cell(f["figure"])} | {cell(measured)} | {cell(target)} | '
            f'{load_text(f, result)} | `{f["command"]}` |')


def figure_table(rows: Sequence[str]) -> str:
    head = ['| figure | measured | target | load | command |', '|---|---|---|---|---|']
    if not rows:
        return '_No result file in bench/results/ has figures for this table yet._\n'
    return '\n'.join(head + list(rows)) + '\n'


def need(results: Results, name: str, spec: str) -> Mapping[str, Any]:
    if name not in results:
        raise FiguresError(f'{RESULTS_DIR}/{name}.json is missing (named by the marker '
                           f'"figures:{spec}"): run ./apds bench {name} --out {RESULTS_DIR}')
    return results[name]


def provenance(result: Mapping[str, Any]) -> str:
    m, c = result['machine'], result['commit']
    head = (c.get('head') or 'unknown')[:10] + (' (with changes)' if c.get('dirty') else '')
    return (f'Measured {m["date"]} at {head}, {m["cores"]} cores, 1-minute load '
            f'{m["load_1_5_15_start"][0]:.1f} at the start and {m["load_1_5_15_end"][0]:.1f} at '
            f'the end; `{result["command"]}`.\n\n')


def details(result: Mapping[str, Any]) -> str:
    """A bench's own Markdown, less its heading and its figures table."""
    lines = result.get('markdown', '').splitlines()
    if lines and lines[0].startswith('## '):
        lines = lines[1:]
    out, skipping = [], False
    for line in lines:
        if line.startswith(FIGURES_HEADER):
            skipping = True
        elif skipping and not line.startswith('|'):
            skipping = False
        if not skipping:
            out.append('#' + line if line.startswith('### ') else line)
    body = '\n'.join(out).strip('\n')
    return body + '\n' if body else ''


def section(name: str, result: Mapping[str, Any]) -> str:
    """One benchmark's figures, where they were measured, and its own tables."""
    return (f'### {name}: {BENCHES[name][1]}\n\n' + provenance(result)
            + figure_table([figure_row(f, result) for f in result['figures']]) + '\n'
            + details(result))


def render(spec: str, results: Results) -> str:
    kind, *names = spec.split()
    if kind == 'table1':
        from apds_ros2.report.table import markdown
        result = need(results, 'table1', spec)
        by_alg = result['results']          # in the demo's order (the file's keys are sorted)
        return markdown({alg: by_alg[alg] for alg in result.get('algorithms', by_alg)})
    if kind == 'all':
        return '\n'.join(section(name, results[name]) for name in BENCHES if name in results)
    if kind in ('bench', 'details'):
        if len(names) != 1:
            raise FiguresError(f'marker "figures:{spec}": name one result file')
        result = need(results, names[0], spec)
        if kind == 'details':
            return details(result)
        return provenance(result) + figure_table(
            [figure_row(f, result) for f in result['figures']])
    for name in names:
        need(results, name, spec)
    rows = []
    for name, result in sorted(results.items(), key=lambda kv: rank(kv[0])):
        chosen = [f for f in result['figures'] if f.get('readme') == kind]
        if name in names and not any(f.get('readme') for f in result['figures']):
            chosen = list(result['figures'])
        rows += [figure_row(f, result) for f in chosen]
    return figure_table(rows)


def regenerate(text: str, results: Results) -> str:
    """``text`` with every marked block rendered anew from ``results``."""
    return BLOCK.sub(lambda m: m.group(1) + render(m.group('spec').strip(), results)
                     + m.group(4), text)


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog='python -m apds_ros2.tools.figures',
                                description=__doc__.split('\n\n')[0])
    p.add_argument('--check', action='store_true',
                   help='write nothing; exit 1 if a document differs from its results')
    p.add_argument('--results', default=str(ROOT / RESULTS_DIR), help=argparse.SUPPRESS)
    args = p.parse_args(list(sys.argv[1:] if argv is None else argv))
    results = load_results(Path(args.results))
    stale = []
    for doc in DOCUMENTS:
        path = ROOT / doc
        text = path.read_text()
        try:
            new = regenerate(text, results)
        except FiguresError as exc:
            print(f'{doc}: {exc}', file=sys.stderr)
            return 1
        if new != text:
            stale.append(doc)
            if not args.check:
                path.write_text(new)
    if args.check and stale:
        print(f'{", ".join(stale)}: not what {RESULTS_DIR}/ gives; ./apds bench --readme '
              'writes it', file=sys.stderr)
        return 1
    print(f'{", ".join(stale)}: written from {RESULTS_DIR}/' if stale else
          f'{", ".join(DOCUMENTS)}: as {RESULTS_DIR}/ gives them')
    return 0


if __name__ == '__main__':
    sys.exit(main())
