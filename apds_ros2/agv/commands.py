"""Which DS commands the AGV carries out: the history rule, pure.

/apds/cmd is latched, so a restarted AGV receives the last command on subscribing, which the
old AGV may have carried out already (a TURN_AROUND done twice sends the vehicle the wrong
way). A command from before this AGV took part in the run is history, never executed: in
lockstep, one received before it joined the barrier; in real time, one stamped before its
first reaction since activation (a command that comes before that reaction is held and
judged at it). A repeat of the last seq is dropped. A restarted AGV so stands until the DS,
seeing it stand on a leg, issues the leg's command again.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from enum import StrEnum


class Verdict(StrEnum):
    EXECUTE = 'execute'
    REPEAT = 'repeat'       # the seq last received: dropped without a word
    HELD = 'held'           # real time, before the first reaction: judged at it
    HISTORY = 'history'     # from before this AGV took part: not executed


@dataclass(frozen=True)
class Command:
    """What the rule reads of an AgvCommand."""

    seq: int
    action: int             # AgvCommand.ACTION_*
    time: float             # s, sim time it was sent


@dataclass(frozen=True)
class Intake:
    """The rule's state."""

    last_seq: int | None = None
    since: float | None = None       # sim time of the first reaction since activation
    early: Command | None = None     # real time: a command before that reaction


def judge(state: Intake, cmd: Command, joined: bool | None) -> tuple[Intake, Verdict]:
    """A command as it arrives; ``joined`` is whether this AGV is a member of the lockstep
    barrier, None in real time."""
    if cmd.seq == state.last_seq:
        return state, Verdict.REPEAT
    state = replace(state, last_seq=cmd.seq)
    if joined is not None:
        history = not joined
    elif state.since is None:
        return replace(state, early=cmd), Verdict.HELD
    else:
        history = cmd.time < state.since - 1e-9
    return state, Verdict.HISTORY if history else Verdict.EXECUTE


def first_reaction(state: Intake, t: float) -> tuple[Intake, Command | None]:
    """The reaction at sim time ``t``: the first since activation fixes ``since`` and hands back
    the command held for it, to be judged again."""
    if state.since is not None:
        return state, None
    if state.early is None:
        return replace(state, since=t), None
    # Forget its seq, so that it is judged rather than taken for a repeat.
    return replace(state, since=t, early=None, last_seq=None), state.early


def activated(state: Intake) -> Intake:
    """On activation the next reaction is the first again."""
    return replace(state, since=None, early=None)
