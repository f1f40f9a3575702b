"""One run per bag: the bag opened (``bag``), found to be a bag of this system (its
custom_data, the types of our topics), its record (/ecs/results) read and checked against its
streams (``check``). ``load_runs`` takes one bag per algorithm, of one scenario, as the demo
runs them.
"""

from __future__ import annotations

import json
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path, PurePosixPath
from typing import Any

from apds_ros2 import constants as c
from apds_ros2.replay import check
from apds_ros2.replay.bag import Bag, BagError, Message, open_bag
from apds_ros2.replay.topics import POSES, REQUIRED, TYPES

FORMAT = '1'                          # custom_data apds.format this reader reads
RUN_KEYS = ('mode', 'scenario', 'algorithm', 'controller', 'direction_rule', 'turn_clock',
            'real_time_factor')


@dataclass
class RecordedRun:
    """A run as its bag holds it, its record checked against its streams."""

    bag: Path
    algorithm: str                  # the run's algorithm (apds.run's, else the record's)
    record: dict[str, Any]          # the simulator's record, parsed
    record_text: str                # ... as it sent it: the very text of its results file
    run: dict[str, Any]             # custom_data apds.run: the options the run was made with
    graph: dict[str, Any] | None    # custom_data apds.graph: the captured graph, if any


def shipped_scenario(text: str) -> str | None:
    """The shipped scenario apds.run's ``scenario`` names ('' is Table 1; a name; a path to
    one, as ``--scenario`` resolves names, in whatever checkout ran it), or None for a file of
    its own, which the report does not read (nothing outside the repository is)."""
    from apds_ros2.ecs.config import DEFAULT_SCENARIO, SCENARIO_DIR, shipped_scenarios
    if not text:
        return DEFAULT_SCENARIO.stem
    path = PurePosixPath(text)
    name = path.name.removesuffix('.yaml')
    if name not in shipped_scenarios():
        return None
    if len(path.parts) == 1 or path.parent.parts[-3:] == SCENARIO_DIR.parts[-3:]:
        return name
    return None


def _json(bag: Bag, key: str, text: str, kind: type = dict) -> Any:
    try:
        value = json.loads(text)
    except ValueError as exc:
        raise bag.fail(f'custom_data {key} is not JSON ({exc})') from exc
    if not isinstance(value, kind):
        raise bag.fail(f'custom_data {key} is not a JSON {"object" if kind is dict else kind}')
    return value


def _ours(bag: Bag) -> tuple[dict[str, Any], dict[str, Any] | None]:
    """apds.run and apds.graph, once the bag is found to be one of this system's."""
    custom = bag.custom
    if 'apds.format' not in custom:
        raise bag.fail('not a bag of this system: its metadata.yaml has no custom_data '
                       'apds.format (recorded by another robot or another recorder)')
    if custom['apds.format'] != FORMAT:
        raise bag.fail(f'custom_data apds.format is {custom["apds.format"]!r}; this reader '
                       f'reads format {FORMAT!r}')
    for topic, wanted in TYPES.items():
        have = bag.types.get(topic)
        if have is not None and have != wanted:
            raise bag.fail(f'not a bag of this system: {topic} is {have}, here it is {wanted}')
    for topic, why in REQUIRED.items():
        if topic not in bag.types:
            raise bag.fail(f'{topic} was not recorded ({why})')
        if topic == c.RESULTS and bag.counts[topic] == 0:
            raise bag.fail(f'{topic} holds no message: the run did not end while recording '
                           "(the simulator's record is sent at its end)")
    recorder = _json(bag, 'apds.recorder', custom.get('apds.recorder', '{}'))
    if recorder.get('stopped'):
        raise bag.fail(f'the recording stopped early ({recorder["stopped"]}): the bag holds '
                       'the run only up to there')
    if recorder.get('dropped'):
        raise bag.fail(f'the recorder dropped {recorder["dropped"]} messages: the bag does not '
                       'hold the whole run')
    run = _json(bag, 'apds.run', custom.get('apds.run', ''))
    absent = [k for k in RUN_KEYS if k not in run]
    if absent:
        raise bag.fail(f'custom_data apds.run lacks {", ".join(absent)}')
    text = custom.get('apds.graph', '')
    return run, (_json(bag, 'apds.graph', text) if text else None)


