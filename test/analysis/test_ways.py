"""Table 1 under each controller and way-round rule (apds_ros2/analysis/ways.py): the instant
turn-around check docs/scheduling.md and docs/report.md state, and the table's cells."""

from __future__ import annotations

import pytest

from apds_ros2 import constants as c
from apds_ros2.analysis import ways


@pytest.mark.system
def test_with_instant_turn_arounds_the_tracker_s_fcfs_is_the_shorter():
    """The tracker's EDF advantage is its two fewer turn-arounds and nothing else."""
    slow = {a: ways.run('tracker', 'shorter_way', a) for a in c.ALGORITHMS}
    fast = {a: ways.run('tracker', 'shorter_way', a, instant=True) for a in c.ALGORITHMS}
    assert [round(slow[a]['makespan'], 1) for a in c.ALGORITHMS] == [310.7, 300.3]
    assert [slow[a]['turn_arounds'] for a in c.ALGORITHMS] == [12, 10]
    assert [round(fast[a]['makespan'], 1) for a in c.ALGORITHMS] == [215.9, 221.3]
    # Instant turn-arounds make the two rules one: the same turns, the same runs.
    same = ways.run('tracker', 'expected_time', c.EDF, instant=True)
    assert {**same, 'rule': 'shorter_way'} == fast[c.EDF]


@pytest.mark.unit
def test_the_table_has_a_row_per_controller_rule_and_speed_with_its_command():
    rows = [{'controller': 'spec', 'rule': rule, 'algorithm': alg, 'instant': instant,
             'end': 'all delivered', 'max_lateness': -1.0, 'makespan': 100.0 + k,
             'turn_arounds': k}
            for k, (instant, rule, alg) in enumerate(
                (i, r, a) for i in (False, True) for r in ('expected_time', 'shorter_way')
                for a in c.ALGORITHMS)]
    lines = ways.markdown(rows).splitlines()
    assert len(lines) == 2 + 4
    assert lines[2] == ('| spec | expected_time | 8 s | -1.0 | 100.0 | 0 | -1.0 | 101.0 | 1 | '
                        '`./apds demo --controller spec --direction-rule expected_time` |')
    assert lines[-1].startswith('| spec | shorter_way | 1 tick | -1.0 | 106.0 | 6 | -1.0 | '
                                '107.0 | 7 | `python -m apds_ros2.analysis.ways` |')
