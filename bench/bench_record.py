"""What recording a run as a bag (./apds run --record, docs/recording.md) costs: lockstep
Table 1 (FCFS) with and without --record, interleaved, each a fresh ./apds run process.

* lockstep speed: simulated seconds per wall second of stepping (from the simulator's
  "lockstep: starting" line to its "run complete" line: start-up and the bag's close aside),
  with and without the recorder; the slowdown is 1 - recorded / plain on the medians (target:
  at most 10%);
* the bag: its size per simulated minute (MB/min, metadata.yaml and the MCAP file) and its
  message count (metadata.yaml).

--quick: one run of each on the one-package scenario (single.yaml).

    python bench/bench_record.py [--repeats 3] [--out out/bench] [--quick]
"""

from __future__ import annotations

import subprocess
import sys
import tempfile
import time
from pathlib import Path

import yaml

from apds_ros2.ecs.scenario import SCENARIO_DIR
from apds_ros2.system.processes import log_times
from apds_ros2.tools.bench import (
    ROOT,
    bench_args,
    ensure_domain,
    figure,
    figures_table,
    load_now,
    loads,
    markdown_table,
    measured,
    require_samples,
    spread,
    write_result,
)

COMMAND = './apds bench record'
QUICK_SCENARIO = str((SCENARIO_DIR / 'single.yaml').relative_to(ROOT))
TARGET_SLOWDOWN = 10.0        # % (issue 15)


def one_run(scenario: str, bag: Path | None) -> dict:
    """One ./apds run (lockstep) in a fresh process: its stepping wall, sim time, the bag."""
    with tempfile.TemporaryDirectory() as tmp:
        results = Path(tmp) / 'results.json'
        argv = [sys.executable, '-m', 'apds_ros2.tools.cli', 'run', '--results', str(results)]
        argv += ['--scenario', scenario] if scenario else []
        argv += ['--record', str(bag)] if bag is not None else []
        t0 = time.perf_counter()
        proc = subprocess.run(argv, cwd=ROOT, capture_output=True, text=True)
        wall = time.perf_counter() - t0
        if proc.returncode != 0:
            raise RuntimeError(f'./apds run exited {proc.returncode}: {proc.stderr[-1500:]}')
        log = Path(tmp) / 'run.log'
        log.write_text(proc.stderr)
        marks = log_times(log)
        if set(marks) != {'start', 'complete'}:
            raise RuntimeError('the simulator\'s start and end lines are not in the log')
        sim_time = yaml.safe_load(results.read_text())['time']
    run = {'wall': wall, 'stepping_s': marks['complete'] - marks['start'],
           'sim_time': sim_time}
    run['speed'] = sim_time / run['stepping_s']
    if bag is not None:
        info = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
        run['bag_bytes'] = sum(f.stat().st_size for f in bag.iterdir())
        run['messages'] = info['message_count']
        run['recorder'] = info['custom_data']['apds.recorder']
    return run


def main(argv: list[str] | None = None) -> int:
    p = bench_args('record', __doc__.split('\n\n')[0], argv)
    p.add_argument('--repeats', type=int, default=3)
    args = p.parse_args(argv)
    if not 1 <= args.repeats <= 20:
        p.error(f'--repeats {args.repeats}: give 1..20')
    ensure_domain()
    repeats = 1 if args.quick else args.repeats
    scenario = QUICK_SCENARIO if args.quick else ''
    plain, recorded = [], []
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(repeats):          # interleaved: the load drifts over both alike
            for label, runs in (('plain', plain), ('recorded', recorded)):
                started = load_now()
                bag = Path(tmp) / f'bag-{i}' if label == 'recorded' else None
                try:
                    runs.append(measured({'label': label, **one_run(scenario, bag)}, started))
                except RuntimeError as exc:
                    print(f'  {label} {i + 1}/{repeats}: {str(exc).splitlines()[0]}', flush=True)
                    continue
                r = runs[-1]
                print(f'  {label:<9} {i + 1}/{repeats}: {r["speed"]:6.1f}x lockstep '
                      f'({r["stepping_s"]:.1f} s stepping, {r["wall"]:.1f} s wall)'
                      + (f', bag {r["bag_bytes"] / 1e6:.2f} MB, {r["messages"]} messages'
                         if 'bag_bytes' in r else '') + f' [load {r["load_1min"][1]:.1f}]',
                      flush=True)
    require_samples('pairs of runs', min(len(plain), len(recorded)), repeats)
    speed_plain = spread([r['speed'] for r in plain])
    speed_rec = spread([r['speed'] for r in recorded])
    slowdown = (1 - speed_rec['median'] / speed_plain['median']) * 100
    per_min = spread([r['bag_bytes'] / 1e6 / (r['sim_time'] / 60) for r in recorded])
    messages = spread([r['messages'] for r in recorded])
    what = 'single.yaml' if args.quick else 'Table 1 FCFS'
    both = plain + recorded
    figures = [
        figure(f'recording, {what} lockstep: slowdown of the stepping', round(slowdown, 1), '%',
               COMMAND, target=f'<= {TARGET_SLOWDOWN:g}%', met=slowdown <= TARGET_SLOWDOWN,
               note=f'{speed_rec["median"]:.1f}x recorded against {speed_plain["median"]:.1f}x '
                    f'(medians of {len(recorded)} and {len(plain)})', load=loads(both),
               readme='performance'),
        figure(f'recording, {what}: bag size per simulated minute', round(per_min['median'], 3),
               'MB/min', COMMAND, load=loads(recorded), readme='performance'),
        figure(f'recording, {what}: messages in the bag', messages['median'], '', COMMAND,
               load=loads(recorded)),
    ]
    rows = [[r['label'], f'{r["speed"]:.1f}', f'{r["stepping_s"]:.2f}', f'{r["wall"]:.1f}',
             f'{r["bag_bytes"] / 1e6:.2f}' if 'bag_bytes' in r else '-',
             r.get('messages', '-'), f'{r["load_1min"][0]:.1f}-{r["load_1min"][1]:.1f}']
            for r in both]
    md = (f'## Recording: lockstep {what} with and without --record\n\n'
          f'Each a fresh `./apds run` process, interleaved; `{COMMAND}`.\n\n'
          + markdown_table(('run', 'x real time (stepping)', 'stepping s', 'wall s', 'bag MB',
                            'messages', 'load'), rows)
          + '\n' + figures_table(figures))
    write_result(args.out, 'record', {'figures': figures, 'runs': both,
                                      'scenario': scenario or 'Table 1'}, md)
    return 0


if __name__ == '__main__':
    sys.exit(main())
