"""The demo's report folder: results.json, the table as Markdown and CSV, the plots, the
composition diagram (graph.json -> diagram.svg/png) and report.md, which ties them together.

Every number comes from the simulator's own records of each run (the results the ECS node
returns, also written as sim-<ALG>.json) and from the optimum's comparison the caller
computed (``apds_ros2.analysis.comparison``); this package renders, it computes nothing.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

from apds_ros2.analysis.optimal import TIMING
from apds_ros2.ecs.world import rounded
from apds_ros2.report import table
from apds_ros2.report.document import report_markdown

if TYPE_CHECKING:
    from concurrent.futures import Executor, Future

FLEET_FIELDS = ('safety_violations', 'min_separation', 'stalls', 'safety_distance')
PACKAGE_FIELDS = ('id', 'house', 'arrival', 'deadline', 'delivery_time', 'picked_up',
                  'dropped_off', 'lateness')


def summary(results: Mapping[str, Any]) -> dict[str, Any]:
    """The per-algorithm part of results.json."""
    fleet = 'vehicles' in results       # a fleet's record: who delivered each, the traffic
    fields = PACKAGE_FIELDS + (('vehicle',) if fleet else ())
    out = {
        'packages': [{k: p[k] for k in fields} for p in
                     sorted(results['packages'], key=lambda p: (p['arrival'], p['id']))],
        'max_lateness': results['max_lateness'],
        'makespan': results['makespan'],
        'latest_drop_off': results['latest_drop_off'],
        'earliest_arrival': results['earliest_arrival'],
        'complete': results['complete'],
        'sim_time': results['time'],
        'max_abs_displacement': results['displacement']['max_abs'],
        'turn_arounds': results.get('turn_arounds'),
        'end': results.get('end'),
        'lost': results.get('lost'),
    }
    if fleet:
        out.update({k: results[k] for k in FLEET_FIELDS})
        out['delivered_by_vehicle'] = {str(v['vehicle']): v['delivered']
                                       for v in results['vehicles']}
    return out


# --- the folder ----------------------------------------------------------------------------
def _json(doc: Mapping[str, Any]) -> str:
    return json.dumps(rounded(dict(doc)), indent=1, sort_keys=True) + '\n'


Optimal = Mapping[str, Any] | None


def write_report(out: Path, by_algorithm: Mapping[str, Mapping[str, Any]],
                 plots: bool = True, graph: Mapping[str, Any] | None = None,
                 optimal: Optimal | Callable[[], Optimal] = None,
                 helper: Executor | None = None) -> list[Path]:
    """Write the report files into ``out``; returns their paths.

    ``helper``: an executor of another process that draws the per-algorithm plots of every
    algorithm but the first, and the diagram, meanwhile (the pictures are most of the report's
    time; the files are the same).

    ``optimal``: the optimum's comparison (``analysis.comparison.optimal_comparison``'s dict;
    None: not computed), or a function returning it, called once the helper's pictures are
    under way so that the search and the drawing overlap.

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
    if callable(optimal):
        optimal = optimal()
    doc: dict[str, Any] = {alg: summary(r) for alg, r in by_algorithm.items()}
    timing: dict[str, Any] = {'run_wall_seconds': {
        alg: r['wall_time'] for alg, r in by_algorithm.items() if 'wall_time' in r}}
    if optimal is not None:
        optimal = dict(optimal)
        timing['optimal'] = optimal.pop(TIMING, None)
        doc['optimal'] = optimal
    (out / 'results.json').write_text(_json(doc))
    (out / 'timing.json').write_text(_json(timing))
    (out / 'table.md').write_text(table.markdown(by_algorithm))
    (out / 'table.csv').write_text(table.csv_text(by_algorithm))
    written += [out / 'results.json', out / 'timing.json', out / 'table.md', out / 'table.csv']
    if graph is not None:
        graph_file.write_text(_json(graph))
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
