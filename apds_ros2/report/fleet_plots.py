"""The fleet experiment rendered (analysis/fleet_experiment.py): fleet_experiment.md (a table
per N), fleet_experiment.json, the metrics against N (fleet_vs_n.png) and one run's driven
paths, every vehicle in its colour (fleet_paths.png). The drawing is report/plots.py's: its
Agg figure, its track, its PNG without a version stamp, so the same data give the same bytes.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from apds_ros2.analysis.fleet_experiment import OPTIMAL, POLICIES
from apds_ros2.ecs.world import rounded
from apds_ros2.report.plots import ALGORITHM_COLOURS, _figure, _save, draw_track
from apds_ros2.track.geometry import Track, default_track

VEHICLE_COLOURS = ('#1f5fa8', '#d9730d', '#2e9e4f', '#8e44ad', '#c0392b', '#17a2b8',
                   '#7f6000', '#e377c2')
OPTIMAL_COLOUR = '#555555'
LABELS = {'makespan': 'makespan (s)', 'max_lateness': 'max lateness (s)',
          'utilisation': 'utilisation (round trip)'}


def _num(v: Any, fmt: str = '.1f') -> str:
    return '-' if v is None else format(v, fmt)


def markdown(doc: dict[str, Any], summary: Mapping[str, Any], command: str) -> str:
    """fleet_experiment.md: the settings, the calibration, and a table per N."""
    st, cal = doc['settings'], doc['calibration']
    summary = {str(n): e for n, e in summary.items()}
    lines = [
        '# The fleet: FCFS vs EDF vs the optimum against N', '',
        f'Produced by `{command}`.', '',
        f"{st['workloads']} workloads of {st['packages']} packages (seed {st['seed']}: workload "
        f"i has seed {st['seed']}*10000+i); arrivals uniform in [0, {st['window']}] s, houses "
        f"uniform, delivery times 1..6 s, deadline = arrival + uniform [{st['slack_min']}, "
        f"{st['slack_max']}] s. RUN = the composition (system/composition.py); MODEL = the "
        'fleet model (analysis/fleet_optimum.py) calibrated from it; OPTIMAL = branch and '
        f"bound on the model, node limit {st['node_limit']}. Means over the workloads; "
        'times in s. Utilisation = busy / (N x makespan), busy = pickup until back at the '
        'station (clipped to the makespan); carrying = pickup to drop-off.', '',
        f"Calibration (track {cal['track']}, lag {cal['lag']:g} s): to_drop "
        + ', '.join(f'house {h} {v:.1f}' for h, v in cal['to_drop'].items()) + '; busy '
        + ', '.join(f'house {h} {v:.1f}' for h, v in cal['busy'].items())
        + ' (delivery_time 0; a stand adds to both).', '']
    for n, e in summary.items():
        lines += [f'## N = {n}', '',
                  '| policy | makespan | max lateness | utilisation | carrying | '
                  'safety violations | stalls | min separation (ft) | complete |',
                  '|---|---|---|---|---|---|---|---|---|']
        for alg in POLICIES:
            r = e['runs'][alg]
            lines.append(f"| RUN {alg} | {_num(r['makespan'])} | {_num(r['max_lateness'])} | "
                         f"{_num(r['utilisation'], '.3f')} | "
                         f"{_num(r['carrying_utilisation'], '.3f')} | {r['safety_violations']} "
                         f"| {r['stalls']} | {_num(r['min_separation'])} | "
                         f"{r['complete']}/{e['workloads']} |")
        lost = [f"workload {r['index']} {alg}: vehicle {r['policies'][alg]['lost']['vehicle']} "
                f"lost at {r['policies'][alg]['lost']['time']:.1f} s"
                for r in doc['records'] if str(r['vehicles']) == n for alg in POLICIES
                if not r['policies'][alg]['complete'] and r['policies'][alg].get('lost')]
        note = (['', 'Not completed (left out of the means): ' + '; '.join(lost) + '.']
                if lost else [])
        m = e['model']
        if 'skipped' in m:
            lines += [*note, '', f"Optimum skipped: {m['skipped']}.", '']
            continue
        for name in (*POLICIES, OPTIMAL):
            lines.append(f"| MODEL {name} | {_num(m[name]['makespan'])} | "
                         f"{_num(m[name]['max_lateness'])} | "
                         f"{_num(m[name]['utilisation'], '.3f')} | | | | | |")
        lines += [*note, '', f"Optimum proven on {m['proven']}/{e['workloads']} workloads (at most "
                      f"{m['nodes_max']} prefixes bounded). Model error (model - run):"]
        for alg in POLICIES:
            er = m['error'][alg]
            if not er['runs']:
                lines.append(f'- {alg}: no run completed')
                continue
            lines.append(f"- {alg} ({er['runs']} runs): makespan {er['makespan']:+.1f} s, "
                         f"max lateness {er['max_lateness']:+.1f} s, drop-offs "
                         f"{er['mean_abs_drop']:.1f} s off on average "
                         f"({er['max_abs_drop']:.1f} s at most), "
                         f"{100 * er['same_vehicle']:.0f}% on the same vehicle")
        lines.append('')
    return '\n'.join(lines)


def metrics_plot(summary: Mapping[str, Any], path: Path) -> Path:
    """Makespan, max lateness and utilisation against N: the runs (solid), the optimum of
    the model (dashed, where there is one)."""
    ns = [int(n) for n in summary]
    fig = _figure(15, 4.6)
    for k, metric in enumerate(('makespan', 'max_lateness', 'utilisation')):
        ax = fig.add_subplot(1, 3, k + 1)
        for alg in POLICIES:
            ax.plot(ns, [summary[str(n)]['runs'][alg][metric] for n in ns], marker='o',
                    color=ALGORITHM_COLOURS[alg], label=f'{alg} (composition)')
        opt = [(n, summary[str(n)]['model'][OPTIMAL][metric]) for n in ns
               if OPTIMAL in summary[str(n)]['model']]
        if opt:
            ax.plot(*zip(*opt, strict=True), marker='s', linestyle='--', color=OPTIMAL_COLOUR,
                    label='OPTIMAL (fleet model)')
        ax.set_xticks(ns)
        ax.set_xlabel('vehicles N')
        ax.set_title(LABELS[metric], fontsize=11)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    return _save(fig, path)


def paths_plot(results: Mapping[str, Any], path: Path, track: Track | None = None,
               title: str = '') -> Path:
    """The track and every vehicle's driven path in its own colour, its start marked."""
    track = track or default_track()
    fig = _figure(10.5, 8.2)
    ax = fig.add_subplot()
    draw_track(ax, track)
    fleet = results.get('vehicles') or [{'vehicle': 1, 'trace': results['trace'],
                                         'delivered': results.get('delivered')}]
    for i, v in enumerate(fleet):
        trace = np.asarray(v['trace'], dtype=float).reshape(-1, 5)
        if not len(trace):
            continue
        colour = VEHICLE_COLOURS[i % len(VEHICLE_COLOURS)]
        offset = (i - (len(fleet) - 1) / 2) * 2.5     # side by side where they share the road
        ax.plot(trace[:, 1] + offset, trace[:, 2] + offset, color=colour, linewidth=1.6,
                alpha=0.85, zorder=4, label=f"vehicle {v['vehicle']} "
                                            f"({v.get('delivered', '?')} delivered)")
        ax.plot([trace[0, 1]], [trace[0, 2]], marker='o', markersize=9, color=colour,
                markeredgecolor='black', zorder=6)
    pad = 80.0
    ax.set_xlim(track.points[:, 0].min() - pad, track.points[:, 0].max() + pad)
    ax.set_ylim(track.points[:, 1].max() + pad, track.points[:, 1].min() - pad)
    ax.set_aspect('equal')
    ax.set_xlabel('x (ft)')
    ax.set_ylabel('y (ft, down)')
    sep = results.get('min_separation')
    ax.set_title(title or (f"{results.get('scenario', '')}: {len(fleet)} vehicles' driven paths "
                           f"(dots: starts; min separation {_num(sep)} ft, "
                           f"{results.get('safety_violations', 0)} safety violations)"),
                 fontsize=11)
    ax.legend(loc='center', fontsize=9, framealpha=0.9)
    return _save(fig, path)


def write(out: Path, doc: dict[str, Any], summary: Mapping[str, Any], command: str,
          paths_of: Mapping[str, Any] | None = None, plots: bool = True) -> list[Path]:
    """fleet_experiment.json and .md in ``out``; with ``plots`` fleet_vs_n.png and, given a
    run's results (``paths_of``), fleet_paths.png."""
    out.mkdir(parents=True, exist_ok=True)
    written = [out / 'fleet_experiment.json', out / 'fleet_experiment.md']
    written[0].write_text(json.dumps(rounded({**doc, 'summary': summary}), indent=1,
                                     sort_keys=True) + '\n')
    written[1].write_text(markdown(doc, summary, command))
    if plots:
        written.append(metrics_plot(summary, out / 'fleet_vs_n.png'))
        if paths_of is not None:
            written.append(paths_plot(paths_of, out / 'fleet_paths.png'))
    return written
