"""Table 1 with both drop-off columns, from the simulator's results of one run per algorithm.

Rows are keyed by arrival order (the spec's Table 1 order); every number comes from the
simulator's own records (apds_ros2/ecs/world.py), nothing is recomputed from a model.
"""

from __future__ import annotations

import csv
import io
from collections.abc import Mapping, Sequence
from typing import Any

from apds_ros2.ecs.results import rounded

Results = Mapping[str, Any]


def rows(by_algorithm: Mapping[str, Results]) -> list[dict[str, Any]]:
    """One row per package: the request and, per algorithm, drop-off and lateness."""
    out: dict[int, dict[str, Any]] = {}
    for algorithm, results in by_algorithm.items():
        ordered = sorted(results['packages'], key=lambda p: (p['arrival'], p['id']))
        for index, p in enumerate(ordered):
            row = out.setdefault(index, {
                'arrival': p['arrival'], 'delivery_time': p['delivery_time'],
                'house': p['house'], 'deadline': p['deadline']})
            row[f'{algorithm}_id'] = p['id']
            row[f'{algorithm}_picked_up'] = p['picked_up']
            row[f'{algorithm}_dropped_off'] = p['dropped_off']
            row[f'{algorithm}_lateness'] = p['lateness']
            if 'vehicle' in p:                   # a fleet's: who delivered it
                row[f'{algorithm}_vehicle'] = p['vehicle']
    return [out[k] for k in sorted(out)]


def fleet_line(results: Results) -> str:
    """A fleet's traffic record in words ('' for one vehicle): the judge's safety violations
    and stalls, and how many packages each vehicle delivered."""
    if 'vehicles' not in results:
        return ''
    per = '/'.join(str(v['delivered']) for v in results['vehicles'])
    closest = results.get('min_separation')
    return (f"{len(results['vehicles'])} vehicles, delivered {per}; safety violations "
            f"{results['safety_violations']} (closest {_fmt(closest)} ft), stalls "
            f"{results['stalls']}")


def _fmt(value: Any) -> str:
    if value is None:
        return '-'
    if isinstance(value, float):
        return f'{value:.1f}'
    return str(value)


def _secs(value: Any) -> str:
    return '-' if value is None else f'{_fmt(value)} s'


def summary(by_algorithm: Mapping[str, Results]) -> list[tuple[str, Any, Any, Any]]:
    """(algorithm, max lateness, makespan, latest drop-off) per algorithm."""
    return [(alg, r['max_lateness'], r['makespan'], r['latest_drop_off'])
            for alg, r in by_algorithm.items()]


def ending(results: Results) -> str:
    """How the run ended, as the simulator's judge says: 'all delivered at 615.9 s', 'lost at
    15.8 s' ('-' when the record has no end)."""
    end = results.get('end')
    if not end:
        return '-'
    return f"{end['reason']} at {_fmt(float(end['time']))} s"


def markdown(by_algorithm: Mapping[str, Results]) -> str:
    algs = list(by_algorithm)
    head = ['Arrival (s)', 'Delivery time (s)', 'House', 'Deadline (s)']
    fleet = any('vehicle' in p for r in by_algorithm.values() for p in r['packages'])
    for alg in algs:
        head += [f'Dropped off, {alg} (s)', f'Lateness, {alg} (s)']
        head += [f'Vehicle, {alg}'] if fleet else []
    lines = ['| ' + ' | '.join(head) + ' |', '|' + '---|' * len(head)]
    for row in rows(by_algorithm):
        cells = [row['arrival'], row['delivery_time'], row['house'], row['deadline']]
        for alg in algs:
            cells += [row.get(f'{alg}_dropped_off'), row.get(f'{alg}_lateness')]
            if f'{alg}_vehicle' in row:
                cells.append(row[f'{alg}_vehicle'])
        lines.append('| ' + ' | '.join(_fmt(v) for v in cells) + ' |')
    lines += ['', '| Algorithm | Max lateness (s) | Makespan (s) | Latest drop-off (s) '
                  '| Turn-arounds | End |', '|---|---|---|---|---|---|']
    for alg, lateness, makespan, latest in summary(by_algorithm):
        r = by_algorithm[alg]
        lines.append(f'| {alg} | {_fmt(lateness)} | {_fmt(makespan)} | {_fmt(latest)} '
                     f'| {_fmt(r.get("turn_arounds"))} | {ending(r)} |')
    fleet = [f'- {alg}: {fleet_line(r)}' for alg, r in by_algorithm.items() if fleet_line(r)]
    if fleet:
        lines += ['', *fleet]
    return '\n'.join(lines) + '\n'


def csv_text(by_algorithm: Mapping[str, Results]) -> str:
    """The rows with the numbers as the simulator's record writes them (``rounded``: the
    same bytes from a live run's results as from its record, e.g. read back from a bag)."""
    table = rounded(rows(by_algorithm))
    fields: list[str] = []
    for row in table:
        fields += [k for k in row if k not in fields]
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=fields, lineterminator='\n')
    writer.writeheader()
    writer.writerows(table)
    return buf.getvalue()


def text(by_algorithm: Mapping[str, Results], algorithms: Sequence[str] | None = None) -> str:
    """A fixed-width table for the terminal."""
    algs = list(algorithms or by_algorithm)
    head = f"{'arrival':>7} {'deliv':>5} {'house':>5} {'deadline':>8}"
    fleet = any('vehicle' in p for r in by_algorithm.values() for p in r['packages'])
    for alg in algs:
        head += f" {alg + ' drop':>10} {alg + ' late':>10}" + (f" {'veh':>4}" if fleet else '')
    lines = [head, '-' * len(head)]
    for row in rows(by_algorithm):
        line = (f"{_fmt(row['arrival']):>7} {_fmt(row['delivery_time']):>5} "
                f"{row['house']:>5} {_fmt(row['deadline']):>8}")
        for alg in algs:
            line += (f" {_fmt(row.get(f'{alg}_dropped_off')):>10}"
                     f" {_fmt(row.get(f'{alg}_lateness')):>10}")
            if f'{alg}_vehicle' in row:
                line += f" {'v' + str(row[f'{alg}_vehicle']):>4}"
        lines.append(line)
    lines.append('')
    for alg, lateness, makespan, latest in summary(by_algorithm):
        r = by_algorithm[alg]
        lines.append(f'{alg:>5}: max lateness {_secs(lateness)}, makespan {_secs(makespan)} '
                     f'(latest drop-off {_secs(latest)}), {_fmt(r.get("turn_arounds"))} '
                     f'turn-arounds; end: {ending(r)}')
        if fleet_line(r):
            lines.append(f'{"":>5}  {fleet_line(r)}')
    return '\n'.join(lines) + '\n'
