"""The simulator node's parameters: names, defaults, descriptions, and their validation.

Pure (no ROS): the node declares ``PARAMETERS`` and passes the values to ``checked_config``
(``validate`` plus the bounds past which a value is a mistake); the same table is what
``config/ecs_sim.yaml`` spells out.
"""

from __future__ import annotations

import math
import os
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from apds_ros2 import constants as c
from apds_ros2.ecs.fleet_judge import DEFAULT_SAFETY_DISTANCE_FT, DEFAULT_STALL_AFTER_S
from apds_ros2.ecs.world import DEFAULT_OFF_TRACK_LIMIT_FT, DEFAULT_SUBSTEPS, MAX_TIME_S

SCENARIO_DIR = Path(__file__).resolve().parent.parent / 'data' / 'scenarios'
DEFAULT_SCENARIO = SCENARIO_DIR / 'table1.yaml'
DEFAULT_PARTICIPANTS = (c.AGV_NODE, c.SS_FCFS_NODE, c.SS_EDF_NODE, c.DS_NODE, c.MANAGER_NODE)

# Bounds past which a parameter is a mistake (docs/reliability.md): a run with them would not
# end, would not fit in memory, or would drive the world's numbers to infinity.
_BOUNDS = {'step': (1e-3, 60.0), 'real_time_factor': (1e-3, 1e3), 'physics_substeps': (1, 1000),
           'request_period': (1e-3, MAX_TIME_S), 'off_track_limit': (1e-3, 1e6),
           'lost_limit': (0.0, 1e6),
           'lockstep_ack_timeout': (1e-3, 3600.0), 'vehicles': (0, 32),
           'safety_distance': (1e-3, 1e3), 'stall_after': (1e-3, MAX_TIME_S)}
MAX_TEXT_CHARS = 1024          # a string parameter (a path, a name)
_NODE_NAME = re.compile(r'/?([A-Za-z_][A-Za-z0-9_]*/)*[A-Za-z_][A-Za-z0-9_]*')

# (name, default, description); the default's type is the parameter's type.
PARAMETERS: tuple[tuple[str, Any, str], ...] = (
    ('track_file', '', "Track YAML (docs/track.md); '' = the course track."),
    ('scenario_file', '', "Scenario: a shipped one's name (table1, one_per_house, ...) or a YAML "
                      "file (docs/simulator.md); '' = Table 1 (table1.yaml)."),
    ('algorithm', '', "Initial algorithm, FCFS or EDF; '' = the scenario's."),
    ('mode', c.LOCKSTEP, "'lockstep': step when every participant has answered (deterministic); "
                       "'realtime': step on a wall timer."),
    ('real_time_factor', c.COURSE_REAL_TIME_FACTOR,
     'realtime mode: simulation seconds per wall second (the course runs at 2.0).'),
    ('step', c.CONTROL_PERIOD_S, 'Simulation seconds per control step (one /time message).'),
    ('physics_substeps', DEFAULT_SUBSTEPS, 'Integration substeps per control step.'),
    ('request_period', 1.0, 'Simulation seconds between periodic /request publications.'),
    ('off_track_limit', DEFAULT_OFF_TRACK_LIMIT_FT,
     'ft: |e| beyond this is an off-track event (default 2*epsilon_2).'),
    ('lost_limit', 0.0,
     'ft: |e| beyond this and the AGV is lost, the run ends; 0 = out of reach of every place '
     '(the arrival radius + the farthest labelled point from the centreline).'),
    ('lockstep_participants', list(DEFAULT_PARTICIPANTS),
     'lockstep mode: the nodes that must join before step 0.'),
    ('lockstep_ack_timeout', 10.0,
     'lockstep mode: wall seconds a member may take to ack a step before it is dropped.'),
    ('results_file', '', "Where to write the results JSON at the end; '' = nowhere."),
    ('stop_at_end', True, 'Stop stepping when the scenario ends.'),
    ('seed', 0, 'Seed of the Add to Q random generator.'),
    ('vehicles', 0, "A fleet's vehicles (docs/fleet.md); 0 = the scenario's (1 unless it says)."),
    ('safety_distance', DEFAULT_SAFETY_DISTANCE_FT,
     "ft: a fleet's vehicles closer than this are a safety violation (an event each time)."),
    ('stall_after', DEFAULT_STALL_AFTER_S,
     "s: a fleet with packages waiting and no progress this long is stalled; the run ends."),
)


class ConfigError(ValueError):
    """A parameter value the simulator cannot run with; the message names the parameter."""


@dataclass(frozen=True)
class SimConfig:
    track_file: str
    scenario_file: str
    algorithm: str
    mode: str
    real_time_factor: float
    step: float
    physics_substeps: int
    request_period: float
    off_track_limit: float
    lost_limit: float
    lockstep_participants: tuple[str, ...]
    lockstep_ack_timeout: float
    results_file: str
    stop_at_end: bool
    seed: int
    vehicles: int = 0
    safety_distance: float = DEFAULT_SAFETY_DISTANCE_FT
    stall_after: float = DEFAULT_STALL_AFTER_S


