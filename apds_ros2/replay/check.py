"""The simulator's record of a run checked against the streams the bag recorded beside it.

The report is built from the record (/ecs/results: what the live demo's report is built from),
so the record must be the run the bag holds: the pick-ups and drop-offs on /ecs/events are the
record's package times, the pose samples are its trace, the last package queue is what its
packages say was waiting then. Pure: plain values in, a ``DisagreementError`` naming the first
difference out. Values are compared as the record holds them (``rounded``, 6 decimals).

Matching the samples to the trace (one row per step, row k the pose after step k, published
at step k): in lockstep by order, the i-th sample of a topic is row i, every row (the recorder
hears step 0, and every step's sample reaches it); samples after the last row are the simulator
stepping on after it closed its record and are not compared. In real time a recorder may start
after step 0 or lose a sample, so the samples stamped before the record's time must be found
in the trace in order (a subsequence).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from typing import Any

from apds_ros2.ecs.results import rounded
from apds_ros2.replay.topics import KIND_DELIVERED, KIND_PICKED_UP, POSES

KIND_NAMES = {KIND_PICKED_UP: 'picked up', KIND_DELIVERED: 'delivered'}
FIELD_OF_KIND = {KIND_PICKED_UP: 'picked_up', KIND_DELIVERED: 'dropped_off'}


class DisagreementError(ValueError):
    """The record and a stream of the bag differ; the text says where."""


def _s(value: Any) -> str:
    return f'{value:g} s' if isinstance(value, (int, float)) else repr(value)


def check_events(record: Mapping[str, Any], events: Iterable[tuple[int, int, float]],
                 since: float | None) -> None:
    """Every pick-up and drop-off on /ecs/events ((kind, package id, time)) is the record's
    time of that package; and every one the record has at or after ``since`` (the time the
    recording began; None: it heard the whole run) is on the topic."""
    packages = {p['id']: p for p in record['packages']}
    heard: set[tuple[int, int]] = set()
    for kind, pid, t in events:
        if kind not in FIELD_OF_KIND:
            continue
        what = f'package {pid} {KIND_NAMES[kind]} at {_s(rounded(t))} on /ecs/events'
        if pid not in packages:
            raise DisagreementError(f'{what}, a package the record does not have')
        want = packages[pid][FIELD_OF_KIND[kind]]
        if want != rounded(float(t)):
            raise DisagreementError(f'{what}, the record says {_s(want)}')
        heard.add((kind, pid))
    for pid, p in sorted(packages.items()):
        for kind, name in FIELD_OF_KIND.items():
            t = p[name]
            if t is not None and (since is None or t >= since) and (kind, pid) not in heard:
                raise DisagreementError(f'the record has package {pid} {KIND_NAMES[kind]} at '
                                   f'{_s(t)}; /ecs/events has no such event')


def check_poses(record: Mapping[str, Any], samples: Mapping[str, Sequence[tuple[int, float]]],
                lockstep: bool) -> None:
    """Each pose topic's samples ((stamp ns, value), in the order recorded) against the
    record's trace column it carries (module docstring: how they are matched)."""
    columns = record['trace_columns']
    trace = record['trace']
    end_ns = round(record['time'] * 1e9)
    for topic, values in samples.items():
        col = columns.index(POSES[topic])
        want = [row[col] for row in trace]
        got = [rounded(float(v)) for _, v in values]
        if lockstep:
            if len(got) < len(want):
                raise DisagreementError(f'{topic} has {len(got)} samples, the record\'s trace '
                                   f'{len(want)} steps: the bag lost samples of the run')
            for k, (a, b) in enumerate(zip(got, want, strict=False)):
                if a != b:
                    raise DisagreementError(f'{topic} sample {k} is {a!r}, the record\'s trace '
                                       f'row {k} (t = {_s(trace[k][0])}) says {b!r}')
            continue
        i = 0
        for n, ((stamp, _), value) in enumerate(zip(values, got, strict=True)):
            if stamp >= end_ns:
                break
            while i < len(want) and want[i] != value:
                i += 1
            if i == len(want):
                raise DisagreementError(f'{topic} sample {n} ({value!r}, recorded at '
                                   f'{_s(stamp / 1e9)}) is in no later row of the record\'s '
                                   'trace')
            i += 1


def check_queue(record: Mapping[str, Any], time: float,
                queue: Sequence[Mapping[str, Any]]) -> None:
    """The last package queue (/request) published at or before the record's time: every
    package it holds is the record's, with the same request, and it holds every package the
    record says had arrived by ``time`` and was not yet dropped off (one that arrived or was
    dropped off at ``time`` itself may be on either side of the queue's sending)."""
    t = rounded(float(time))
    packages = {p['id']: p for p in record['packages']}
    held = set()
    for q in queue:
        pid = q['id']
        p = packages.get(pid)
        if p is None:
            raise DisagreementError(f'the last /request queue (t = {_s(t)}) holds package {pid}, '
                               'which the record does not have')
        for name in ('house', 'delivery_time', 'deadline', 'arrival'):
            if rounded(q[name]) != p[name]:
                raise DisagreementError(f'the last /request queue (t = {_s(t)}) has package {pid} '
                                   f'with {name} {q[name]!r}, the record {p[name]!r}')
        if p['arrival'] > t or (p['dropped_off'] is not None and p['dropped_off'] < t):
            raise DisagreementError(f'the last /request queue (t = {_s(t)}) holds package {pid}, '
                               f'which the record says arrived at {_s(p["arrival"])} and was '
                               f'dropped off at {_s(p["dropped_off"])}')
        held.add(pid)
    for pid, p in sorted(packages.items()):
        waiting = p['arrival'] < t and (p['dropped_off'] is None or p['dropped_off'] > t)
        if waiting and pid not in held:
            raise DisagreementError(f'the last /request queue (t = {_s(t)}) lacks package {pid}, '
                               f'which the record says arrived at {_s(p["arrival"])} and was '
                               + ('never dropped off' if p['dropped_off'] is None else
                                  f'dropped off at {_s(p["dropped_off"])}'))
