"""The report's pictures, from the simulator's results only (apds_ros2/ecs/world.py ``results``).

Per algorithm: the track with the driven path coloured by |e(t)| (``track_plot``), e(t) over
time against eps1, eps2 and the track's half-width (``displacement_plot``), and a Gantt chart of
each package's wait, travel and delivery (``gantt_plot``; the phases from ``analysis.phases``);
for all algorithms together, the lateness of each package (``lateness_plot``).
``write_plots`` writes them all.

matplotlib's object API on the Agg canvas (no pyplot, no global state), PNG without a version
stamp: the same results give the same bytes.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.collections import LineCollection
from matplotlib.colors import Normalize
from matplotlib.figure import Figure
from matplotlib.patches import Circle, Polygon

from apds_ros2 import constants as c
from apds_ros2.analysis.phases import phases, trace_array
from apds_ros2.report import table
from apds_ros2.track.geometry import Track, default_track

Results = Mapping[str, Any]

DPI = 120
HOUSE_COLOURS = {1: '#f2d530', 2: '#8dc63f', 3: '#4fb3e8'}     # as the course simulator
PICKUP_COLOUR = '#e8441c'
ALGORITHM_COLOURS = {c.FCFS: '#1f5fa8', c.EDF: '#d9730d'}
PHASE_COLOURS = {'wait': '#b8b8b8', 'travel': '#4c8bd6', 'delivery': '#2e9e4f',
                 'return': '#e4e4e4'}


def _figure(width: float, height: float) -> Figure:
    fig = Figure(figsize=(width, height), dpi=DPI, layout='constrained')
    FigureCanvasAgg(fig)
    return fig


def _save(fig: Figure, path: Path) -> Path:
    fig.savefig(path, dpi=DPI, facecolor='white', metadata={'Software': None})
    return path


def _colour(alg: str, index: int = 0) -> str:
    fallback = ('#6a3d9a', '#b15928', '#33a02c', '#e31a1c')
    return ALGORITHM_COLOURS.get(alg, fallback[index % len(fallback)])


# --- the track ---------------------------------------------------------------------------------

def _edges(track: Track) -> tuple[np.ndarray, np.ndarray]:
    """The two road edges, centreline +- width/2 along the normal."""
    pts = track.points
    tangent = np.roll(pts, -1, axis=0) - np.roll(pts, 1, axis=0)
    tangent /= np.hypot(tangent[:, 0], tangent[:, 1])[:, None]
    normal = np.column_stack([tangent[:, 1], -tangent[:, 0]])
    return pts + normal * track.half_width, pts - normal * track.half_width


def _area(pts: np.ndarray) -> float:
    x, y = pts[:, 0], pts[:, 1]
    return abs(0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y)))


def draw_track(ax: Any, track: Track, radius: float = c.ARRIVAL_RADIUS_FT) -> None:
    """Road, centreline, edges, houses and pickup station on ``ax`` (screen frame, y down)."""
    a, b = _edges(track)
    outer, inner = (a, b) if _area(a) > _area(b) else (b, a)
    ax.add_patch(Polygon(outer, closed=True, facecolor='#e6e6e6', edgecolor='none', zorder=0))
    ax.add_patch(Polygon(inner, closed=True, facecolor='white', edgecolor='none', zorder=0))
    for edge in (outer, inner):
        closed = np.vstack([edge, edge[:1]])
        ax.plot(closed[:, 0], closed[:, 1], color='#555555', linewidth=0.9, zorder=1,
                label='road edges (centreline ± width/2)' if edge is outer else None)
    centre = np.vstack([track.points, track.points[:1]])
    ax.plot(centre[:, 0], centre[:, 1], color='#555555', linewidth=0.8, linestyle=(0, (6, 4)),
            zorder=1, label='centreline')
    places = [('pickup station', track.pickup, PICKUP_COLOUR)]
    places += [(f'house {n}', p, HOUSE_COLOURS.get(n, '#999999')) for n, p in track.houses.items()]
    cx, cy = track.points[:, 0].mean(), track.points[:, 1].mean()
    for i, (name, place, colour) in enumerate(places):
        ax.add_patch(Circle((place.x, place.y), radius, facecolor='none', edgecolor=colour,
                            linewidth=1.0, linestyle=(0, (3, 3)), zorder=2,
                            label=f'{radius:g} ft arrival radius' if i == 0 else None))
        ax.plot([place.x], [place.y], marker='s', markersize=11, color=colour,
                markeredgecolor='black', zorder=5)
        dx, dy = place.x - cx, place.y - cy
        n = math.hypot(dx, dy) or 1.0
        ax.annotate(name, (place.x, place.y), xytext=(place.x + dx / n * 70,
                                                       place.y + dy / n * 60),
                    ha='center', va='center', fontsize=11, fontweight='bold', zorder=6,
                    bbox={'boxstyle': 'round,pad=0.25', 'facecolor': 'white',
                          'edgecolor': colour},
                    arrowprops={'arrowstyle': '-', 'color': '#444444', 'linewidth': 0.8})


def track_plot(results: Results, algorithm: str, path: Path, track: Track | None = None,
               e_max: float | None = None) -> Path:
    """The course with the driven path coloured by |e(t)|."""
    track = track or default_track()
    trace = trace_array(results)
    fig = _figure(10.5, 8.2)
    ax = fig.add_subplot()
    draw_track(ax, track)
    abs_e = np.abs(trace[:, 4]) if len(trace) else np.zeros(0)
    top = e_max or max(float(abs_e.max()) if abs_e.size else 0.0, c.EPSILON_2_FT * 1.5)
    norm = Normalize(0.0, top)
    if len(trace) >= 2:
        xy = trace[:, 1:3]
        segments = np.stack([xy[:-1], xy[1:]], axis=1)
        colour_by = np.maximum(abs_e[:-1], abs_e[1:])
        lines = LineCollection(segments, cmap='plasma', norm=norm, linewidths=2.2, zorder=4)
        lines.set_array(colour_by)
        ax.add_collection(lines)
        bar = fig.colorbar(lines, ax=ax, shrink=0.8, pad=0.01)
        marks = []
        for value, name, style, word in (
                (c.EPSILON_1_FT, 'ε1', '-', 'solid'), (c.EPSILON_2_FT, 'ε2', '--', 'dashed'),
                (track.half_width, 'half-width', ':', 'dotted')):
            if value <= top:
                bar.ax.axhline(value, color='black', linewidth=1.4, linestyle=style)
                marks.append(f'{name} {value:.3g} ({word})')
        bar.set_label('|e(t)|: distance of the AGV centre from the centreline (ft)\n'
                      'lines: ' + ', '.join(marks), fontsize=9)
    xs = np.concatenate([track.points[:, 0], trace[:, 1]]) if len(trace) else track.points[:, 0]
    ys = np.concatenate([track.points[:, 1], trace[:, 2]]) if len(trace) else track.points[:, 1]
    pad = 80.0
    ax.set_xlim(xs.min() - pad, xs.max() + pad)
    ax.set_ylim(ys.max() + pad, ys.min() - pad)       # screen frame: y grows downwards
    ax.set_aspect('equal')
    ax.set_xlabel('x (ft)')
    ax.set_ylabel('y (ft, down)')
    d = results.get('displacement', {})
    ax.set_title(f'{algorithm}: the driven path coloured by |e(t)|  '
                 f'(max |e| {d.get("max_abs", float("nan")):.1f} ft, '
                 f'{d.get("time_beyond_half_width", float("nan")):.0f} s of '
                 f'{results.get("time", float("nan")):.0f} s beyond the half-width '
                 f'{track.half_width:g} ft)', fontsize=11)
    ax.legend(loc='center', fontsize=9, framealpha=0.9)
    return _save(fig, path)


# --- e(t) ------------------------------------------------------------------------------------

def displacement_plot(results: Results, algorithm: str, path: Path,
                      half_width: float | None = None, t_max: float | None = None) -> Path:
    """e(t) with the +-eps1 and +-eps2 bands and the track's half-width."""
    trace = trace_array(results)
    if half_width is None:
        half_width = results.get('displacement', {}).get('half_width', default_track().half_width)
    fig = _figure(13, 4.8)
    ax = fig.add_subplot()
    ax.axhspan(-c.EPSILON_1_FT, c.EPSILON_1_FT, color='#d8f0d8', zorder=0,
               label=f'|e| < ε1 = {c.EPSILON_1_FT:g} ft (a turn ends)')
    for sign in (1, -1):
        ax.axhline(sign * c.EPSILON_2_FT, color='#d9730d', linestyle='--', linewidth=1.2,
                   label=f'±ε2 = {c.EPSILON_2_FT:g} ft (a turn starts)' if sign > 0 else None)
        ax.axhline(sign * half_width, color='#555555', linestyle=':', linewidth=1.4,
                   label=f'±half-width = {half_width:g} ft (road edge)' if sign > 0 else None)
    ax.axhline(0, color='#999999', linewidth=0.6)
    if len(trace):
        ax.plot(trace[:, 0], trace[:, 4], color='#1f3b73', linewidth=0.9, label='e(t)')
    for i, p in enumerate(sorted(results['packages'], key=lambda p: (p['arrival'], p['id']))):
        if p.get('dropped_off') is not None:
            ax.axvline(p['dropped_off'], color='#2e9e4f', linewidth=0.8, alpha=0.7,
                       label='drop-off' if i == 0 else None)
            ax.annotate(f'#{p["id"]}→h{p["house"]}', (p['dropped_off'], 1.0),
                        xycoords=('data', 'axes fraction'), xytext=(2, -2),
                        textcoords='offset points', fontsize=7, va='top', color='#2e7d32')
    ax.set_xlim(0, t_max or (float(trace[-1, 0]) if len(trace) else 1.0))
    ax.set_xlabel('simulation time t (s)')
    ax.set_ylabel('e(t) (ft, > 0: track to the right)')
    d = results.get('displacement', {})
    ax.set_title(f'{algorithm}: displacement e(t) of the AGV from the centreline  '
                 f'(max |e| {d.get("max_abs", float("nan")):.1f} ft)', fontsize=11)
    fig.legend(loc='outside lower center', fontsize=8, ncol=6, frameon=False)
    ax.grid(alpha=0.3)
    return _save(fig, path)


