"""What happened to each package, read from a run's pose trace: when the AGV reached the
house and when it was back at the station, which the simulator's record does not say (it
keeps arrival, pick-up and drop-off); the report's Gantt chart draws these phases.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from apds_ros2 import constants as c
from apds_ros2.track.geometry import Track, default_track

Results = Mapping[str, Any]


def trace_array(results: Results) -> np.ndarray:
    """The pose trace as an (N, 5) array: t, x, y, theta, e."""
    rows = results.get('trace') or []
    return np.asarray(rows, dtype=float).reshape(-1, 5)


def _first_within(trace: np.ndarray, t0: float, x: float, y: float, radius: float,
                  t1: float | None = None) -> float | None:
    """The first trace time >= t0 (and <= t1) at most ``radius`` ft from (x, y)."""
    if trace.size == 0:
        return None
    mask = trace[:, 0] >= t0 - 1e-9
    if t1 is not None:
        mask &= trace[:, 0] <= t1 + 1e-9
    near = mask & (np.hypot(trace[:, 1] - x, trace[:, 2] - y) <= radius)
    idx = np.flatnonzero(near)
    return float(trace[idx[0], 0]) if idx.size else None


def _stopped_since(trace: np.ndarray, t_end: float) -> float | None:
    """When the AGV last started standing still before ``t_end`` (pose unchanged)."""
    rows = trace[trace[:, 0] <= t_end + 1e-9]
    if len(rows) < 2:
        return None
    still = np.all(np.abs(np.diff(rows[:, 1:4], axis=0)) <= 1e-6, axis=1)
    if not still[-1]:
        return None
    moving = np.flatnonzero(~still)
    return float(rows[moving[-1] + 1, 0]) if moving.size else float(rows[0, 0])


def phases(results: Results, track: Track | None = None,
           radius: float = c.ARRIVAL_RADIUS_FT) -> list[dict[str, Any]]:
    """Per package, in arrival order: arrival, picked_up, at_house (the first trace time
    after pick-up within ``radius`` of the house, else when the AGV stopped there before the
    drop-off), dropped_off, back_at_station (first time after the drop-off within ``radius``
    of the pickup station), deadline and lateness. Times the record lacks are None."""
    trace = trace_array(results)
    track = track or default_track()
    station = track.pickup
    out = []
    for p in sorted(results['packages'], key=lambda p: (p['arrival'], p['id'])):
        hx, hy = p.get('location_x'), p.get('location_y')
        if hx is None or hy is None or (hx == 0.0 and hy == 0.0):
            house = track.houses.get(p['house'])
            hx, hy = (house.x, house.y) if house is not None else (math.nan, math.nan)
        picked, dropped = p.get('picked_up'), p.get('dropped_off')
        at_house = back = None
        if picked is not None:
            at_house = _first_within(trace, picked, hx, hy, radius, dropped)
            if at_house is None and dropped is not None:
                at_house = _stopped_since(trace, dropped)
        if dropped is not None:
            back = _first_within(trace, dropped, station.x, station.y, radius)
        out.append({'id': p['id'], 'house': p['house'], 'arrival': p['arrival'],
                    'picked_up': picked, 'at_house': at_house, 'dropped_off': dropped,
                    'back_at_station': back, 'deadline': p['deadline'],
                    'delivery_time': p['delivery_time'], 'lateness': p.get('lateness')})
    return out
