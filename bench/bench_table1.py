"""Table 1 as ``./apds demo`` computes it: the demo itself (lockstep, FCFS then EDF, its own
code path through apds_ros2/tools/cli.py; no pictures, which change no number), and its
results.json kept as README's Table 1. Lockstep makes it deterministic: the same numbers on
every run and every machine, so --quick runs the same.

    python bench/bench_table1.py [--out out/bench] [--quick]
"""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
from pathlib import Path

from apds_ros2 import constants as c
from apds_ros2.tools.bench import (
    ROOT,
    bench_args,
    ensure_domain,
    figure,
    figures_table,
    load_now,
    measured,
    require_samples,
    write_result,
)

COMMAND = './apds demo'
DEMO = ['demo', '--no-plots']


def run_demo() -> tuple[int, dict, list[str]]:
    """The demo's exit status, its results.json and its output, in a process of its own."""
    with tempfile.TemporaryDirectory(prefix='apds-table1-') as tmp:
        proc = subprocess.run([sys.executable, '-m', 'apds_ros2.tools.cli', *DEMO,
                               '--out', tmp], cwd=ROOT, capture_output=True, text=True)
        results = Path(tmp) / 'results.json'
        doc = json.loads(results.read_text()) if results.is_file() else {}
        lines = [line for line in proc.stdout.splitlines() if tmp not in line]
    return proc.returncode, doc, lines


def main(argv: list[str] | None = None) -> int:
    p = bench_args('table1', __doc__.split('\n\n')[0], argv)
    args = p.parse_args(argv)
    ensure_domain()
    started = load_now()
    returncode, doc, output = run_demo()
    by_alg = {alg: doc[alg] for alg in c.ALGORITHMS if alg in doc}
    require_samples('algorithms in the demo\'s results.json', len(by_alg), len(c.ALGORITHMS))
    for alg, r in by_alg.items():
        require_samples(f'packages in the {alg} run', len(r['packages']), 1)
    figures = []
    for alg, r in by_alg.items():
        done = sum(p['dropped_off'] is not None for p in r['packages'])
        figures += [
            figure(f'Table 1 {alg}: delivered', done, f'of {len(r["packages"])}', COMMAND,
                   target='all', met=done == len(r['packages'])),
            figure(f'Table 1 {alg}: max lateness', r['max_lateness'], 's', COMMAND),
            figure(f'Table 1 {alg}: makespan', r['makespan'], 's', COMMAND)]
    from apds_ros2.report.table import markdown
    md = ('## Table 1 (`./apds demo`, lockstep)\n\n' + markdown(by_alg) + '\n'
          + figures_table(figures))
    run = measured({'returncode': returncode, 'output_tail': output[-16:]}, started)
    write_result(args.out, 'table1',
                 {'figures': figures, 'results': by_alg, 'algorithms': list(by_alg),
                  'demo': ['./apds', *DEMO],
                  'runs': [run]}, md)
    return 0


if __name__ == '__main__':
    sys.exit(main(sys.argv[1:]))
