"""Scenarios: the workload of one simulator run, read from YAML (format in docs/simulator.md).

    name: table1                   # optional, default: the file's stem
    description: free text         # optional
    algorithm: FCFS                # initial algorithm, FCFS or EDF (default FCFS)
    end:
      all_delivered: true          # end once every scenario request is delivered (default true)
      max_time: 2000               # ...or at this simulation time, whichever comes first
    start: {x: 52.5, y: 267.5, theta: 1.5708}   # optional start pose (default: the pickup)
    vehicles: 3                    # a fleet (docs/fleet.md; default 1, the course)
    starts: [{x: .., y: .., theta: ..}, ...]    # optional, one per vehicle (default: vehicle 1
                                   # at `start`, each next one 60 ft behind along the road)
    requests:                      # timed requests, any order
      - {at: 2, delivery_time: 3, house: 3, deadline: 140}
      - {at: 5, delivery_time: 1, house: 1, deadline: 90, location: {x: 575, y: 265}}
    switches:                      # timed algorithm switches
      - {at: 100, algorithm: EDF}
    random:                        # optional seeded random requests (the Add to Q generator)
      {count: 5, seed: 1, start: 0, period: 10}   # at start, start+period, ...

Every time is in simulation seconds; ``deadline`` is absolute. Errors name the file and field.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import yaml

from apds_ros2 import constants as c
from apds_ros2.algorithm import SPELLINGS, parse_algorithm
from apds_ros2.ecs.config import (  # noqa: F401 - the lookup's names, re-exported
    DEFAULT_SCENARIO,
    SCENARIO_DIR,
    ConfigError,
    SimConfig,
    scenario_path,
)
from apds_ros2.ecs.fleet_judge import DEFAULT_SAFETY_DISTANCE_FT
from apds_ros2.ecs.random_requests import RandomRequests
from apds_ros2.ecs.world import FROM_SCENARIO, LOST, MAX_VEHICLES, STALLED, World
from apds_ros2.fleet.traffic import TrafficParams, start_poses, start_problem
from apds_ros2.track.geometry import DEFAULT_TRACK, Track, default_track, load_track

DUE_TOLERANCE_S = 1e-9

# Bounds past which a scenario file is a mistake (docs/reliability.md): checked by
# ``load_inputs`` before and after the parser.
MAX_SCENARIO_BYTES = 16 * 2**20
MAX_REASON_CHARS = 500         # a start-up error line
MAX_SCENARIO_DEPTH = 32        # brackets inside brackets (a scenario needs 3)
MAX_SCENARIO_REQUESTS = 100_000
MAX_SCENARIO_TIME_S = 1e6      # max_time and every 'at'; deadlines may reach world.MAX_TIME_S


class ScenarioError(ValueError):
    """A scenario file that cannot be run: the message names the file and the field."""


@dataclass(frozen=True)
class Request:
    at: float
    house: int
    delivery_time: float
    deadline: float
    location: tuple[float, float] | None = None


@dataclass(frozen=True)
class Switch:
    at: float
    algorithm: str


@dataclass(frozen=True)
class RandomBatch:
    count: int
    seed: int
    start: float
    period: float


@dataclass(frozen=True)
class Scenario:
    name: str
    algorithm: str
    all_delivered: bool
    max_time: float
    requests: tuple[Request, ...] = ()
    switches: tuple[Switch, ...] = ()
    random: RandomBatch | None = None
    start: tuple[float, float, float] | None = None
    description: str = ''
    source: str = '<scenario>'
    vehicles: int = 1
    starts: tuple[tuple[float, float, float], ...] = ()

    @property
    def total_requests(self) -> int:
        return len(self.requests) + (self.random.count if self.random else 0)


def _finite(v: float) -> bool:
    """A finite number, and one a float can hold (YAML reads 1 followed by 400 zeros as an
    int that ``math.isfinite`` cannot take)."""
    try:
        return math.isfinite(v)
    except OverflowError:
        return False


def _shown(v: Any) -> str:
    """A value for an error line, at most 40 characters (an int too long to print, by size)."""
    if isinstance(v, int) and abs(v) >= 10 ** 30:
        return f'an integer of {v.bit_length()} bits'
    text = repr(v)
    return text if len(text) <= 40 else text[:37] + '...'


class _Fields:
    """Reads one mapping of a scenario, naming the file and field in every error."""

    def __init__(self, source: str, where: str, data: Any, allowed: set[str]) -> None:
        self.source, self.where = source, where
        if not isinstance(data, dict):
            self.fail('', f'must be a mapping, got {type(data).__name__}')
        unknown = sorted(set(map(str, data)) - allowed)
        if unknown:
            self.fail('', f'unknown field(s) {", ".join(unknown)} (allowed: '
                          f'{", ".join(sorted(allowed))})')
        self.data = data

    def fail(self, key: str, problem: str) -> None:
        field = '.'.join(p for p in (self.where, key) if p) or '(top level)'
        raise ScenarioError(f'{self.source}: {field}: {problem}')

    def has(self, key: str) -> bool:
        return key in self.data

    def number(self, key: str, default: float | None = None, *, minimum: float | None = None,
               positive: bool = False) -> float:
        if key not in self.data:
            if default is None:
                self.fail(key, 'is required')
            return default
        v = self.data[key]
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not _finite(v):
            self.fail(key, f'must be a finite number, got {_shown(v)}')
        if minimum is not None and v < minimum:
            self.fail(key, f'must be >= {minimum:g}, got {v!r}')
        if positive and v <= 0:
            self.fail(key, f'must be > 0, got {v!r}')
        return float(v)

    def integer(self, key: str, default: int | None = None, *, minimum: int | None = None) -> int:
        if key not in self.data:
            if default is None:
                self.fail(key, 'is required')
            return default
        v = self.data[key]
        if isinstance(v, bool) or not isinstance(v, int):
            self.fail(key, f'must be an integer, got {v!r}')
        if minimum is not None and v < minimum:
            self.fail(key, f'must be >= {minimum}, got {v!r}')
        return v

    def algorithm(self, key: str, default: str | None = None) -> str:
        v = self.data.get(key, default)
        value, problem = parse_algorithm(v)
        if problem is not None:
            self.fail(key, f'must be {SPELLINGS} (any case), got {v!r}')
        return value

    def boolean(self, key: str, default: bool) -> bool:
        v = self.data.get(key, default)
        if not isinstance(v, bool):
            self.fail(key, f'must be true or false, got {v!r}')
        return v

    def text(self, key: str, default: str) -> str:
        v = self.data.get(key, default)
        if not isinstance(v, str):
            self.fail(key, f'must be a string, got {v!r}')
        return v

    def items(self, key: str) -> list[Any]:
        v = self.data.get(key, [])
        if v is None:
            return []
        if not isinstance(v, list):
            self.fail(key, f'must be a list, got {type(v).__name__}')
        return v


def _request(source: str, i: int, data: Any) -> Request:
    f = _Fields(source, f'requests[{i}]', data,
                {'at', 'delivery_time', 'house', 'deadline', 'location'})
    location = None
    if f.has('location'):
        loc = _Fields(source, f'requests[{i}].location', data['location'], {'x', 'y'})
        location = (loc.number('x'), loc.number('y'))
    return Request(at=f.number('at', minimum=0.0), house=f.integer('house', minimum=1),
                   delivery_time=f.number('delivery_time', minimum=0.0),
                   deadline=f.number('deadline'), location=location)


def parse_scenario(data: Any, source: str = '<scenario>', name: str = 'scenario') -> Scenario:
    """A Scenario from already-parsed YAML; ``source`` names it in errors."""
    top = _Fields(source, '', data if data is not None else {},
                  {'name', 'description', 'algorithm', 'end', 'start', 'requests', 'switches',
                   'random', 'vehicles', 'starts'})
    end = _Fields(source, 'end', top.data.get('end', {}), {'all_delivered', 'max_time'})
    start = None
    if top.has('start'):
        s = _Fields(source, 'start', top.data['start'], {'x', 'y', 'theta'})
        start = (s.number('x'), s.number('y'), s.number('theta'))
    vehicles = top.integer('vehicles', 1, minimum=1)
    if vehicles > MAX_VEHICLES:
        top.fail('vehicles', f'must be at most {MAX_VEHICLES}, got {vehicles}')
    starts = []
    for i, item in enumerate(top.items('starts')):
        s = _Fields(source, f'starts[{i}]', item, {'x', 'y', 'theta'})
        starts.append((s.number('x'), s.number('y'), s.number('theta')))
    if starts and len(starts) != vehicles:
        top.fail('starts', f'must give one pose per vehicle: {len(starts)} for {vehicles}')
    if starts and start is not None:
        top.fail('start', 'give `start` or `starts`, not both')
    switches = []
    for i, item in enumerate(top.items('switches')):
        sw = _Fields(source, f'switches[{i}]', item, {'at', 'algorithm'})
        switches.append(Switch(at=sw.number('at', minimum=0.0),
                               algorithm=sw.algorithm('algorithm')))
    batch = None
    if top.has('random'):
        r = _Fields(source, 'random', top.data['random'], {'count', 'seed', 'start', 'period'})
        batch = RandomBatch(count=r.integer('count', minimum=0), seed=r.integer('seed', 0),
                            start=r.number('start', 0.0, minimum=0.0),
                            period=r.number('period', 10.0, positive=True))
    return Scenario(
        name=top.text('name', name), description=top.text('description', ''),
        algorithm=top.algorithm('algorithm', c.FCFS),
        all_delivered=end.boolean('all_delivered', True),
        max_time=end.number('max_time', positive=True),
        requests=tuple(_request(source, i, item) for i, item in enumerate(top.items('requests'))),
        switches=tuple(switches), random=batch, start=start, source=source,
        vehicles=vehicles, starts=tuple(starts))


def with_vehicles(scenario: Scenario, vehicles: int) -> Scenario:
    """``scenario`` with ``vehicles`` vehicles (0: as it says); its own start poses are kept
    only for its own count."""
    if not vehicles or vehicles == scenario.vehicles:
        return scenario
    if not isinstance(vehicles, int) or not 1 <= vehicles <= MAX_VEHICLES:
        raise ScenarioError(f'vehicles must be an integer from 1 to {MAX_VEHICLES}, '
                            f'got {vehicles!r}')
    start = scenario.start if scenario.start is not None else (
        scenario.starts[0] if scenario.starts else None)
    return replace(scenario, vehicles=vehicles, starts=(), start=start)


def vehicle_poses(scenario: Scenario, track: Track, params: TrafficParams | None = None,
                  safety_distance: float = DEFAULT_SAFETY_DISTANCE_FT
                  ) -> list[tuple[float, float, float]] | None:
    """A fleet scenario's start poses (None: one vehicle, the course's ``start``), refusing
    with a ScenarioError those the traffic rule cannot start from (fleet/traffic.py)."""
    if scenario.vehicles == 1:
        return None
    params = params or TrafficParams()
    poses = list(scenario.starts) or start_poses(track, scenario.vehicles, scenario.start,
                                                 params)
    problem = start_problem(track, poses, params, safety_distance)
    if problem is not None:
        raise ScenarioError(f'{scenario.source}: vehicles: {problem}')
    return poses


def find_scenario(name: str | Path) -> Path:
    """``config.scenario_path`` (a shipped name, a file, '' = Table 1), refusing with a
    ScenarioError."""
    try:
        return scenario_path(str(name))
    except ValueError as exc:
        raise ScenarioError(str(exc)) from exc


def load_scenario(path: str | Path) -> Scenario:
    """Read and validate a scenario file."""
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise ScenarioError(f'{path}: cannot read the scenario file: {exc.strerror}') from exc
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise ScenarioError(f'{path}: not valid YAML: {exc}') from exc
    return parse_scenario(data, source=str(path), name=path.stem)


def check_against_track(scenario: Scenario, track: Track) -> None:
    """Refuse a scenario that names a house the track does not have."""
    for i, r in enumerate(scenario.requests):
        if r.house not in track.houses:
            known = ', '.join(str(h) for h in track.houses)
            raise ScenarioError(f'{scenario.source}: requests[{i}].house: track '
                                f'{track.name!r} has no house {r.house} (houses: {known})')


class ScenarioRunner:
    """Feeds a scenario's timed events to a world and says when the run ends."""

    def __init__(self, scenario: Scenario, world: World) -> None:
        self.scenario = scenario
        self.world = world
        world.expected_scenario_requests = scenario.total_requests
        due: list[tuple[float, int, Any]] = []
        for r in scenario.requests:
            due.append((r.at, len(due), r))
        for s in scenario.switches:
            due.append((s.at, len(due), s))
        if scenario.random is not None:
            gen = RandomRequests(world.track.houses, scenario.random.seed)
            for i in range(scenario.random.count):
                at = scenario.random.start + i * scenario.random.period
                due.append((at, len(due), gen.draw()))
        self._due = sorted(due, key=lambda item: (item[0], item[1]))
        self._next = 0

    @property
    def issued_all(self) -> bool:
        return self._next == len(self._due)

    def apply_due(self, now: float) -> None:
        """Apply every event due at or before ``now`` (the world's clock is ``now``)."""
        w = self.world
        while self._next < len(self._due) and self._due[self._next][0] <= now + DUE_TOLERANCE_S:
            item = self._due[self._next][2]
            self._next += 1
            if isinstance(item, Request):
                x, y = item.location if item.location else (0.0, 0.0)
                w.add_request(item.house, item.delivery_time, item.deadline, x, y,
                              topic='', source=FROM_SCENARIO)
            elif isinstance(item, Switch):
                w.set_algorithm(item.algorithm)
            else:
                house, delivery_time, slack = item
                w.add_request(house, delivery_time, w.time + slack, topic='',
                              source=FROM_SCENARIO)

    def ended(self, now: float) -> str | None:
        """Why the run ends at ``now``, or None while it goes on."""
        if self.scenario.all_delivered and self.issued_all and self.world.complete:
            return 'all delivered'
        if self.world.lost is not None:
            return LOST
        if self.world.stalled is not None:
            return STALLED
        if now >= self.scenario.max_time - DUE_TOLERANCE_S:
            return f'max_time {self.scenario.max_time:g} s reached'
        return None


