"""The record-against-streams checks on their own (apds_ros2/replay/check.py): what each lets
through (a real-time recorder that joined late or lost a sample, a simulator that stepped on
after its record, the edges of the queue's sending) and what it refuses."""

from __future__ import annotations

import re

import pytest

from apds_ros2 import constants as c
from apds_ros2.replay.check import DisagreementError, check_events, check_poses, check_queue

pytestmark = pytest.mark.unit

TRACE = [[k / 10, 1.0 + k, 2.0, 0.0, 0.1 * k] for k in range(10)]   # t x y theta e
PACKAGES = [
    {'id': 1, 'house': 1, 'delivery_time': 2.0, 'deadline': 50.0, 'arrival': 0.0,
     'picked_up': 0.2, 'dropped_off': 0.6},
    {'id': 2, 'house': 3, 'delivery_time': 1.0, 'deadline': 90.0, 'arrival': 0.4,
     'picked_up': None, 'dropped_off': None},
]
RECORD = {'trace_columns': ['t', 'x', 'y', 'theta', 'e'], 'trace': TRACE, 'time': 0.9,
          'packages': PACKAGES}


def fails(text: str) -> pytest.RaisesExc:
    return pytest.raises(DisagreementError, match=re.escape(text))


def xs(rows: range, stamp_of=lambda k: round(k / 10 * 1e9)) -> list[tuple[int, float]]:
    return [(stamp_of(k), TRACE[k][1]) for k in rows]


def test_lockstep_every_row_in_order_and_samples_after_the_record_let_be():
    check_poses(RECORD, {c.X_POSITION: [*xs(range(10)), (10**9, 99.0)]}, lockstep=True)
    with fails("has 9 samples, the record's trace 10 steps"):
        check_poses(RECORD, {c.X_POSITION: xs(range(1, 10))}, lockstep=True)
    spoiled = xs(range(10))
    spoiled[4] = (spoiled[4][0], 5.5)
    with fails("/AGVxPosition sample 4 is 5.5, the record's trace row 4 (t = 0.4 s) says 5.0"):
        check_poses(RECORD, {c.X_POSITION: spoiled}, lockstep=True)


def test_real_time_a_late_start_and_a_lost_sample_pass_a_stray_value_does_not():
    late = [k for k in range(3, 10) if k != 6]
    check_poses(RECORD, {c.X_POSITION: xs(late)}, lockstep=False)
    # after the record's time (0.9 s) the simulator stepped on: not compared
    check_poses(RECORD, {c.X_POSITION: [*xs(late), (round(0.9e9), 42.0)]}, lockstep=False)
    with fails('sample 2 (3.5, recorded at 0.5 s) is in no later row'):
        check_poses(RECORD, {c.X_POSITION: [*xs(range(3, 5)), (round(0.5e9), 3.5)]},
                    lockstep=False)
    with fails('is in no later row'):   # out of order
        check_poses(RECORD, {c.X_POSITION: xs(range(5, 3, -1))}, lockstep=False)


def test_events_each_at_the_records_time_and_none_missing_since_the_recording_began():
    events = [(1, 1, 0.2), (2, 1, 0.6), (0, 2, 0.4)]
    check_events(RECORD, events, since=None)
    check_events(RECORD, [(2, 1, 0.6)], since=0.3)       # the pick-up was before it began
    with fails('the record has package 1 picked up at 0.2 s'):
        check_events(RECORD, [(2, 1, 0.6)], since=None)
    with fails('package 1 delivered at 0.7 s on /ecs/events, '
               'the record says 0.6 s'):
        check_events(RECORD, [(1, 1, 0.2), (2, 1, 0.7)], since=None)
    with fails('package 2 picked up at 0.8 s on /ecs/events, '
               'the record says None'):
        check_events(RECORD, [*events, (1, 2, 0.8)], since=None)


def queued(*ids: int) -> list[dict]:
    return [{k: p[k] for k in ('id', 'house', 'delivery_time', 'deadline', 'arrival')}
            for p in PACKAGES if p['id'] in ids]


def test_the_last_queue_holds_what_the_record_says_was_waiting():
    check_queue(RECORD, 0.8, queued(2))
    check_queue(RECORD, 0.4, queued(1))            # 2 arrived at 0.4 itself: either side
    check_queue(RECORD, 0.6, queued(2))            # 1 dropped off at 0.6 itself: either side
    check_queue(RECORD, 0.6, queued(1, 2))
    with fails('lacks package 2, which the record says '
               'arrived at 0.4 s and was never dropped off'):
        check_queue(RECORD, 0.8, [])
    with fails('holds package 1, which the record says '
               'arrived at 0 s and was dropped off at 0.6 s'):
        check_queue(RECORD, 0.8, queued(1, 2))
    other = queued(2)
    other[0]['deadline'] = 95.0
    with fails('package 2 with deadline 95.0, the record 90.0'):
        check_queue(RECORD, 0.8, other)
