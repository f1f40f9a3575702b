"""The live view's JSON channels: each record as a dict from the simulator's and the APDS's
values, and its JSON Schema (the field names carry their units), pure: no ROS, no Foxglove.

The pose record is in the course's own units (ft, the screen frame, rad), exactly as the
simulator's results 'trace' holds it; the others are for plots and panels (docs/foxglove.md).
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from typing import Any

# SimEvent kinds (apds_interfaces/msg/SimEvent.msg) by name, and which deserve a warning.
EVENT_NAMES = {0: 'arrived', 1: 'picked_up', 2: 'delivered', 3: 'refused', 4: 'off_track',
               5: 'back_on_track', 6: 'algorithm', 7: 'run_complete'}
WARNING_KINDS = frozenset((3, 4))


def _schema(title: str, fields: dict[str, tuple[str, str]]) -> dict[str, Any]:
    """An object schema: field -> (JSON type, description)."""
    return {'title': title, 'type': 'object',
            'properties': {k: {'type': t, 'description': d} for k, (t, d) in fields.items()},
            'required': list(fields)}


POSE_SCHEMA = _schema('apds.Pose', {
    't': ('number', 'simulated time, s'),
    'x': ('number', 'AGV centre x, ft, course screen frame (x right)'),
    'y': ('number', 'AGV centre y, ft, course screen frame (y down)'),
    'theta': ('number', 'heading, rad, in the y-down frame'),
    'e': ('number', 'e(t): sideways distance to the centreline, ft (> 0: track to the right)')})
DISPLACEMENT_SCHEMA = _schema('apds.Displacement', {
    't_s': ('number', 'simulated time, s'),
    'e_ft': ('number', 'e(t), ft'),
    'abs_e_ft': ('number', '|e(t)|, ft'),
    'eps1_ft': ('number', 'epsilon_1, ft: a turn ends when |e| < eps1'),
    'eps2_ft': ('number', 'epsilon_2, ft: a turn starts when |e| > eps2'),
    'half_width_ft': ('number', "the track's half-width, ft")})
VELOCITY_SCHEMA = _schema('apds.Velocity', {
    't_s': ('number', 'simulated time, s'),
    'vx_ftps': ('number', 'commanded x velocity, ft/s (screen frame)'),
    'vy_ftps': ('number', 'commanded y velocity, ft/s (screen frame, y down)'),
    'speed_ftps': ('number', 'commanded speed, ft/s'),
    'omega_radps': ('number', 'commanded angular velocity, rad/s')})
QUEUE_SCHEMA = _schema('apds.Queue', {
    't_s': ('number', 'simulated time the queue was read, s'),
    'count': ('integer', 'packages waiting or on board'),
    'ids': ('array', 'package ids, in queue order'),
    'packages': ('array', 'id, house, delivery_time_s, deadline_s, arrival_s per package')})
ALGORITHM_SCHEMA = _schema('apds.Algorithm', {
    't_s': ('number', 'simulated time it was heard, s'),
    'algorithm': ('string', 'FCFS or EDF')})
APDS_SCHEMA = _schema('apds.State', {
    't_s': ('number', 'simulated time, s'),
    'agv_state': ('string', "the AGV machine's state (stop, straight, left, right, ...)"),
    'ds_phase': ('string', "the DS's phase (at_station, to_house, delivering, returning)"),
    'carried': ('integer', 'the package on board, 0 if none'),
    'delivered': ('integer', 'packages the DS reported delivered')})


def pose(t: float, x: float, y: float, theta: float, e: float) -> dict[str, float]:
    """One simulator sample, as the results' trace row (t, x, y, theta, e)."""
    return {'t': t, 'x': x, 'y': y, 'theta': theta, 'e': e}


def displacement(t: float, e: float, eps1: float, eps2: float,
                 half_width: float) -> dict[str, float]:
    return {'t_s': t, 'e_ft': e, 'abs_e_ft': abs(e), 'eps1_ft': eps1, 'eps2_ft': eps2,
            'half_width_ft': half_width}


def velocity(t: float, vx: float, vy: float, omega: float) -> dict[str, float]:
    return {'t_s': t, 'vx_ftps': vx, 'vy_ftps': vy, 'speed_ftps': math.hypot(vx, vy),
            'omega_radps': omega}


def _number(value: float) -> float | None:
    """JSON has no NaN: an unknown time is null."""
    return value if math.isfinite(value) else None


def queue(t: float, packages: Iterable[tuple[int, int, float, float, float]]
          ) -> dict[str, Any]:
    """The queue from (id, house, delivery_time, deadline, arrival_time) per package."""
    rows = [{'id': i, 'house': h, 'delivery_time_s': d, 'deadline_s': dl,
             'arrival_s': _number(a)} for i, h, d, dl, a in packages]
    return {'t_s': t, 'count': len(rows), 'ids': [r['id'] for r in rows], 'packages': rows}


def algorithm(t: float, name: str) -> dict[str, Any]:
    return {'t_s': t, 'algorithm': name}


def apds_state(t: float, agv_state: str, ds_phase: str, carried: int,
               delivered: int) -> dict[str, Any]:
    return {'t_s': t, 'agv_state': agv_state, 'ds_phase': ds_phase, 'carried': carried,
            'delivered': delivered}


def event_line(kind: int, package_id: int, topic: str, reason: str, detail: str,
               t: float) -> tuple[bool, str]:
    """A simulator event as a log line: (is a warning, text)."""
    name = EVENT_NAMES.get(kind, f'kind {kind}')
    text = f'{t:.1f} s {name}'
    if package_id:
        text += f' package {package_id}'
    if topic:
        text += f' on {topic}'
    for part in (reason, detail):
        if part:
            text += f': {part}'
    return kind in WARNING_KINDS, text
