"""./apds bench: the benchmarks of bench/, each a script anyone can rerun on its own.

    ./apds bench                      every benchmark, in the order below
    ./apds bench speed latency        some of them
    ./apds bench --quick              fewer repetitions and shorter runs (a smoke run)

Each benchmark runs as its own process (``python bench/bench_<name>.py --out DIR``) in a DDS
domain claimed for this command (the lock files of scripts/domain.sh), writes
``DIR/<name>.json`` (every figure, with its command, target and whether it is met) and
``DIR/<name>.md`` (the table), and the tables are printed at the end and gathered in
``DIR/summary.md``. docs/performance.md explains every figure. Nothing here is a test: the
figures depend on the machine and its load, and no test asserts any of them.
"""

from __future__ import annotations

import argparse
import fcntl
import json
import os
import re
import statistics
import subprocess
import sys
import time
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import IO, Any

from apds_ros2 import constants as c

ROOT = Path(__file__).resolve().parents[2]
BENCH_DIR = ROOT / 'bench'
DEFAULT_OUT = Path('out') / 'bench'

# name -> (script in bench/, what it measures); `./apds bench` runs them in this order.
BENCHES: dict[str, tuple[str, str]] = {
    'scheduler': ('bench_scheduler.py', 'time per selection, HeapOrder against NaiveScan'),
    'tracking': ('bench_tracking.py', 'lap time and max |e| per controller; Table 1 with each'),
    'speed': ('bench_speed.py', 'lockstep Table 1 as a multiple of real time, per bring-up'),
    'resources': ('bench_resources.py', 'peak RSS and CPU time of the graph over Table 1'),
    'latency': ('bench_latency.py', 'realtime 2x: /displacement -> AGV reaction and command'),
    'realtime': ('bench_realtime_factor.py', "the simulator's achieved real-time factor"),
}

_lock: IO[str] | None = None     # the claimed domain's lock, held while this process lives


# --- helpers the bench scripts share --------------------------------------------------------
def lock_free_domain(exclude: Iterable[int] = ()) -> tuple[int, IO[str]]:
    """A ROS_DOMAIN_ID no other run on this machine holds, and its lock (scripts/domain.sh's
    lock files; held while the returned file stays open)."""
    skip = set(exclude)
    start = os.getpid() % 100 + 1
    for i in range(100):
        d = (start + i - 1) % 100 + 1
        if d in skip:
            continue
        try:
            f = open(f'/tmp/apds-ros-domain-{d}.lock', 'w')   # noqa: SIM115 - held open
        except OSError:
            continue
        try:
            fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            f.close()
            continue
        return d, f
    raise RuntimeError('no free ROS_DOMAIN_ID in 1..100')


def claim_domain() -> int:
    """Claim a free ROS_DOMAIN_ID for this process (held until it exits) and keep discovery
    on this host; children inherit both. APDS_DOMAIN_ID forces one."""
    global _lock
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    forced = os.environ.get('APDS_DOMAIN_ID')
    if forced:
        os.environ['ROS_DOMAIN_ID'] = forced
        return int(forced)
    if _lock is not None:
        return int(os.environ['ROS_DOMAIN_ID'])
    d, _lock = lock_free_domain()
    os.environ['ROS_DOMAIN_ID'] = str(d)
    return d


_extra_locks: list[IO[str]] = []


def second_domain() -> int:
    """Another free domain, held until this process exits: one process per node runs there,
    away from the nodes that in-process runs of this process leave behind (ApdsSystem.close
    does not destroy the lifecycle nodes; docs/performance.md)."""
    current = int(os.environ.get('ROS_DOMAIN_ID', '0'))
    d, lock = lock_free_domain(exclude=(current,))
    _extra_locks.append(lock)
    return d


def ensure_domain() -> int:
    """The domain to run in: the inherited one when ./apds bench claimed it, else a claim."""
    if os.environ.get('APDS_BENCH_DOMAIN_CLAIMED') == os.environ.get('ROS_DOMAIN_ID', '-'):
        os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
        return int(os.environ['ROS_DOMAIN_ID'])
    return claim_domain()


