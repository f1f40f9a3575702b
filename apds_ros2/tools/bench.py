"""./apds bench: the benchmarks of bench/, each a script anyone can rerun on its own.

    ./apds bench --out bench/results  every benchmark, in the order below: every figure anew
    ./apds bench speed latency        some of them (default folder out/bench)
    ./apds bench --quick              one repetition, short scenarios (the suite's smoke run)
    ./apds bench --load 5             every benchmark with busy loops holding the load near 5
    ./apds bench --readme             README's and docs/performance.md's tables from the results

Each benchmark runs as its own process (``python bench/bench_<name>.py --out DIR``) in a DDS
domain claimed for this command (the lock files of scripts/domain.sh) and writes
``DIR/<name>.json`` through ``write_result``: the exact command, the commit, the machine (cores,
load at the start and at the end), every figure with its target, every repetition raw with
the load it ran at. A benchmark that recorded nothing, or fewer samples than it should, exits
non-zero with one line (``require_samples``) and writes nothing. Nothing here is a test: the
figures depend on the machine and its load, and no test asserts any of them
(test/bench/ checks that every benchmark runs and records).
"""

from __future__ import annotations

import argparse
import contextlib
import fcntl
import json
import math
import os
import shlex
import statistics
import subprocess
import sys
import threading
import time
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import IO, Any

ROOT = Path(__file__).resolve().parents[2]
BENCH_DIR = ROOT / 'bench'
DEFAULT_OUT = Path('out') / 'bench'
RESULTS_DIR = Path('bench') / 'results'      # the committed results, relative to ROOT

# name -> (script in bench/, what it measures); `./apds bench` runs them in this order. speed
# comes last: its loaded phase leaves the 1-minute load average high for minutes after.
BENCHES: dict[str, tuple[str, str]] = {
    'table1': ('bench_table1.py', "Table 1 as ./apds demo computes it (lockstep)"),
    'scheduler': ('bench_scheduler.py',
                  "the SS machine's reaction to one /request, against the naive machine"),
    'tracking': ('bench_tracking.py', 'lap time and max |e| per controller; Table 1 with each'),
    'resources': ('bench_resources.py', 'peak RSS and CPU time of the graph over Table 1'),
    'latency': ('bench_latency.py', 'realtime 2x: /displacement -> AGV reaction and command'),
    'live': ('bench_live.py', 'the Foxglove live view off and on: its cost on that latency'),
    'realtime': ('bench_realtime_factor.py', "the simulator's achieved real-time factor"),
    'shim': ('bench_shim_load.py', 'the ros_shim endpoint: requests/s and latency'),
    'record': ('bench_record.py', 'lockstep Table 1 with and without --record: slowdown, bag'),
    'fleet': ('bench_fleet.py', 'lockstep speed and CPU per simulated second against N '
              'vehicles, one process and across hosts'),
    'speed': ('bench_speed.py', 'lockstep Table 1 as a multiple of real time, idle and loaded'),
}

# When this benchmark started (the module is imported as its script starts).
_STARTED = {'load': os.getloadavg(), 'date': time.strftime('%Y-%m-%d %H:%M:%S UTC',
                                                           time.gmtime())}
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
           target: str = '', met: bool | None = None, note: str = '', readme: str = '',
           load: Sequence[float] | None = None) -> dict[str, Any]:
    """One reported figure: what, how much, the command that measures it, its target.

    ``readme``: the README table that shows it (apds_ros2/tools/figures.py); ``load``: the
    1-minute load average over the runs behind it (lowest, highest), when it is not the
    benchmark's own."""
    out = {'figure': name, 'value': value, 'unit': unit, 'command': command,
           'target': target, 'met': met, 'note': note}
    if readme:
        out['readme'] = readme
    if load is not None:
        out['load'] = [round(min(load), 2), round(max(load), 2)]
    return out


def figures_table(figures: Sequence[dict[str, Any]], digits: int = 1) -> str:
    return markdown_table(
        ('figure', 'value', 'target', 'met', 'command'),
        ((f['figure'], f'{fmt(f["value"], digits)} {f["unit"]}'.strip(), f['target'] or '-',
          '-' if f['met'] is None else ('**yes**' if f['met'] else '**no**'),
          f'`{f["command"]}`') for f in figures))


def load_now() -> float:
    """The 1-minute load average, as recorded with every run."""
    return round(os.getloadavg()[0], 2)


def measured(run: dict[str, Any], load_at_start: float) -> dict[str, Any]:
    """One repetition as the results keep it: its raw values and the 1-minute load at its
    start and at its end."""
    return {**run, 'load_1min': [load_at_start, load_now()]}


def loads(runs: Iterable[dict[str, Any]]) -> list[float]:
    """Every 1-minute load the runs saw (for ``figure(load=...)``)."""
    return [x for r in runs for x in r.get('load_1min', ())]


def require_samples(what: str, n: int, minimum: int = 1) -> None:
    """End the benchmark (exit status 1, one line, no result written) when it recorded fewer
    than ``minimum`` samples: a benchmark that measures nothing must not pass."""
    if n < minimum:
        bench = Path(sys.argv[0]).stem or 'benchmark'
        raise SystemExit(f'{bench}: recorded {n} {what}, {minimum} expected at least; '
                         'no result written')