def shipped_scenarios() -> list[str]:
    """The names of the shipped scenarios (apds_ros2/data/scenarios/*.yaml)."""
    return sorted(p.stem for p in SCENARIO_DIR.glob('*.yaml'))


def scenario_path(name: str) -> Path:
    """The one scenario lookup of every command and of the ``scenario_file`` parameter: ''
    is Table 1, a file that exists is itself, else a shipped scenario's name; ValueError (the
    problem, listing the shipped names) for anything else."""
    if not name:
        return DEFAULT_SCENARIO
    shipped = SCENARIO_DIR / f'{name.removesuffix(".yaml")}.yaml'
    for path in (Path(name), *(() if '/' in name else (shipped,))):
        try:
            if path.is_file():
                return path
        except OSError:           # a name too long for the file system is no file
            pass
    raise ValueError(f'no such file or shipped scenario: {name!r} (shipped: '
                     f'{", ".join(shipped_scenarios())})')


def _fail(name: str, problem: str) -> None:
    raise ConfigError(f"parameter '{name}': {problem}")


def validate(values: dict[str, Any]) -> SimConfig:
    """Check every parameter; the first problem raises ConfigError."""
    v = dict(values)
    if v['track_file'] and not Path(v['track_file']).is_file():
        _fail('track_file', f"no such file: {v['track_file']}")
    if v['scenario_file']:
        try:
            v['scenario_file'] = str(scenario_path(v['scenario_file']))
        except ValueError as exc:
            _fail('scenario_file', str(exc))
    if v['algorithm'] not in ('', *c.ALGORITHMS):
        _fail('algorithm', f"must be '', {' or '.join(c.ALGORITHMS)}, got {v['algorithm']!r}")
    if v['mode'] not in c.MODES:
        _fail('mode', f"must be {' or '.join(c.MODES)}, got {v['mode']!r}")
    for name in ('real_time_factor', 'step', 'request_period', 'off_track_limit',
                 'lockstep_ack_timeout'):
        x = v[name]
        if not (isinstance(x, (int, float)) and math.isfinite(x) and x > 0):
            _fail(name, f'must be a finite number > 0, got {x!r}')
    x = v['lost_limit']
    if not (isinstance(x, (int, float)) and math.isfinite(x) and x >= 0):
        _fail('lost_limit', f'must be a finite number >= 0 (0: derived), got {x!r}')
    if not (isinstance(v['physics_substeps'], int) and v['physics_substeps'] >= 1):
        _fail('physics_substeps', f"must be an integer >= 1, got {v['physics_substeps']!r}")
    participants = tuple(v['lockstep_participants'])
    if any(not p or not isinstance(p, str) for p in participants):
        _fail('lockstep_participants', f'names must be non-empty strings, got {participants!r}')
    if len(set(participants)) != len(participants):
        _fail('lockstep_participants', f'names repeat: {participants!r}')
    if v['results_file'] and Path(v['results_file']).is_dir():
        _fail('results_file', f"is a directory: {v['results_file']}")
    v['lockstep_participants'] = participants
    return SimConfig(**{k: v[k] for k in SimConfig.__dataclass_fields__})


def checked_config(values: dict[str, Any]) -> SimConfig:
    """``config.validate`` plus bounds; the first problem raises ConfigError naming it."""
    values = dict(values)
    if values.get('lockstep_participants') is None:   # an empty YAML list has no ROS type
        values['lockstep_participants'] = []
    for name, value in values.items():   # what the file checks below would trip over
        for text in (value if isinstance(value, (list, tuple)) else [value]):
            if isinstance(text, str) and '\x00' in text:
                raise ConfigError(f"parameter '{name}': contains a NUL character")
            if isinstance(text, str) and len(text) > MAX_TEXT_CHARS:
                raise ConfigError(f"parameter '{name}': {len(text)} characters, more than "
                                  f'{MAX_TEXT_CHARS}')
    cfg = validate(values)
    for name, (low, high) in _BOUNDS.items():
        x = getattr(cfg, name)
        if not low <= x <= high:
            raise ConfigError(f"parameter '{name}': must be between {low:g} and {high:g}, "
                              f'got {x!r}')
    for name in cfg.lockstep_participants:
        if not _NODE_NAME.fullmatch(name):
            raise ConfigError(f"parameter 'lockstep_participants': {name!r} is not a ROS node "
                              'name (letters, digits and _, not starting with a digit)')
    if cfg.results_file:
        parent = Path(cfg.results_file).resolve().parent
        while not parent.exists():
            parent = parent.parent
        if not parent.is_dir() or not os.access(parent, os.W_OK | os.X_OK):
            raise ConfigError(f"parameter 'results_file': cannot write under {parent}")
    return cfg
