"""The live view's cost on the control loop: the realtime latency of bench_latency.py (the
simulator publishing a /displacement sample -> the AGV's velocity command leaving its
publisher, all nodes in one process, Table 1 FCFS at 2x), with the Foxglove live view off and
on, the realistic case on: a Foxglove WebSocket client in a process of its own subscribed to
every channel the view serves (the test kit's client, test/kit/foxglove_ws.py).

Repetitions interleave, off and on in turn (ABBA: off on, on off, ...), each a fresh process
(bench.child_run), so that drift in the machine's load falls on both alike. Figures: p50 and
p99 off and on over every sample of the repetitions, and the p99 difference (target: within
0.5 ms); each repetition's own figures are in the raw result. A repetition that recorded too
few samples (bench_latency.analyse), or an "on" run whose client received nothing, ends the
benchmark with one line and no result.

    python bench/bench_live.py [--quick] [--reps N] [--sim-seconds S] [--rtf 2.0] [--out DIR]
"""

from __future__ import annotations

import json
import shlex
import socket
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import bench_latency as bl

from apds_ros2 import constants as c
from apds_ros2 import latency_trace as lt
from apds_ros2.tools.bench import (
    ROOT,
    bench_args,
    child_run,
    ensure_domain,
    figure,
    fmt,
    hand_back,
    load_now,
    loads,
    markdown_table,
    measured,
    require_samples,
    write_result,
)

SCRIPT = 'python bench/bench_live.py'
TARGET_P99_DIFF_MS = 0.5
DEFAULT_REPS = 3            # pairs of runs (off, on)
DEFAULT_SIM_S = 120.0       # Table 1's first 120 sim s per run (60 wall s at 2x)
QUICK_SIM_S = 12.0
CLIENT_WAIT_S = 60.0        # the client's wait for the server to start


def free_port() -> int:
    with socket.socket() as sock:
        sock.bind((c.LIVE_VIEW_HOST, 0))
        return sock.getsockname()[1]


# --- the client's process: subscribe to everything, count, say so at the end ----------------
def client_main(port: int) -> int:
    sys.path.insert(0, str(ROOT / 'test'))          # the test kit's protocol client
    from kit.foxglove_ws import FoxgloveClient
    client = FoxgloveClient(f'ws://{c.LIVE_VIEW_HOST}:{port}', timeout=CLIENT_WAIT_S)
    deadline = time.monotonic() + 10.0
    while len(client.channels) < 9 and time.monotonic() < deadline:
        time.sleep(0.05)
    client.subscribe(sorted(client.channels))
    client.wait_closed()                            # until the server goes away
    print(json.dumps({t: len(v) for t, v in client.received.items()}), flush=True)
    return 0


# --- one repetition (a child process) ------------------------------------------------------
def one_run(live: bool, sim_seconds: float, rtf: float) -> dict[str, Any]:
    from apds_ros2.system.bringup import RunOptions, run_once
    ensure_domain()
    with tempfile.TemporaryDirectory(prefix='apds-live-bench-') as tmp:
        traces = {name: str(Path(tmp) / f'{name}.trace') for name in ('sim', 'agv')}
        port = free_port()
        client = subprocess.Popen([sys.executable, __file__, '--client', str(port)],
                                  cwd=ROOT, stdout=subprocess.PIPE, text=True) if live else None
        options = RunOptions(mode=c.REALTIME, real_time_factor=rtf, algorithm=c.FCFS,
                             scenario=bl.scenario_file(Path(tmp), sim_seconds), timeout=7200.0,
                             agv_overrides={lt.PARAMETER: traces['agv']},
                             sim_overrides={lt.PARAMETER: traces['sim']},
                             foxglove=live, foxglove_port=port)
        started = time.perf_counter()
        try:
            results = run_once(options) or {}
        finally:
            received = {}
            if client is not None:
                out, _ = client.communicate(timeout=30)
                received = json.loads(out.strip().splitlines()[-1]) if out.strip() else {}
        wall = time.perf_counter() - started
        analysis = bl.analyse(lt.read(traces['sim']), lt.read(traces['agv']), results, rtf)
    return {'live': live, 'wall_s': wall, 'sim_s': results.get('time'),
            'client_messages': received, 'analysis': analysis}


# --- the report ----------------------------------------------------------------------------
def per_run(runs: list[dict[str, Any]], live: bool, key: str) -> list[float]:
    return [r['analysis']['latency_ms'][key] for r in runs if r['live'] is live]


def median(values: list[float]) -> float | None:
    return statistics.median(values) if values else None


def paired_p99_differences(runs: list[dict[str, Any]]) -> list[float]:
    """on - off p99 of each interleaved pair (ms)."""
    out = []
    for a, b in zip(runs[::2], runs[1::2], strict=False):
        on, off = (a, b) if a['live'] else (b, a)
        out.append(on['analysis']['latency_ms']['p99'] - off['analysis']['latency_ms']['p99'])
    return out