# --- a run's inputs, checked (docs/reliability.md) ------------------------------------------
def _check_nesting(path: Path) -> None:
    """Refuse a file nested deeper than any scenario is: the YAML parser takes time quadratic
    in the depth (20 000 '[' took it minutes), and recurses without bound."""
    try:
        text = path.read_bytes()
    except OSError:
        return                      # load_scenario says why it cannot be read
    depth = deepest = 0
    for byte in text:
        if byte in b'[{':
            depth += 1
            deepest = max(deepest, depth)
        elif byte in b']}':
            depth = max(0, depth - 1)
    indent = max((len(line) - len(line.lstrip(b' ')) for line in text.splitlines()), default=0)
    if deepest > MAX_SCENARIO_DEPTH or indent > 4 * MAX_SCENARIO_DEPTH:
        raise ScenarioError(f'{path}: nested deeper than a scenario can be ({deepest} brackets, '
                            f'{indent} columns of indentation; the limits are '
                            f'{MAX_SCENARIO_DEPTH} and {4 * MAX_SCENARIO_DEPTH})')


def load_inputs(cfg: SimConfig) -> tuple[Track, Scenario]:
    """The track and the scenario a config names, checked against each other: every request
    must pass the add rule (so none is refused mid-run) and the start pose must be on the
    track. Every problem raises one ValueError naming the file and the field."""
    if not cfg.track_file and not DEFAULT_TRACK.is_file():
        raise ConfigError(f"parameter 'track_file': '' means the course track "
                          f'{DEFAULT_TRACK}, which does not exist yet')
    try:
        track = load_track(cfg.track_file) if cfg.track_file else default_track()
    except (OSError, LookupError, TypeError, ValueError, OverflowError, RecursionError) as exc:
        raise ConfigError(f"parameter 'track_file': {cfg.track_file}: cannot be used as a "
                          f'track: {type(exc).__name__}: {exc}') from exc
    path = find_scenario(cfg.scenario_file)
    if path.is_file() and path.stat().st_size > MAX_SCENARIO_BYTES:
        raise ScenarioError(f'{path}: {path.stat().st_size} bytes, more than the '
                            f'{MAX_SCENARIO_BYTES} a scenario may have')
    _check_nesting(path)
    try:
        scenario = load_scenario(path)
    except ScenarioError as exc:
        text = str(exc)            # the parser quotes the bad value, however long
        if len(text) <= MAX_REASON_CHARS:
            raise
        raise ScenarioError(text[:MAX_REASON_CHARS - 3] + '...') from exc
    except (ValueError, OverflowError, RecursionError, TypeError) as exc:
        raise ScenarioError(f'{path}: cannot be read as a scenario: {type(exc).__name__}: '
                            f'{str(exc)[:200]}') from exc
    src = scenario.source
    if scenario.total_requests > MAX_SCENARIO_REQUESTS:
        raise ScenarioError(f'{src}: {scenario.total_requests} requests, more than the '
                            f'{MAX_SCENARIO_REQUESTS} a scenario may have')
    if scenario.max_time > MAX_SCENARIO_TIME_S:
        raise ScenarioError(f'{src}: end.max_time: must be <= {MAX_SCENARIO_TIME_S:g} s, '
                            f'got {scenario.max_time:g}')
    check_against_track(scenario, track)
    scratch = World(track)
    for i, r in enumerate(scenario.requests):
        x, y = r.location if r.location else (0.0, 0.0)
        problem, _, _ = scratch.request_problem(r.house, r.delivery_time, r.deadline, x, y)
        if problem is None and r.at > MAX_SCENARIO_TIME_S:
            problem = f'at must be <= {MAX_SCENARIO_TIME_S:g} s, got {r.at:g}'
        if problem is not None:
            raise ScenarioError(f'{src}: requests[{i}]: {problem}')
    if scenario.random is not None:
        r = scenario.random
        last = r.start + max(0, r.count - 1) * r.period
        if last > MAX_SCENARIO_TIME_S:
            raise ScenarioError(f'{src}: random: the last request would come at {last:g} s, '
                                f'after {MAX_SCENARIO_TIME_S:g} s')
    if scenario.start is not None:
        x, y, _theta = scenario.start
        p = track.project(x, y) if max(abs(x), abs(y)) < 1e9 else None
        off = math.inf if p is None else math.hypot(x - p.x, y - p.y)
        if off > c.ARRIVAL_RADIUS_FT:
            raise ScenarioError(f'{src}: start: ({x:g}, {y:g}) is {off:.1f} ft from the track; '
                                f'the limit is {c.ARRIVAL_RADIUS_FT:g} ft')
    return track, scenario