def _record(bag: Bag, results: list[Message]) -> tuple[dict[str, Any], str]:
    """The last record sent (a run stopped early sends one with reason 'stopped')."""
    text = results[-1].msg.results_json
    try:
        record = json.loads(text)
    except ValueError as exc:
        raise bag.fail(f'the record on {c.RESULTS} is not JSON ({exc})') from exc
    need = ('packages', 'trace', 'trace_columns', 'time', 'mode', 'scenario', 'algorithm')
    if not isinstance(record, dict) or any(k not in record for k in need):
        raise bag.fail(f'the record on {c.RESULTS} is not a simulator\'s results (it needs '
                       f'{", ".join(need)})')
    return record, text


def _checked(bag: Bag, record: Mapping[str, Any], streams: Mapping[str, list[Message]]) -> None:
    lockstep = record['mode'] == c.LOCKSTEP
    poses = {t: [(m.stamp, m.msg.data) for m in streams[t]] for t in POSES if t in bag.types}
    first = min((s[0][0] for s in poses.values() if s), default=0)
    events = [(m.msg.kind, m.msg.package_id, m.msg.time) for m in streams[c.EVENTS]]
    queues = [m.msg for m in streams[c.REQUEST] if m.msg.time <= record['time'] + 1e-9]
    try:
        check.check_poses(record, poses, lockstep)
        check.check_events(record, events, None if lockstep else first / 1e9)
        if not queues:
            raise check.DisagreementError(f'{c.REQUEST} has no queue sent by the record\'s time')
        last = queues[-1]
        check.check_queue(record, last.time, [
            {'id': p.id, 'house': p.house_number, 'delivery_time': p.delivery_time,
             'deadline': p.deadline, 'arrival': p.arrival_time} for p in last.packages])
    except check.DisagreementError as exc:
        raise bag.fail(f'the record on {c.RESULTS} disagrees with what the bag recorded: '
                       f'{exc}') from exc


def load_run(path: str | Path) -> RecordedRun:
    """The run in the bag folder ``path``; a BagError naming what is wrong otherwise."""
    bag = open_bag(path)
    run, graph = _ours(bag)
    streams = bag.read([c.RESULTS, c.EVENTS, c.REQUEST, *(t for t in POSES if t in bag.types)])
    record, text = _record(bag, streams[c.RESULTS])
    _checked(bag, record, streams)
    algorithm = run.get('algorithm') or record['algorithm']
    if algorithm not in c.ALGORITHMS:
        raise bag.fail(f'the run\'s algorithm is {algorithm!r}, not one of '
                       f'{", ".join(c.ALGORITHMS)}')
    return RecordedRun(bag.path, algorithm, record, text, run, graph)


def _workload(run: RecordedRun) -> tuple[str, str]:
    scenario = str(run.run['scenario'])
    return run.record['scenario'], shipped_scenario(scenario) or scenario


def load_runs(paths: Iterable[str | Path]) -> dict[str, RecordedRun]:
    """One run per bag, by algorithm in the order given: two of one algorithm, or runs of
    different scenarios, are refused (a report compares one workload's algorithms)."""
    runs: dict[str, RecordedRun] = {}
    for path in paths:
        run = load_run(path)
        if run.algorithm in runs:
            raise BagError(f'{run.bag}: a second bag of {run.algorithm} (the first: '
                           f'{runs[run.algorithm].bag}); give one bag per algorithm')
        first = next(iter(runs.values()), None)
        if first is not None and _workload(run) != _workload(first):
            raise BagError(f'{run.bag}: a run of the scenario {run.record["scenario"]!r}, '
                           f'{first.bag} one of {first.record["scenario"]!r}: a report '
                           'compares the algorithms on one scenario')
        runs[run.algorithm] = run
    if not runs:
        raise BagError('no bag given')
    return runs
