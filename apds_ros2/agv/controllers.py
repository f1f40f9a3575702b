"""The AGV's controllers by name: the one table the AGV node and the composition both read.

A controller is a pure machine ``react(state, inputs, params) -> (state, outputs)`` over the
AGV's inputs and outputs (``agv.machine.AgvInputs`` / ``AgvOutputs``), its parameters made
from the AGV's parameter values, and its initial state.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

from apds_ros2.agv import machine as m
from apds_ros2.agv import tracker

SPEC = 'spec'          # the spec's Fig. 2 machine (agv/machine.py)
TRACKER = 'tracker'    # the PD tracking controller (agv/tracker.py)
NAMES = (SPEC, TRACKER)
STAND = m.AgvOutputs()   # the velocities of a held AGV: none


@dataclass(frozen=True)
class Controller:
    """One controller: its reaction, its initial state and its parameters."""

    name: str
    react: Callable[[Any, m.AgvInputs, Any], tuple[Any, m.AgvOutputs]]
    initial_state: Callable[[], Any]
    params: Any

    def step(self, state: Any, inp: m.AgvInputs) -> tuple[Any, m.AgvOutputs]:
        """One reaction, and the traffic rule's hold over it (fleet/traffic.py): a held AGV
        still takes its events (a stop must not be lost while it waits) but stands."""
        state, out = self.react(state, inp, self.params)
        return (state, STAND) if inp.hold else (state, out)


def make(name: str, agv: m.AgvParams | None = None) -> Controller:
    """Controller ``name`` with the AGV's parameters ``agv`` (the spec's by default)."""
    p = agv or m.AgvParams()
    if name == SPEC:
        return Controller(SPEC, m.react, m.initial_state, p)
    if name == TRACKER:
        return Controller(TRACKER, tracker.react, tracker.initial_state, tracker.TrackerParams(
            speed=p.straight_speed, turn_around_rate=p.turn_around_rate))
    raise ValueError(f'controller must be one of {NAMES}, not {name!r}')


def from_values(name: str, values: Mapping[str, Any]) -> Controller:
    """Controller ``name`` from the AGV node's parameter values (``AgvParams`` fields)."""
    return make(name, m.AgvParams(**values))
