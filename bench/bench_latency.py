"""The control loop's latency in real time: from the simulator publishing a /displacement
sample to the AGV's velocity command leaving its publisher, at 2x real time on Table 1 (FCFS,
to its end; --sim-seconds to stop earlier), with all nodes in one process (as ``./apds run
--mode realtime``) and with one process per node (apds_ros2/system/multiproc.py).

What is measured, from the nodes' opt-in latency trace (apds_ros2/latency_trace.py; the
``latency_trace`` parameter of the simulator and the AGV; docs/performance.md, "Latency",
says why a trace):

- t_pub(k): CLOCK_MONOTONIC just before the simulator publishes sample k's /displacement.
- A reaction of the AGV (one per /time message while active) notes the displacement it acted
  on and t_cmd: the moment its velocity commands have left their publishers (every publish()
  returned). The AGV sends a component only when it changes (the simulator holds the last
  command, as the course's does): a reaction that changes nothing sends nothing, and t_cmd is
  the moment its decision (hold) stood.
- Sample k is answered by the first reaction that acted on it or on a newer sample (a
  command from newer data answers for the older sample too). Which sample a reaction acted
  on: the latest one published before its commands left whose value is the displacement it
  used. Sample k's latency is t_cmd - t_pub(k) of its answer.
- The control period is one simulator step: 0.1 sim s, 50 ms of wall time at 2x. A sample
  is a **missed control period** when no command answering it left within one period of its
  publication: answered late (e.g. the AGV reacted on the sample before and then on the one
  after), or never (the run ended first).

Measured: every sample from the AGV's first active reaction to the run's end (the last
sample excluded: the run ends as it goes out). The run must record about the simulated span
times the sample rate, (end - first reaction) / step, samples and reactions, and at least
half the run; else the benchmark says so in one line and exits 1.

Targets: p99 <= 5 ms, max <= 20 ms, no missed period.

    python bench/bench_latency.py [--quick] [--sim-seconds S] [--rtf 2.0]
                                  [--executor events|single] [--bringup both|one|per-node]
                                  [--out DIR] [--traces DIR]
"""

from __future__ import annotations

import itertools
import shlex
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import yaml

from apds_ros2 import constants as c
from apds_ros2 import latency_trace as lt
from apds_ros2.tools.bench import (
    bench_args,
    ensure_domain,
    figure,
    fmt,
    load_now,
    markdown_table,
    measured,
    percentile,
    write_result,
)

SCRIPT = 'python bench/bench_latency.py'
TARGET_P99_MS, TARGET_MAX_MS = 5.0, 20.0
QUICK_SIM_S = 15.0          # --quick: Table 1's first 15 sim s (7.5 wall s at 2x) per bring-up
REQUIRED_SHARE = 0.9        # of the expected samples and reactions, at least
LOOKBACK = 50               # steps a reaction's displacement is looked for behind its /time
WORST_KEPT = 10             # the slowest samples, kept with their parts in the raw result
BRINGUPS = {'one': 'all nodes in one process', 'per-node': 'one process per node'}


class NotRecordedError(Exception):
    """The run recorded nothing, or fewer samples than its span should give."""


# --- the checks and the analysis (pure: test/bench/test_latency_analysis.py) -------------------
def require_share(what: str, got: int, expected: float, share: float = REQUIRED_SHARE) -> None:
    """Raise NotRecordedError unless ``got`` is at least ``share`` of ``expected`` (and not 0).

    Stricter than the frame's ``require_samples`` (a count's floor): the floor here follows
    from the run's span, and the analysis is tested apart from any run."""
    if got == 0 or got < share * expected:
        raise NotRecordedError(f'recorded {got} {what}, expected about {expected:.0f} '
                               f'(at least {share:.0%})')


def summary(values: list[float]) -> dict[str, Any]:
    """n, p50, p99, max (and mean) of ``values``; None for no values."""
    if not values:
        return {'n': 0, 'p50': None, 'p99': None, 'max': None, 'mean': None}
    return {'n': len(values), 'p50': percentile(values, 0.5), 'p99': percentile(values, 0.99),
            'max': max(values), 'mean': sum(values) / len(values)}