# --- Gantt -----------------------------------------------------------------------------------

def gantt_plot(results: Results, algorithm: str, path: Path, track: Track | None = None,
               t_max: float | None = None) -> Path:
    """Per package: wait, travel and delivery bars, the return to the station, the deadline."""
    rows = phases(results, track)
    latest = max([v for r in rows for v in (r['dropped_off'], r['back_at_station'])
                  if v is not None] or [1.0])
    horizon = t_max or latest * 1.04
    fig = _figure(13, 1.4 + 0.55 * max(len(rows), 1))
    ax = fig.add_subplot()
    height = 0.6
    for i, r in enumerate(rows):
        y = len(rows) - 1 - i
        spans = (('wait', r['arrival'], r['picked_up']),
                 ('travel', r['picked_up'], r['at_house']),
                 ('delivery', r['at_house'], r['dropped_off']),
                 ('return', r['dropped_off'], r['back_at_station']))
        for name, t0, t1 in spans:
            if t0 is None or t1 is None:
                continue
            ax.broken_barh([(t0, max(t1 - t0, 0.0))], (y - height / 2, height),
                           facecolors=PHASE_COLOURS[name], edgecolor='#333333',
                           linewidth=0.4, hatch='//' if name == 'return' else None,
                           label=name if i == 0 else None, zorder=2)
        dl = r['deadline']
        if dl <= horizon:
            ax.plot([dl, dl], [y - 0.42, y + 0.42], color='#c0392b', linewidth=2.2, zorder=3,
                    label='deadline' if i == 0 else None)
        else:
            ax.annotate(f'→ deadline {dl:g} s', (horizon, y), xytext=(4, 0),
                        textcoords='offset points', ha='left', va='center', fontsize=8,
                        color='#c0392b', zorder=4, annotation_clip=False)
        if r['dropped_off'] is not None and r['lateness'] is not None:
            late = r['lateness']
            text = f'late {late:+.1f} s' if late > 0 else f'{-late:.1f} s early'
            right = r['dropped_off'] > 0.5 * horizon
            ax.annotate(text, (r['dropped_off'], y + height / 2), xytext=(-2 if right else 3, 1),
                        textcoords='offset points', fontsize=7.5, va='bottom',
                        ha='right' if right else 'left',
                        color='#c0392b' if late > 0 else '#2e7d32', zorder=4)
    ax.set_yticks(range(len(rows)))
    ax.set_yticklabels([f'#{r["id"]} house {r["house"]} (arr {r["arrival"]:g})'
                        for r in reversed(rows)], fontsize=9)
    ax.set_ylim(-0.8, len(rows) - 0.2)
    ax.set_xlim(0, horizon)
    ax.set_xlabel('simulation time (s)')
    ax.grid(axis='x', alpha=0.3)
    handles, labels = ax.get_legend_handles_labels()
    names = {'wait': 'wait (arrival → pick-up)', 'travel': 'travel (pick-up → at the house)',
             'delivery': 'delivery (at the house → drop-off)',
             'return': 'return to the station', 'deadline': 'deadline'}
    fig.legend(handles, [names.get(n, n) for n in labels], loc='outside lower center', ncol=5,
               fontsize=8, frameon=False)
    ax.set_title(f'{algorithm}: each package from request to drop-off  '
                 f'(max lateness {_num(results.get("max_lateness"))} s, '
                 f'makespan {_num(results.get("makespan"))} s)', fontsize=11)
    return _save(fig, path)


