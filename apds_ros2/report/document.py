"""report.md, which ties the report folder together, and the optimum's comparison as
Markdown: text only, from the runs' records and the optimum's dict (computed in
``apds_ros2.analysis.comparison``); the files they link to are written by ``report.build``.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from apds_ros2.delivery.machine import DsParams
from apds_ros2.report import table


def optimal_markdown(optimal: Mapping[str, Any]) -> str:
    """The optimum vs the algorithms (``optimal.compare``'s dict) as Markdown tables: one row
    per schedule (order, metrics simulated and by the service model, gap to the optimum), then
    each package's drop-off under each schedule. Any other shape: ``mapping_markdown``."""
    schedules = [k for k, v in optimal.items()
                 if isinstance(v, Mapping) and 'order' in v and 'packages' in v]
    if not schedules:
        return mapping_markdown(optimal)
    lines = [f'Service model: `{optimal.get("model", "?")}`; "simulated" = the schedule run '
             'through the composition, "model" = its prediction. The optimum minimises the '
             'maximum lateness, then the makespan.', '',
             '| Schedule | order | max lateness, simulated (s) | makespan, simulated (s) | '
             'max lateness, model (s) | makespan, model (s) | gap to optimum, simulated '
             '(max lateness, makespan) |', '|---|---|---|---|---|---|---|']
    for name in schedules:
        b = optimal[name]
        sim, model = b.get('simulated') or {}, b.get('predicted') or {}
        gap = (b.get('gap_to_optimal') or {}).get('simulated')
        gap_text = f'{_cell(gap.get("max_lateness"))}, {_cell(gap.get("makespan"))}' if gap \
            else '-'
        lines.append(f'| {name} | {_cell(b["order"])} | {_cell(sim.get("max_lateness"))} | '
                     f'{_cell(sim.get("makespan"))} | {_cell(model.get("max_lateness"))} | '
                     f'{_cell(model.get("makespan"))} | {gap_text} |')
    search = (optimal.get(schedules[-1]) or {}).get('search')
    if isinstance(search, Mapping):
        lines += ['', 'Search: ' + ', '.join(f'{k} {_cell(v)}' for k, v in search.items()
                                             if k not in ('order',))]
    ids = sorted({p['id'] for name in schedules for p in optimal[name]['packages']})
    jobs = {j.get('id'): j for j in optimal.get('jobs', []) if isinstance(j, Mapping)}
    lines += ['', '| Package | house | arrival (s) | deadline (s) | '
              + ' | '.join(f'{n} drop-off (s) | {n} lateness (s)' for n in schedules) + ' |',
              '|---|---|---|---|' + '---|---|' * len(schedules)]
    for pid in ids:
        j = jobs.get(pid, {})
        cells = [str(pid), _cell(j.get('house')), _cell(j.get('release')),
                 _cell(j.get('deadline'))]
        for name in schedules:
            p = next((q for q in optimal[name]['packages'] if q['id'] == pid), {})
            cells += [_cell(p.get('drop_simulated', p.get('drop_predicted'))),
                      _cell(p.get('lateness_simulated', p.get('lateness_predicted')))]
        lines.append('| ' + ' | '.join(cells) + ' |')
    return '\n'.join(lines) + '\n'


def _cell(value: Any) -> str:
    if isinstance(value, float):
        return f'{value:.1f}'
    if isinstance(value, (list, tuple)):
        return ', '.join(_cell(v) for v in value)
    if value is None:
        return '-'
    return str(value).replace('|', '\\|').replace('\n', ' ')


def mapping_markdown(data: Mapping[str, Any]) -> str:
    """A dict as Markdown: its scalars as a two-column table, each dict of dicts (rows) as a
    table of its own, other dicts as nested two-column tables."""
    scalars = {k: v for k, v in data.items() if not isinstance(v, Mapping)}
    lines: list[str] = []
    if scalars:
        lines += ['| | |', '|---|---|']
        lines += [f'| {_cell(k)} | {_cell(v)} |' for k, v in scalars.items()]
        lines.append('')
    for key, value in data.items():
        if not isinstance(value, Mapping):
            continue
        lines.append(f'**{key}**\n')
        rows = {k: v for k, v in value.items() if isinstance(v, Mapping)}
        if rows and len(rows) == len(value):
            columns: list[str] = []
            for row in rows.values():
                columns += [k for k in row if k not in columns]
            lines.append('| | ' + ' | '.join(_cell(c) for c in columns) + ' |')
            lines.append('|---|' + '---|' * len(columns))
            for name, row in rows.items():
                lines.append(f'| {_cell(name)} | '
                             + ' | '.join(_cell(row.get(c)) for c in columns) + ' |')
            lines.append('')
        else:
            lines.append(mapping_markdown(value))
    return '\n'.join(lines) + '\n'


# --- report.md --------------------------------------------------------------------------------

def _num(value: Any) -> str:
    return '-' if value is None else f'{value:.1f}'


def _worst(results: Mapping[str, Any]) -> Mapping[str, Any] | None:
    delivered = [p for p in results['packages'] if p.get('lateness') is not None]
    return max(delivered, key=lambda p: (p['lateness'], -p['id']), default=None)


def _image(lines: list[str], out: Path, name: str, caption: str) -> None:
    if (out / name).is_file():
        lines += [f'![{caption}]({name})', '', f'*{caption}* ([{name}]({name}))', '']


def makespan_source(by_algorithm: Mapping[str, Mapping[str, Any]]) -> list[str]:
    """Where the makespans' difference comes from: the turn-arounds each run made (the
    judge's count) at what one costs, and what is left, the order's own share."""
    runs = sorted(((r['makespan'], alg, r) for alg, r in by_algorithm.items()
                   if r.get('complete') and r.get('turn_arounds') is not None),
                  key=lambda run: run[0])
    if len(runs) < 2:
        return []
    (_, short, rs), (_, long_, rl) = runs[0], runs[-1]
    cost = DsParams().turn_around_s
    advantage = rl['makespan'] - rs['makespan']
    fewer = rl['turn_arounds'] - rs['turn_arounds']
    turns = fewer * cost
    made = f'{fewer} fewer' if fewer >= 0 else f'{-fewer} more'
    return ['## Where the makespan difference comes from', '',
            f'{short}: makespan {_num(rs["makespan"])} s with {rs["turn_arounds"]} '
            f'turn-arounds; {long_}: {_num(rl["makespan"])} s with {rl["turn_arounds"]} '
            '(the judge counts every half turn in place). A turn-around keeps the AGV '
            f'{cost:.1f} s on the spot (half a turn at the DS\'s turn-around rate, pi/8 '
            f'rad/s). {short} is {_num(advantage)} s the shorter and made {made} '
            f'turn-arounds: {_num(turns)} s of the difference are turn-arounds, '
            f'{_num(advantage - turns)} s the order itself (the legs\' lengths and the poses '
            'they start from). docs/scheduling.md replays Table 1 with instant turn-arounds '
            'and under the old shorter-way rule.', '']


def report_markdown(out: Path, by_algorithm: Mapping[str, Mapping[str, Any]],
                    optimal: Mapping[str, Any] | None, files: Sequence[Path]) -> str:
    """report.md: Table 1 filled in, the two metrics per algorithm, and every picture."""
    algs = list(by_algorithm)
    first = next(iter(by_algorithm.values()), {})
    scenario = first.get('scenario', '?')
    lines = [f'# APDS: scenario `{scenario}` under {" and ".join(algs)}', '',
             'Every number below is the ECS simulator\'s own record of one run per algorithm '
             '(' + ', '.join(f'[sim-{a}.json](sim-{a}.json)' for a in algs
                             if (out / f'sim-{a}.json').is_file()) + '), '
             f'{first.get("mode", "?")} mode, step {first.get("step", "?")} s. Times are '
             'simulation seconds; lateness = drop-off − deadline (negative: early).', '',
             '## Table 1 with both drop-off columns', '', table.markdown(by_algorithm).rstrip(),
             '', '## Maximum lateness and makespan', '']
    for alg, r in by_algorithm.items():
        worst = _worst(r)
        where = (f' (package {worst["id"]} to house {worst["house"]}: dropped off at '
                 f'{_num(worst["dropped_off"])} s, deadline {_num(worst["deadline"])} s)'
                 if worst else '')
        lines.append(f'- **{alg}**: maximum lateness **{_num(r["max_lateness"])} s**{where}; '
                     f'makespan **{_num(r["makespan"])} s** = latest drop-off '
                     f'{_num(r["latest_drop_off"])} s − earliest arrival '
                     f'{_num(r["earliest_arrival"])} s; {r["delivered"]}/{r["requested"]} '
                     f'delivered{"" if r["complete"] else " (the run did not complete)"}.')
    latest = [(r['latest_drop_off'], alg) for alg, r in by_algorithm.items()
              if r['latest_drop_off'] is not None]
    if latest:
        t, alg = max(latest)
        lines.append(f'- Latest drop-off of all: **{_num(t)} s** ({alg}).')
    lines += ['', 'Makespan (total completion time) is measured from the earliest arrival to '
              'the latest drop-off; maximum lateness is the largest drop-off − deadline over '
              'the packages.', '']
    lines += makespan_source(by_algorithm)
    lines += ['## The optimum', '']
    if optimal is None:
        lines += ['Not computed: `apds_ros2.analysis.optimal.compare` is not available '
                  '(hook: `apds_ros2.analysis.comparison.optimal_comparison`).', '']
    else:
        lines += [optimal_markdown(optimal).rstrip(), '']
    lines += ['## How each run went', '',
              '| Algorithm | sim time (s) | wall time (s) | max abs e (ft) | '
              'time beyond half-width (s) | off-track events | refusals |',
              '|---|---|---|---|---|---|---|']
    for alg, r in by_algorithm.items():
        d = r.get('displacement', {})
        lines.append(f'| {alg} | {_num(r.get("time"))} | {_num(r.get("wall_time"))} | '
                     f'{_num(d.get("max_abs"))} | {_num(d.get("time_beyond_half_width"))} | '
                     f'{d.get("off_track_events", "-")} | {r.get("refusals", "-")} |')
    lines += ['', '## Pictures', '', '### The APDS composition machine', '']
    if (out / 'diagram.png').is_file():
        lines += ['The AGV, SS and DS state machines inside the APDS, the ECS outside, and one '
                  'arrow per topic between them, as captured from the running system '
                  '([graph.json](graph.json)); vector version: [diagram.svg](diagram.svg).', '']
        _image(lines, out, 'diagram.png', 'APDS composition machine')
    else:
        lines += ['Not drawn: no graph was captured in this run.', '']
    sections = (('The driven path, coloured by |e(t)|', 'track', 'driven path under {}'),
                ('Displacement e(t) against ε1, ε2 and the half-width', 'displacement',
                 'e(t) under {}'),
                ('Each package: wait, travel, delivery', 'gantt', 'Gantt chart under {}'))
    for heading, stem, caption in sections:
        if any((out / f'{stem}-{a}.png').is_file() for a in algs):
            lines += [f'### {heading}', '']
            for alg in algs:
                _image(lines, out, f'{stem}-{alg}.png', caption.format(alg))
    if (out / 'lateness.png').is_file():
        lines += ['### Lateness per package', '']
        _image(lines, out, 'lateness.png', 'lateness per package, ' + ' vs '.join(algs))
    lines += ['## Files', '']
    lines += [f'- [{p.name}]({p.name})' for p in sorted(set(files), key=lambda p: p.name)]
    return '\n'.join(lines) + '\n'