def _acted_on(samples: dict[int, tuple[int, float]], reaction: tuple, step: float) -> int | None:
    """The sample a reaction acted on: the latest one published before its commands left
    whose value is the displacement it used (None: none within LOOKBACK steps)."""
    done, _started, t, e, _sent = reaction
    kt = round(t / step)
    for j in range(kt + 1, kt - LOOKBACK, -1):
        s = samples.get(j)
        if s is not None and s[1] == e and s[0] < done:
            return j
    return None


def _answering(samples: dict[int, tuple[int, float]], reactions: list[tuple], step: float
               ) -> tuple[dict[int, tuple], int, int]:
    """Each sample's answer: the first reaction that acted on it or on a newer sample (a
    command from newer data answers the older sample too); how many reactions acted on a
    sample older than their /time's step (stale); how many matched no sample."""
    order = sorted(samples)
    answered: dict[int, tuple] = {}
    first_open = stale = unmatched = 0           # order[first_open]: the oldest unanswered
    for r in reactions:
        j = _acted_on(samples, r, step)
        if j is None:
            unmatched += 1
            continue
        stale += j < round(r[2] / step)
        while first_open < len(order) and order[first_open] <= j:
            answered[order[first_open]] = r
            first_open += 1
    return answered, stale, unmatched


def analyse(trace_sim: dict[str, list[tuple]], trace_agv: dict[str, list[tuple]],
            results: dict[str, Any], rtf: float) -> dict[str, Any]:
    """The figures of one run from its two traces and the simulator's results (see the
    module docstring). Raises NotRecordedError for a run that recorded nothing or too little."""
    step = float(results.get('step') or c.CONTROL_PERIOD_S)
    period_ms = step / rtf * 1e3
    samples = {}
    for stamp, k, e in trace_sim.get(lt.SAMPLE, []):
        samples.setdefault(int(k), (int(stamp), float(e)))
    reactions = trace_agv.get(lt.COMMAND, [])
    if not samples:
        raise NotRecordedError('recorded no /displacement sample (is the simulator traced?)')
    if not reactions:
        raise NotRecordedError('recorded no reaction of the AGV (is it traced, and was it '
                               'active?)')
    end = float(results.get('time') or 0.0)
    first_t = float(reactions[0][2])
    k0, k_end = round(first_t / step), max(samples)
    expected = (end - first_t) / step
    window = [k for k in range(k0, k_end) if k in samples]
    in_window = sum(k0 <= round(r[2] / step) < k_end for r in reactions)
    require_share('/displacement samples', len(window), expected)
    require_share('AGV reactions', in_window, expected)
    require_share('samples over the run (the AGV active late)', len(window),
                    end / step, share=0.5)
    answered, stale, unmatched = _answering(samples, reactions, step)
    require_share('reactions matched to their samples', len(reactions) - unmatched,
                    len(reactions))
    latency, sending, late, unanswered, parts = [], [], [], [], []
    for k in window:
        r = answered.get(k)
        if r is None:
            unanswered.append(k)
            continue
        stamp = samples[k][0]
        ms = (r[0] - stamp) / 1e6
        latency.append(ms)
        if r[4]:
            sending.append(ms)
        if ms > period_ms:
            late.append(k)
        parts.append((ms, k, (r[1] - stamp) / 1e6, (r[0] - r[1]) / 1e6, r[4]))
    stamps = [samples[k][0] for k in window]
    periods = [(b - a) / 1e6 for a, b in itertools.pairwise(stamps)]
    missed = sorted(late + unanswered)
    worst = sorted(parts, reverse=True)[:WORST_KEPT]
    return {
        'step_s': step, 'control_period_ms': period_ms, 'end_s': end,
        'first_reaction_s': first_t, 'samples': len(window), 'samples_expected': expected,
        'reactions': in_window, 'latency_ms': summary(latency),
        'latency_sending_ms': summary(sending),
        'wait_ms': summary([p[2] for p in parts]), 'work_ms': summary([p[3] for p in parts]),
        'missed': len(missed), 'missed_late': len(late), 'missed_unanswered': len(unanswered),
        'missed_steps_first_20': missed[:20], 'stale_reactions': stale,
        'unmatched_reactions': unmatched,
        'sim_period_ms': summary(periods),
        'worst': [{'step': k, 'latency_ms': ms, 'wait_ms': wait, 'work_ms': work, 'sent': sent}
                  for ms, k, wait, work, sent in worst]}