def _num(v: Any) -> str:
    return '-' if v is None else f'{v:.1f}'


# --- lateness ----------------------------------------------------------------------------------

def lateness_plot(by_algorithm: Mapping[str, Results], path: Path) -> Path:
    """Each package's lateness under every algorithm, side by side (bars clipped when one
    package's lateness would squash the others; the clipped value is written on the bar)."""
    algs = list(by_algorithm)
    rows = table.rows(by_algorithm)
    values = {alg: [r.get(f'{alg}_lateness') for r in rows] for alg in algs}
    per_package = sorted((max((abs(values[a][i]) for a in algs if values[a][i] is not None),
                              default=0.0) for i in range(len(rows))), reverse=True)
    limit = None
    if len(per_package) >= 2 and per_package[1] > 0 and per_package[0] > 2.5 * per_package[1]:
        limit = 1.35 * per_package[1]
    fig = _figure(max(8.0, 1.2 * len(rows) + 2), 5.2)
    ax = fig.add_subplot()
    width = 0.8 / max(len(algs), 1)
    x = np.arange(len(rows))
    for j, alg in enumerate(algs):
        colour = _colour(alg, j)
        raw = [v if v is not None else 0.0 for v in values[alg]]
        shown = [max(-limit, min(limit, v)) if limit else v for v in raw]
        pos = x - 0.4 + width * (j + 0.5)
        ax.bar(pos, shown, width * 0.92, color=colour, label=alg, zorder=2)
        for px, v, s, missing in zip(pos, raw, shown, (v is None for v in values[alg]),
                                     strict=True):
            clipped = s != v
            text = 'not delivered' if missing else f'{v:.1f}'
            if clipped:     # the true value inside the bar, and a break mark
                ax.annotate(text, (px, s), xytext=(0, 6 if s < 0 else -6),
                            textcoords='offset points', ha='center',
                            va='bottom' if s < 0 else 'top', fontsize=7, rotation=90,
                            color='white', fontweight='bold', zorder=4)
                ax.plot([px - width * 0.45, px + width * 0.45], [s * 0.80, s * 0.84],
                        color='white', linewidth=3, zorder=3)
            else:
                ax.annotate(text, (px, s), xytext=(0, 3 if s >= 0 else -3),
                            textcoords='offset points', ha='center',
                            va='bottom' if s >= 0 else 'top', fontsize=7,
                            rotation=90 if len(rows) > 6 else 0, zorder=3)
        worst = by_algorithm[alg].get('max_lateness')
        if worst is not None and (limit is None or abs(worst) <= limit):
            ax.axhline(worst, color=colour, linestyle='--', linewidth=1.0, zorder=1,
                       label=f'{alg} max lateness {worst:.1f} s')
    ax.axhline(0, color='black', linewidth=0.9)
    ax.text(1.0, 0, ' deadline', transform=ax.get_yaxis_transform(), va='center', fontsize=8)
    ax.set_xticks(x)
    first = algs[0] if algs else ''
    ax.set_xticklabels([f'#{r.get(f"{first}_id", i + 1)} house {r["house"]}\n'
                        f'arr {r["arrival"]:g} s\ndl {r["deadline"]:g} s'
                        for i, r in enumerate(rows)], fontsize=8)
    ax.set_ylabel('lateness = drop-off − deadline (s); < 0: early')
    shown_all = [max(-limit, min(limit, v)) if limit else v
                 for vs in values.values() for v in vs if v is not None] or [0.0]
    lo, hi = min(min(shown_all), 0.0), max(max(shown_all), 0.0)
    span = (hi - lo) or 1.0
    ax.set_ylim(lo - 0.16 * span * (lo < 0), hi + 0.16 * span * (hi > 0) + 0.02 * span)
    ax.grid(axis='y', alpha=0.3)
    ax.legend(fontsize=8, loc='best')
    ax.set_title('Lateness of each package (Table 1 order), ' + ' vs '.join(algs)
                 + (f'; bars broken at ±{limit:.0f} s, true values written on them'
                    if limit else ''), fontsize=11)
    return _save(fig, path)


