"""The AGV's command rule (apds_ros2.agv.commands) without ROS: a latched command from before
this AGV took part is history, never executed; repeats are dropped; in real time a command
before the first reaction is held and judged at it."""

from __future__ import annotations

import pytest

from apds_interfaces.msg import AgvCommand
from apds_ros2.agv import commands as k
from apds_ros2.agv.commands import Command, Intake, Verdict

pytestmark = pytest.mark.unit


def cmd(seq: int, time: float = 0.0, action: int = AgvCommand.ACTION_START) -> Command:
    return Command(seq=seq, action=action, time=time)


def test_lockstep_a_command_before_joining_is_history_after_it_executes():
    s, v = k.judge(Intake(), cmd(4), joined=False)
    assert v is Verdict.HISTORY and s.last_seq == 4
    s, v = k.judge(s, cmd(5), joined=True)
    assert v is Verdict.EXECUTE


def test_a_repeated_seq_is_dropped():
    s, _ = k.judge(Intake(), cmd(4), joined=True)
    again, v = k.judge(s, cmd(4), joined=True)
    assert v is Verdict.REPEAT and again == s


def test_real_time_a_command_before_the_first_reaction_is_judged_at_it():
    s, v = k.judge(Intake(), cmd(3, time=9.0), joined=None)
    assert v is Verdict.HELD and s.early == cmd(3, time=9.0)
    s, early = k.first_reaction(s, t=10.0)
    assert early == cmd(3, time=9.0) and s.since == 10.0 and s.early is None
    s, v = k.judge(s, early, joined=None)
    assert v is Verdict.HISTORY, 'stamped before the first reaction: the old AGV had it'
    s, v = k.judge(s, cmd(4, time=10.0), joined=None)
    assert v is Verdict.EXECUTE


def test_real_time_a_held_command_stamped_at_the_first_reaction_executes():
    s, _ = k.judge(Intake(), cmd(3, time=10.0), joined=None)
    s, early = k.first_reaction(s, t=10.0)
    assert k.judge(s, early, joined=None)[1] is Verdict.EXECUTE


def test_only_the_first_reaction_fixes_since_and_activation_resets_it():
    s, early = k.first_reaction(Intake(last_seq=2), t=5.0)
    assert early is None and s == Intake(last_seq=2, since=5.0)
    s, early = k.first_reaction(s, t=6.0)
    assert early is None and s.since == 5.0
    s = k.activated(s)
    assert s.since is None and s.last_seq == 2
    assert k.judge(s, cmd(3, time=7.0), joined=None)[1] is Verdict.HELD