# --- the runs ---------------------------------------------------------------------------------
def scenario_file(tmp: Path, sim_seconds: float | None) -> str:
    """'' (Table 1 to its end), or Table 1 cut at sim_seconds."""
    if not sim_seconds:
        return ''
    from apds_ros2.ecs.scenario import DEFAULT_SCENARIO
    data = yaml.safe_load(DEFAULT_SCENARIO.read_text())
    data['name'] = f'table1_first_{sim_seconds:g}s'
    data['end'] = {'all_delivered': False, 'max_time': float(sim_seconds)}
    path = tmp / 'table1_cut.yaml'
    path.write_text(yaml.safe_dump(data))
    return str(path)


def run(bringup: str, sim_seconds: float | None, rtf: float, executor: str,
        keep: str = '') -> dict[str, Any]:
    """One traced run; its results, wall time and analysis (the traces kept in ``keep``)."""
    with tempfile.TemporaryDirectory(prefix='apds-latency-') as tmp:
        folder = Path(keep or tmp)
        folder.mkdir(parents=True, exist_ok=True)
        traces = {name: str(folder / f'{bringup}-{name}.trace') for name in ('sim', 'agv')}
        for path in traces.values():
            Path(path).unlink(missing_ok=True)
        common = dict(mode=c.REALTIME, real_time_factor=rtf, algorithm=c.FCFS,
                      scenario=scenario_file(Path(tmp), sim_seconds), executor=executor,
                      timeout=7200.0, agv_overrides={lt.PARAMETER: traces['agv']},
                      sim_overrides={lt.PARAMETER: traces['sim']})
        started = time.perf_counter()
        results = (_in_process(common) if bringup == 'one' else _per_process(common))
        wall = time.perf_counter() - started
        sim, agv = lt.read(traces['sim']), lt.read(traces['agv'])
    return {'bringup': bringup, 'wall_s': wall, 'sim_s': results.get('time'),
            'complete': results.get('complete'), 'delivered': results.get('delivered'),
            'analysis': analyse(sim, agv, results, rtf)}


def _in_process(options: dict[str, Any]) -> dict[str, Any]:
    from apds_ros2.system.bringup import RunOptions, run_once
    return run_once(RunOptions(**options)) or {}


def _per_process(options: dict[str, Any]) -> dict[str, Any]:
    from apds_ros2.system.multiproc import ProcessOptions, run_processes
    from apds_ros2.tools.bench import second_domain
    return run_processes(ProcessOptions(**options, domain_id=second_domain())).results


# --- the report -------------------------------------------------------------------------------
def figures_of(r: dict[str, Any], command: str) -> list[dict[str, Any]]:
    a, where = r['analysis'], BRINGUPS[r['bringup']]
    lat, snd = a['latency_ms'], a['latency_sending_ms']
    note = (f"{a['samples']} samples over {r['sim_s']:.1f} sim s, {r['wall_s']:.1f} wall s; "
            f"control period {a['control_period_ms']:g} ms")
    p99_met = lat['p99'] is not None and lat['p99'] <= TARGET_P99_MS
    ours = {'readme': 'performance', 'load': r['load_1min']}
    return [
        figure(f'sample -> command p50, {where}', lat['p50'], 'ms', command, note=note, **ours),
        figure(f'sample -> command p99, {where}', lat['p99'], 'ms', command,
               target=f'<= {TARGET_P99_MS:g} ms', met=p99_met, **ours),
        figure(f'sample -> command max, {where}', lat['max'], 'ms', command,
               target=f'<= {TARGET_MAX_MS:g} ms',
               met=lat['max'] is not None and lat['max'] <= TARGET_MAX_MS, **ours),
        figure(f'missed control periods, {where}', a['missed'], f"of {a['samples']}", command,
               target='0', met=a['missed'] == 0,
               note=f"{a['missed_late']} late, {a['missed_unanswered']} never answered", **ours),
        figure(f'sample -> command p99, reactions that sent one, {where}', snd['p99'], 'ms',
               command, note=f"{snd['n']} samples, max {fmt(snd['max'], 3)} ms", **ours)]


