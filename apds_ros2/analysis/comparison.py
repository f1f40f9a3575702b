"""The optimum the demo's report shows: which service model, and whether there is one.

The demo runs FCFS and EDF through the system; this compares them with the optimal schedule
(``optimal.compare``), replayed through the composition so its simulated figures are real.
The report (``apds_ros2.report``) only renders the dict this returns.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from apds_ros2.analysis import service
from apds_ros2.analysis.optimal import compare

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
    if model == 'table':
        return compare(dict(by_algorithm), model=service.calibrated_model(), options=options)
    return compare(dict(by_algorithm), options=options)