def figures_of(runs: list[dict[str, Any]], command: str) -> list[dict[str, Any]]:
    """Each figure the median over the repetitions of that run's own (p50, p99); the
    difference the median of the pairs' p99 differences."""
    diffs = paired_p99_differences(runs)
    diff = median(diffs)
    received = sum(sum(r['client_messages'].values()) for r in runs if r['live'])
    n_off = sum(r['analysis']['samples'] for r in runs if not r['live'])
    n_on = sum(r['analysis']['samples'] for r in runs if r['live'])
    off_load, on_load = (loads(r for r in runs if r['live'] is x) for x in (False, True))
    ours = {'readme': 'performance'}
    return [
        figure('live view off: sample -> command p50', median(per_run(runs, False, 'p50')),
               'ms', command, note=f'{n_off} samples over {len(diffs)} runs', load=off_load,
               **ours),
        figure('live view off: sample -> command p99', median(per_run(runs, False, 'p99')),
               'ms', command, load=off_load, **ours),
        figure('live view on, a client on every channel: sample -> command p50',
               median(per_run(runs, True, 'p50')), 'ms', command,
               note=f'{n_on} samples; {received} messages to the client', load=on_load, **ours),
        figure('live view on, a client on every channel: sample -> command p99',
               median(per_run(runs, True, 'p99')), 'ms', command, load=on_load, **ours),
        figure('live view: p99 added to the control loop (on - off, interleaved pairs)', diff,
               'ms', command, target=f'<= {TARGET_P99_DIFF_MS:g} ms',
               met=diff is not None and diff <= TARGET_P99_DIFF_MS,
               note='pairs: ' + ', '.join(f'{d:+.3f}' for d in diffs), load=loads(runs),
               **ours)]


def markdown(runs: list[dict[str, Any]], command: str, rtf: float) -> str:
    rows = []
    for i, r in enumerate(runs):
        lat = r['analysis']['latency_ms']
        rows.append([i + 1, 'on' if r['live'] else 'off', r['analysis']['samples'],
                     fmt(lat['p50'], 3), fmt(lat['p99'], 3), fmt(lat['max'], 3),
                     r['analysis']['missed'], sum(r['client_messages'].values()) or '-',
                     f"{r['load_1min'][0]}-{r['load_1min'][1]}"])
    return (f'## The live view\'s cost: /displacement sample -> AGV command, realtime x{rtf:g}, '
            f'Table 1 FCFS, off and on in turn\n\n`{command}`\n\n'
            + markdown_table(('run', 'live view', 'samples', 'p50 ms', 'p99 ms', 'max ms',
                              'missed', 'messages to the client', 'load'), rows))


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv[:1] == ['--client']:
        return client_main(int(argv[1]))
    if argv[:1] == ['--child']:
        live, sim_seconds, rtf = argv[1] == 'on', float(argv[2]), float(argv[3])
        try:
            hand_back(one_run(live, sim_seconds, rtf))
        except bl.NotRecordedError as exc:
            print(f'bench_live: {"on" if live else "off"}: {exc}', file=sys.stderr)
            return 1
        return 0
    p = bench_args('live', __doc__.split('\n\n')[0], argv)
    p.add_argument('--reps', type=int, default=DEFAULT_REPS, help='pairs of runs, off and on')
    p.add_argument('--sim-seconds', type=float, default=DEFAULT_SIM_S,
                   help=f'sim s of Table 1 per run (default {DEFAULT_SIM_S:g})')
    p.add_argument('--rtf', type=float, default=c.COURSE_REAL_TIME_FACTOR)
    args = p.parse_args(argv)
    if args.reps < 1 or args.sim_seconds <= 0 or args.rtf <= 0:
        p.error('--reps must be >= 1, --sim-seconds and --rtf positive')
    ensure_domain()
    reps, sim_seconds = (1, QUICK_SIM_S) if args.quick else (args.reps, args.sim_seconds)
    command = ' '.join([SCRIPT, *map(shlex.quote, bl._measuring(argv))])
    order = [live for i in range(reps) for live in ((False, True) if i % 2 == 0
                                                    else (True, False))]
    runs = []
    for live in order:
        print(f'  live view {"on " if live else "off"}: realtime x{args.rtf:g}, Table 1 FCFS '
              f'first {sim_seconds:g} s', flush=True)
        started = load_now()
        run, status, err = child_run([sys.executable, __file__, '--child',
                                      'on' if live else 'off', str(sim_seconds), str(args.rtf)])
        if run is None:
            print(f'bench_live: a run with the live view {"on" if live else "off"} recorded '
                  f'nothing (exit {status}): {err.strip().splitlines()[-1:] or ""}',
                  file=sys.stderr)
            return 1
        runs.append(measured(run, started))
    require_samples('messages received by the client in a run with the live view on',
                    min(sum(r['client_messages'].values()) for r in runs if r['live']))
    figures = figures_of(runs, command)
    write_result(args.out, 'live', {'command': command, 'figures': figures, 'runs': runs,
                                    'rtf': args.rtf}, markdown(runs, command, args.rtf))
    return 0


if __name__ == '__main__':
    sys.exit(main())