def spread(values: Iterable[float]) -> dict[str, Any]:
    """Best (minimum), median, worst and every value of repeated timings."""
    v = [float(x) for x in values]
    if not v:
        return {'n': 0, 'best': None, 'median': None, 'worst': None, 'runs': []}
    return {'n': len(v), 'best': min(v), 'median': statistics.median(v), 'worst': max(v),
            'runs': v}


def percentile(values: Sequence[float], q: float) -> float | None:
    """The q-quantile (0..1) by nearest rank; None for no values."""
    if not values:
        return None
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, max(0, round(q * (len(ordered) - 1))))]


def fmt(value: Any, digits: int = 1) -> str:
    if value is None:
        return '-'
    if isinstance(value, bool):
        return 'yes' if value else 'no'
    if isinstance(value, float):
        return f'{value:,.{digits}f}'
    return str(value)


def markdown_table(headers: Sequence[str], rows: Iterable[Sequence[Any]]) -> str:
    lines = ['| ' + ' | '.join(headers) + ' |', '|' + '---|' * len(headers)]
    lines += ['| ' + ' | '.join(str(c).replace('|', '\\|') for c in row) + ' |' for row in rows]
    return '\n'.join(lines) + '\n'


def figure(name: str, value: float | None, unit: str, command: str, *,
           target: str = '', met: bool | None = None, note: str = '') -> dict[str, Any]:
    """One reported figure: what, how much, the command that measures it, its target."""
    return {'figure': name, 'value': value, 'unit': unit, 'command': command,
            'target': target, 'met': met, 'note': note}


def figures_table(figures: Sequence[dict[str, Any]], digits: int = 1) -> str:
    return markdown_table(
        ('figure', 'value', 'target', 'met', 'command'),
        ((f['figure'], f'{fmt(f["value"], digits)} {f["unit"]}'.strip(), f['target'] or '-',
          '-' if f['met'] is None else ('**yes**' if f['met'] else '**no**'),
          f'`{f["command"]}`') for f in figures))


def machine() -> dict[str, Any]:
    """What the figures were measured on, and how busy it was."""
    load = os.getloadavg()
    return {'cpus': os.cpu_count(), 'load_average_1_5_15': [round(x, 2) for x in load],
            'python': sys.version.split()[0], 'rmw': os.environ.get('RMW_IMPLEMENTATION', ''),
            'when': time.strftime('%Y-%m-%d %H:%M:%S')}