def markdown(runs: list[dict[str, Any]], command: str, rtf: float) -> str:
    rows = []
    for r in runs:
        a = r['analysis']
        lat, snd, sp = a['latency_ms'], a['latency_sending_ms'], a['sim_period_ms']
        rows.append([BRINGUPS[r['bringup']], a['samples'], fmt(lat['p50'], 3),
                     fmt(lat['p99'], 3), fmt(lat['max'], 3), a['missed'],
                     f"{snd['n']}: {fmt(snd['p99'], 3)} / {fmt(snd['max'], 3)}",
                     f"{fmt(a['wait_ms']['p99'], 3)} / {fmt(a['work_ms']['p99'], 3)}",
                     f"{fmt(sp['p99'], 1)} / {fmt(sp['max'], 1)}"])
    period = runs[0]['analysis']['control_period_ms']
    return (f'## Latency: /displacement sample -> AGV velocity command, realtime x{rtf:g}, '
            f'Table 1 FCFS\n\n`{command}`; control period {period:g} ms of wall time.\n\n'
            + markdown_table(('bring-up', 'samples', 'p50 ms', 'p99 ms', 'max ms', 'missed',
                              'sent a command: n: p99 / max ms',
                              'p99 ms: to reaction start / reaction',
                              'sim step period p99 / max ms'), rows))


def _measuring(argv: list[str]) -> list[str]:
    """The arguments that change what is measured (not where it is written)."""
    out, skip = [], False
    for a in argv:
        if skip:
            skip = False
        elif a in ('--out', '--traces'):
            skip = True
        elif not a.startswith(('--out=', '--traces=')):
            out.append(a)
    return out


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    p = bench_args('latency', __doc__.split('\n\n')[0], argv)
    p.add_argument('--sim-seconds', type=float, default=0.0,
                   help='stop after this many sim seconds (default: Table 1 to its end)')
    p.add_argument('--rtf', type=float, default=c.COURSE_REAL_TIME_FACTOR,
                   help='real-time factor (default: the course\'s 2.0)')
    p.add_argument('--executor', choices=c.EXECUTORS, default=c.EVENTS_EXECUTOR)
    p.add_argument('--bringup', choices=('both', *BRINGUPS), default='both')
    p.add_argument('--traces', default='', help='keep the raw traces in this folder')
    args = p.parse_args(argv)
    if args.sim_seconds < 0 or args.rtf <= 0:
        p.error('--sim-seconds must not be negative and --rtf must be positive')
    ensure_domain()
    sim_seconds = QUICK_SIM_S if args.quick else (args.sim_seconds or None)
    command = ' '.join([SCRIPT, *map(shlex.quote, _measuring(argv))])
    runs = []
    try:
        for bringup in BRINGUPS if args.bringup == 'both' else (args.bringup,):
            print(f'  {BRINGUPS[bringup]}: realtime x{args.rtf:g}, {args.executor} executor, '
                  f'Table 1 FCFS {f"first {sim_seconds:g} s" if sim_seconds else "to its end"}',
                  flush=True)
            started = load_now()
            runs.append(measured(run(bringup, sim_seconds, args.rtf, args.executor,
                                     args.traces), started))
    except (NotRecordedError, TimeoutError, RuntimeError) as exc:   # RuntimeError: MultiprocError
        print(f'bench_latency: {BRINGUPS[bringup]}: {exc}', file=sys.stderr)
        return 1
    figures = [f for r in runs for f in figures_of(r, command)]
    write_result(args.out, 'latency', {'command': command, 'figures': figures, 'runs': runs,
                                       'rtf': args.rtf, 'executor': args.executor},
                 markdown(runs, command, args.rtf))
    return 0


if __name__ == '__main__':
    sys.exit(main())