# --- all of them -----------------------------------------------------------------------------

def write_plots(out: Path, by_algorithm: Mapping[str, Results],
                track: Track | None = None, only: Sequence[str] | None = None,
                lateness: bool = True) -> list[Path]:
    """Every plot for ``by_algorithm`` into ``out``; the per-algorithm ones share their scales
    so that the algorithms compare at a glance. ``only``: the per-algorithm plots of these
    algorithms alone (on the scales of all), and ``lateness=False`` without the lateness plot,
    so that two processes can share the work and write the same files."""
    track = track or default_track()
    out.mkdir(parents=True, exist_ok=True)
    traces = {alg: trace_array(r) for alg, r in by_algorithm.items()}
    e_max = max([float(np.abs(t[:, 4]).max()) for t in traces.values() if len(t)]
                + [c.EPSILON_2_FT * 1.5])
    t_end = max([float(t[-1, 0]) for t in traces.values() if len(t)] or [1.0])
    # The Gantt charts also show the deadlines not far beyond the end of the runs.
    near = [p['deadline'] for r in by_algorithm.values() for p in r['packages']
            if p['deadline'] <= 1.5 * t_end]
    gantt_end = max([t_end, *near]) * 1.03
    written: list[Path] = []
    for alg, results in by_algorithm.items():
        if only is not None and alg not in only:
            continue
        written.append(track_plot(results, alg, out / f'track-{alg}.png', track, e_max=e_max))
        written.append(displacement_plot(results, alg, out / f'displacement-{alg}.png',
                                         track.half_width, t_max=t_end))
        written.append(gantt_plot(results, alg, out / f'gantt-{alg}.png', track,
                                  t_max=gantt_end))
    if lateness:
        written.append(lateness_plot(by_algorithm, out / 'lateness.png'))
    return written


def plot_names(algorithms: Sequence[str]) -> dict[str, list[str]]:
    """The file names ``write_plots`` uses, by kind."""
    return {'track': [f'track-{a}.png' for a in algorithms],
            'displacement': [f'displacement-{a}.png' for a in algorithms],
            'gantt': [f'gantt-{a}.png' for a in algorithms],
            'lateness': ['lateness.png']}