def command_line(argv: Sequence[str] | None = None) -> str:
    """The command that reproduces this run: the script's path from the repository root."""
    argv = list(sys.argv if argv is None else argv)
    script = Path(argv[0]).resolve()
    with contextlib.suppress(ValueError):
        script = script.relative_to(ROOT)
    return shlex.join(['python', str(script), *argv[1:]])


def commit() -> dict[str, Any]:
    """git HEAD and whether the tree differs from it (results and out/ aside)."""
    def git(*args: str) -> str | None:
        try:
            proc = subprocess.run(['git', *args], cwd=ROOT, capture_output=True, text=True,
                                  timeout=30)
        except (OSError, subprocess.TimeoutExpired):
            return None
        return proc.stdout if proc.returncode == 0 else None
    head = git('rev-parse', 'HEAD')
    status = git('status', '--porcelain', '--', '.', f':(exclude){RESULTS_DIR}',
                 ':(exclude)out')
    return {'head': head.strip() if head else None,
            'dirty': None if status is None else bool(status.strip())}


def machine() -> dict[str, Any]:
    """What the figures were measured on, and how busy it was at the start and at the end."""
    try:
        from rclpy.utilities import get_rmw_implementation_identifier
        rmw = get_rmw_implementation_identifier()
    except ImportError:
        rmw = os.environ.get('RMW_IMPLEMENTATION', '')
    return {'cores': os.cpu_count(), 'python': sys.version.split()[0], 'rmw': rmw,
            'date': _STARTED['date'],
            'load_1_5_15_start': [round(x, 2) for x in _STARTED['load']],
            'load_1_5_15_end': [round(x, 2) for x in os.getloadavg()]}


def check_result(result: dict[str, Any]) -> None:
    """The shared schema: figures (each with a command) and every run, each with its load."""
    figures, runs = result.get('figures'), result.get('runs')
    wrong = []
    if not isinstance(figures, list) or not figures:
        wrong.append("no 'figures'")
    elif any(not f.get('command') for f in figures):
        wrong.append('a figure without its command')
    if not runs or not isinstance(runs, list):
        wrong.append("no 'runs' (every repetition, raw)")
    elif any(not isinstance(r, dict) or 'load_1min' not in r for r in runs):
        wrong.append("a run without its 'load_1min' (bench.measured)")
    if wrong:
        bench = Path(sys.argv[0]).stem or 'benchmark'
        raise SystemExit(f'{bench}: result not written: {"; ".join(wrong)}')


def write_result(out: str | Path, name: str, result: dict[str, Any], markdown: str) -> None:
    """out/<name>.json (the result with its command, commit and machine) and out/<name>.md;
    prints the table. Refuses (exit 1, one line) a result that breaks the shared schema."""
    check_result(result)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    result = {**result, 'name': name, 'command': result.get('command') or command_line(),
              'commit': commit(),
              'machine': machine(), 'markdown': markdown}
    (out / f'{name}.json').write_text(json.dumps(result, indent=1, sort_keys=True) + '\n')
    (out / f'{name}.md').write_text(markdown)
    print(markdown, flush=True)


RESULT = 'BENCH_RESULT '           # the line on which a benchmark's child hands back its run


def hand_back(run: dict[str, Any]) -> None:
    """In a benchmark's child process: give the parent this run (``child_run``)."""
    print(RESULT + json.dumps(run), flush=True)


def child_run(argv: Sequence[str]) -> tuple[dict[str, Any] | None, int, str]:
    """Run a benchmark's child process (a fresh process, as ./apds run is): the run it
    handed back (None if none), its exit status and the tail of its stderr."""
    proc = subprocess.run(list(argv), cwd=ROOT, capture_output=True, text=True)
    line = next((x for x in reversed(proc.stdout.splitlines()) if x.startswith(RESULT)), '')
    return (json.loads(line[len(RESULT):]) if line else None), proc.returncode, proc.stderr[-1500:]


def bench_args(name: str, description: str, argv: Sequence[str] | None) -> argparse.ArgumentParser:
    """The options every bench script takes (its own are added by the caller)."""
    p = argparse.ArgumentParser(prog=f'python bench/{BENCHES[name][0]}', description=description)
    p.add_argument('--out', default=str(DEFAULT_OUT),
                   help=f'write {name}.json and {name}.md here (default {DEFAULT_OUT})')
    p.add_argument('--quick', action='store_true',
                   help='one repetition, short scenarios: a smoke run, not the figures')
    return p


# --- load: busy loops that hold the 1-minute load average near a target ---------------------
# Each loop ends by itself once the process that started it (its argument) is gone.
BUSY_LOOP = ('import os, sys\nparent = int(sys.argv[1])\nwhile os.getppid() == parent:\n'
             '    for _ in range(100_000):\n        pass\n')


