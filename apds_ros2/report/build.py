"""The demo's report folder: results.json, the table as Markdown and CSV, the plots, the
composition diagram (graph.json -> diagram.svg/png) and report.md, which ties them together.

Every number comes from the simulator's own records of each run (the results the ECS node
returns, also written as sim-<ALG>.json); nothing is recomputed from a model.
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from apds_ros2.ecs.world import rounded
from apds_ros2.report import table

if TYPE_CHECKING:
    from concurrent.futures import Executor, Future

PACKAGE_FIELDS = ('id', 'house', 'arrival', 'deadline', 'delivery_time', 'picked_up',
                  'dropped_off', 'lateness')


def summary(results: Mapping[str, Any]) -> dict[str, Any]:
    """The per-algorithm part of results.json."""
    return {
        'packages': [{k: p[k] for k in PACKAGE_FIELDS} for p in
                     sorted(results['packages'], key=lambda p: (p['arrival'], p['id']))],
        'max_lateness': results['max_lateness'],
        'makespan': results['makespan'],
        'latest_drop_off': results['latest_drop_off'],
        'earliest_arrival': results['earliest_arrival'],
        'complete': results['complete'],
        'sim_time': results['time'],
        'max_abs_displacement': results['displacement']['max_abs'],
    }


# --- the optimum (another module's job; used when it is there) -------------------------------

OPTIMUM_MODELS = ('table', 'exact', 'none')


def optimal_comparison(by_algorithm: Mapping[str, Mapping[str, Any]], model: str = 'table',
                       options: Any = None) -> dict[str, Any] | None:
    """``apds_ros2.analysis.optimal.compare``: the optimal schedule vs FCFS and EDF, on the
    measured service-time table (``model='table'``: instant, approximate) or on the exact
    leg-by-leg model (``'exact'``: ~1 min for Table 1); None for ``'none'`` or when a run
    did not complete (the optimum of an unfinished workload is not defined). The optimum's
    order is always replayed through the composition, so its simulated figures are real.
    ``options``: the OfflineOptions the runs were made with (controller, turn clock)."""
    if model not in OPTIMUM_MODELS:
        raise ValueError(f'optimum model must be one of {OPTIMUM_MODELS}, not {model!r}')
    if model == 'none' or not by_algorithm or not all(
            r.get('complete') for r in by_algorithm.values()):
        return None
    from apds_ros2.analysis import service
    from apds_ros2.analysis.optimal import compare
    if model == 'table':
        return compare(dict(by_algorithm), model=service.calibrated_model(), options=options)
    return compare(dict(by_algorithm), options=options)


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
    lines += ['## The optimum', '']
    if optimal is None:
        lines += ['Not computed: `apds_ros2.analysis.optimal.compare` is not available '
                  '(hook: `apds_ros2.report.build.optimal_comparison`).', '']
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


# --- the folder ----------------------------------------------------------------------------

def write_report(out: Path, by_algorithm: Mapping[str, Mapping[str, Any]],
                 plots: bool = True, graph: Mapping[str, Any] | None = None,
                 optimum: str = 'table', offline_options: Any = None,
                 helper: Executor | None = None) -> list[Path]:
    """Write the report files into ``out``; returns their paths.

    ``helper``: an executor of another process that draws the per-algorithm plots of every
    algorithm but the first, and the diagram, meanwhile (the pictures are most of the report's
    time; the files are the same).

    ``optimum``/``offline_options``: how the optimal schedule is computed
    (``optimal_comparison``).

    ``graph`` is the captured ROS graph (``apds_ros2.report.graph``); it is saved as
    graph.json and drawn as diagram.svg/png. Without one, a graph.json already in ``out`` is
    drawn, if there is one. ``plots=False`` skips every picture (plots and diagram).
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    written: list[Path] = []
    graph_file = out / 'graph.json'
    drawn = graph if graph is not None or not plots or not graph_file.is_file() else json.loads(
        graph_file.read_text())
    pictures: list[Future] = []        # drawn by the helper meanwhile
    if plots:
        from apds_ros2.report import diagram
        from apds_ros2.report import plots as plotting
        algs = list(by_algorithm)
        if helper is not None and len(algs) > 1:
            pictures.append(helper.submit(plotting.write_plots, out, by_algorithm,
                                          only=algs[1:], lateness=False))
            if drawn is not None:
                pictures.append(helper.submit(diagram.write, drawn, out))
                drawn = None
    doc: dict[str, Any] = {alg: summary(r) for alg, r in by_algorithm.items()}
    optimal = optimal_comparison(by_algorithm, optimum, offline_options)
    if optimal is not None:
        doc['optimal'] = optimal
    (out / 'results.json').write_text(json.dumps(rounded(doc), indent=1, sort_keys=True) + '\n')
    (out / 'table.md').write_text(table.markdown(by_algorithm))
    (out / 'table.csv').write_text(table.csv_text(by_algorithm))
    written += [out / 'results.json', out / 'table.md', out / 'table.csv']
    if graph is not None:
        graph_file.write_text(json.dumps(rounded(dict(graph)), indent=1, sort_keys=True) + '\n')
        written.append(graph_file)
    if plots:
        written += plotting.write_plots(out, by_algorithm,
                                        only=algs[:1] if pictures else None)
        if drawn is not None:
            written += diagram.write(drawn, out)
        for future in pictures:
            written += future.result()
    written.append(out / 'report.md')
    sims = [out / f'sim-{alg}.json' for alg in by_algorithm if (out / f'sim-{alg}.json').is_file()]
    (out / 'report.md').write_text(report_markdown(out, by_algorithm, optimal, written + sims))
    return written