def write_result(out: str | Path, name: str, result: dict[str, Any], markdown: str) -> None:
    """out/<name>.json and out/<name>.md; prints the table."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    result = {'name': name, 'machine': machine(), **result}
    (out / f'{name}.json').write_text(json.dumps(result, indent=1, sort_keys=True) + '\n')
    (out / f'{name}.md').write_text(markdown)
    print(markdown, flush=True)


def bench_args(name: str, description: str, argv: Sequence[str] | None) -> argparse.ArgumentParser:
    """The options every bench script takes (its own are added by the caller)."""
    p = argparse.ArgumentParser(prog=f'python bench/{BENCHES[name][0]}', description=description)
    p.add_argument('--out', default=str(DEFAULT_OUT),
                   help=f'write {name}.json and {name}.md here (default {DEFAULT_OUT})')
    p.add_argument('--quick', action='store_true',
                   help='fewer repetitions and shorter runs: a smoke run, not the figures')
    return p


# --- the realtime-factor benchmark (a plain script that prints its figures) ----------------
def _realtime(out: Path, quick: bool) -> int:
    cmd = './apds bench realtime'
    figures, runs = [], {}
    for executor in (c.EVENTS_EXECUTOR,) if quick else c.EXECUTORS:
        proc = subprocess.run([sys.executable, str(BENCH_DIR / BENCHES['realtime'][0]),
                               '--executor', executor], capture_output=True, text=True,
                              cwd=ROOT)
        text = proc.stdout
        print(text, end='', flush=True)
        factor = re.search(r'achieved factor\s+([\d.]+)', text)
        period = re.search(r'p50 ([\d.]+)\s+p99 ([\d.]+)\s+max ([\d.]+)', text)
        runs[executor] = {'returncode': proc.returncode, 'output': text,
                          'stderr_tail': proc.stderr[-2000:]}
        if factor is None or period is None:
            figures.append(figure(f'achieved real-time factor ({executor})', None, 'x', cmd,
                                  note=f'no figures (exit {proc.returncode})'))
            continue
        f = float(factor.group(1))
        p50, p99, worst = (float(x) for x in period.groups())
        runs[executor].update(factor=f, period_ms={'p50': p50, 'p99': p99, 'max': worst})
        figures.append(figure(f'achieved real-time factor, requested 2.0 ({executor})', f, 'x',
                              cmd, target='2.0 +- 1 %', met=abs(f - 2.0) <= 0.02))
        figures.append(figure(f'step period p99 ({executor}; nominal 50 ms)', p99, 'ms', cmd))
        figures.append(figure(f'step period max ({executor})', worst, 'ms', cmd))
    md = ('## Realtime factor (bench/bench_realtime_factor.py, 60 sim s of drive_60s.yaml)\n\n'
          + figures_table(figures, 3))
    write_result(out, 'realtime', {'command': cmd, 'figures': figures, 'runs': runs}, md)
    return 0 if all(r['returncode'] == 0 for r in runs.values()) else 1


def main(argv: Sequence[str] | None = None, prog: str = './apds bench') -> int:
    from apds_ros2.tools.options import command_parser, output_folder
    p = command_parser(
        prog, __doc__.split('\n\n')[0],
        epilog='benchmarks:\n' + '\n'.join(f'  {n:<10} {s}' for n, (_, s) in BENCHES.items()))
    p.add_argument('names', nargs='*', metavar='name', help='benchmarks to run (default: all)')
    p.add_argument('--out', default=str(DEFAULT_OUT),
                   help=f'folder for the JSON and Markdown results (default {DEFAULT_OUT})')
    p.add_argument('--quick', action='store_true',
                   help='fewer repetitions and shorter runs (a smoke run, not the figures)')
    args = p.parse_args(list(argv or []))
    unknown = [n for n in args.names if n not in BENCHES]
    if unknown:
        p.error(f'argument name: unknown benchmark(s) {", ".join(unknown)}; choose from '
                f'{", ".join(BENCHES)}')
    names = args.names or list(BENCHES)
    out = output_folder(args.out)
    domain = claim_domain()
    os.environ['APDS_BENCH_DOMAIN_CLAIMED'] = str(domain)
    print(f'[apds bench] ROS_DOMAIN_ID={domain}, discovery localhost only; results in {out}/',
          flush=True)
    status = {}
    for name in names:
        started = time.monotonic()
        print(f'\n[apds bench] {name}: {BENCHES[name][1]}', flush=True)
        if name == 'realtime':
            rc = _realtime(out, args.quick)
        else:
            cmd = [sys.executable, str(BENCH_DIR / BENCHES[name][0]), '--out', str(out)]
            rc = subprocess.run(cmd + (['--quick'] if args.quick else []), cwd=ROOT).returncode
        status[name] = rc
        print(f'[apds bench] {name}: exit {rc} after {time.monotonic() - started:.0f} s',
              flush=True)
    tables = [(out / f'{n}.md').read_text() for n in names if (out / f'{n}.md').is_file()]
    summary = (f'# ./apds bench ({time.strftime("%Y-%m-%d %H:%M")}; '
               f'{os.cpu_count()} CPUs, load {os.getloadavg()[0]:.1f})\n\n' + '\n'.join(tables))
    (out / 'summary.md').write_text(summary)
    print('\n' + summary, flush=True)
    failed = [n for n, rc in status.items() if rc != 0]
    if failed:
        print(f'[apds bench] failed: {", ".join(failed)}', file=sys.stderr)
    return 1 if failed else 0


if __name__ == '__main__':
    sys.exit(main(sys.argv[1:]))