def runnable() -> int:
    """Processes running or ready to run now, machine-wide (what the load average averages)."""
    with contextlib.suppress(OSError, ValueError):
        for line in Path('/proc/stat').read_text().splitlines():
            if line.startswith('procs_running '):
                return int(line.split()[1])
    return round(os.getloadavg()[0])


class BackgroundLoad:
    """Busy-loop processes, started and stopped here, that hold the machine's 1-minute load
    average near ``target``: every few seconds their number moves by the gap between the
    target and the runnable processes seen meanwhile (the benchmark's own and other users'
    included). ``settle_s``: how long entering waits for the 1-minute load to come within
    0.5 of the target (more loops while it climbs; 0: no wait)."""

    def __init__(self, target: float, settle_s: float = 150.0, period_s: float = 4.0) -> None:
        self.target, self.settle_s, self.period_s = target, settle_s, period_s
        self._procs: list[subprocess.Popen] = []
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._boost = 0

    def _set(self, n: int) -> None:
        n = max(0, min(n, 3 * math.ceil(self.target) + 2))
        while len(self._procs) < n:
            self._procs.append(subprocess.Popen([sys.executable, '-c', BUSY_LOOP,
                                                 str(os.getpid())], stdin=subprocess.DEVNULL))
        while len(self._procs) > n:
            proc = self._procs.pop()
            proc.terminate()
            proc.wait()

    def _hold(self) -> None:
        seen: list[int] = []
        while not self._stop.wait(0.5):
            seen.append(runnable())
            if len(seen) * 0.5 >= self.period_s:
                goal = self.target + self._boost
                self._set(len(self._procs) + round(goal - statistics.fmean(seen)))
                seen.clear()

    def __enter__(self) -> BackgroundLoad:
        if self.target <= 0:
            return self
        self._set(max(0, round(self.target - runnable())))
        self._thread = threading.Thread(target=self._hold, daemon=True)
        self._thread.start()
        end = time.monotonic() + self.settle_s
        while time.monotonic() < end and os.getloadavg()[0] < self.target - 0.5:
            self._boost = math.ceil(self.target)       # climb faster than exp(-t / 60 s)
            time.sleep(1.0)
        self._boost = 0
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join()
        self._set(0)


def under_load(target: float, settle_s: float = 150.0) -> contextlib.AbstractContextManager:
    """``BackgroundLoad(target)``, or nothing for a target of 0 (idle)."""
    return BackgroundLoad(target, settle_s) if target > 0 else contextlib.nullcontext()


def main(argv: Sequence[str] | None = None, prog: str = './apds bench') -> int:
    from apds_ros2.tools.options import command_parser, output_folder
    p = command_parser(
        prog, __doc__.split('\n\n')[0],
        epilog='benchmarks:\n' + '\n'.join(f'  {n:<10} {s}' for n, (_, s) in BENCHES.items()))
    p.add_argument('names', nargs='*', metavar='name', help='benchmarks to run (default: all)')
    p.add_argument('--out', default=str(DEFAULT_OUT),
                   help=f'folder for the JSON and Markdown results (default {DEFAULT_OUT}; '
                        f'the committed figures: {RESULTS_DIR})')
    p.add_argument('--quick', action='store_true',
                   help='one repetition, short scenarios (a smoke run, not the figures)')
    p.add_argument('--load', type=float, default=0.0, metavar='L',
                   help='hold the 1-minute load near L with busy loops while they run')
    p.add_argument('--readme', action='store_true',
                   help=f"write README's and docs/performance.md's tables from {RESULTS_DIR}")
    p.add_argument('--check', action='store_true',
                   help='only say whether those tables agree with the results (exit 1 if not)')
    args = p.parse_args(list(argv or []))
    if args.readme or args.check:
        from apds_ros2.tools import figures
        return figures.main(['--check'] if args.check else [])
    unknown = [n for n in args.names if n not in BENCHES]
    if unknown:
        p.error(f'argument name: unknown benchmark(s) {", ".join(unknown)}; choose from '
                f'{", ".join(BENCHES)}')
    if not 0 <= args.load <= 64:
        p.error(f'argument --load: {args.load:g}: give a load average between 0 and 64')
    names = args.names or list(BENCHES)
    out = output_folder(args.out).resolve()
    with contextlib.suppress(ValueError):      # as given from the root: the results' commands
        out = out.relative_to(ROOT)
    domain = claim_domain()
    os.environ['APDS_BENCH_DOMAIN_CLAIMED'] = str(domain)
    print(f'[apds bench] ROS_DOMAIN_ID={domain}, discovery localhost only; results in {out}/',
          flush=True)
    status = {}
    with under_load(args.load):
        for name in names:
            started = time.monotonic()
            print(f'\n[apds bench] {name}: {BENCHES[name][1]} [load {load_now():.1f}]',
                  flush=True)
            cmd = [sys.executable, str(Path('bench') / BENCHES[name][0]), '--out', str(out)]
            rc = subprocess.run(cmd + (['--quick'] if args.quick else []), cwd=ROOT).returncode
            status[name] = rc
            print(f'[apds bench] {name}: exit {rc} after {time.monotonic() - started:.0f} s',
                  flush=True)
    out = ROOT / out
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
