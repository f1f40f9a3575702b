"""The eps1/eps2 measurements rendered: the text table ``./apds epsilon`` prints, and
epsilon.md and epsilon.json, from the rows ``apds_ros2.analysis.epsilon`` measured."""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from apds_ros2.analysis.epsilon import CHATTER_TICKS, DRIVING, STEP, per_lap
from apds_ros2.ecs.world import rounded

COLUMNS = ('noise ft', 'eps1/eps2 ft', 'switches', 'per min', 'per lap', 'chatter',
           'max |e| ft', 'laps', 'mean lap s', 'mean speed')


def _cells(r: dict[str, Any]) -> list[str]:
    lap = '-' if r['mean_lap_time'] is None else f"{r['mean_lap_time']:.1f}"
    pl = per_lap(r)
    return [f"{r['noise']:g}", f"{r['eps1']:g}/{r['eps2']:g}", str(r['switches']),
            f"{r['switches_per_minute']:.1f}", '-' if pl is None else f'{pl:.1f}',
            str(r['chatter']), f"{r['max_abs_e']:.2f}", str(r['laps']), lap,
            f"{r['mean_speed']:.2f}"]


def text_table(rows: Sequence[dict[str, Any]], extra: Sequence[dict[str, Any]]) -> str:
    """The measurements as the aligned text table the command prints."""
    widths = [max(len(h), *(len(_cells(r)[i]) for r in rows)) for i, h in enumerate(COLUMNS)]
    lines = ['  '.join(h.rjust(w) for h, w in zip(COLUMNS, widths, strict=True))]
    lines.append('-' * len(lines[0]))
    for r in rows:
        lines.append('  '.join(x.rjust(w) for x, w in zip(_cells(r), widths, strict=True)))
    if extra:
        lines += ['', 'Table 1 through the whole composition (no noise):',
                  f"{'eps1/eps2 ft':>12}  {'alg':>4}  {'switches/min':>12}  {'chatter':>7}  "
                  f"{'max |e| ft':>10}  {'makespan s':>10}  {'max lateness s':>14}"]
        for r in extra:
            ms = '-' if r['makespan'] is None else f"{r['makespan']:.1f}"
            ml = '-' if r['max_lateness'] is None else f"{r['max_lateness']:.1f}"
            lines.append(f"{r['eps1']:g}/{r['eps2']:g}".rjust(12) + f"  {r['algorithm']:>4}  "
                         f"{r['switches_per_minute']:>12.1f}  {r['chatter']:>7d}  "
                         f"{r['max_abs_e']:>10.2f}  {ms:>10}  {ml:>14}")
    return '\n'.join(lines) + '\n'


def markdown(rows: Sequence[dict[str, Any]], extra: Sequence[dict[str, Any]],
             command: str) -> str:
    """epsilon.md: the drives' table with each mode's share of the time, then Table 1's."""
    r0 = rows[0]
    lines = ['# eps1 and eps2: the AGV with and without hysteresis', '',
             f'Produced by `{command}`.', '',
             f'The AGV alone on the course track for {r0["duration"]:g} s (turn clock: '
             f'{r0["turn_clock"]}), reading e with Gaussian noise of the given standard '
             f'deviation (seed {r0["seed"]}). "chatter": stretches of one mode held '
             f'{CHATTER_TICKS} ticks ({CHATTER_TICKS * STEP:g} s) or less between two other '
             "driving modes. \"per lap\": switches per track length travelled. max |e| is the "
             "world's true displacement.", '',
             '| ' + ' | '.join(h.replace('|e|', 'abs e') for h in COLUMNS)
             + ' | time straight / left / right |',
             '|' + '---|' * (len(COLUMNS) + 1)]
    for r in rows:
        share = ' / '.join(f"{100 * r['time_share'][m]:.0f} %" for m in DRIVING)
        lines.append('| ' + ' | '.join(_cells(r)) + f' | {share} |')
    if extra:
        lines += ['', 'Table 1 (FCFS) through the whole composition, no noise (modes read '
                      'back from the trace):', '',
                  '| eps1/eps2 ft | algorithm | complete | switches per minute | chatter | '
                  'max abs e (ft) | makespan (s) | max lateness (s) |',
                  '|---|---|---|---|---|---|---|---|']
        for r in extra:
            lines.append(f"| {r['eps1']:g}/{r['eps2']:g} | {r['algorithm']} | "
                         f"{r['complete']} | {r['switches_per_minute']:.1f} | {r['chatter']} | "
                         f"{r['max_abs_e']:.2f} | {r['makespan']} | {r['max_lateness']} |")
    return '\n'.join(lines) + '\n'




def write(out: Path, doc: dict[str, Any]) -> list[Path]:
    """epsilon.json (``doc``: the command, the drives and the Table 1 runs) and epsilon.md
    in ``out``."""
    out.mkdir(parents=True, exist_ok=True)
    (out / 'epsilon.json').write_text(json.dumps(rounded(doc), indent=1) + '\n')
    (out / 'epsilon.md').write_text(markdown(doc['drive'], doc['table1'], doc['command']))
    return [out / 'epsilon.json', out / 'epsilon.md']
