"""The spec's five test cases as the grader runs them: each a scenario, a time limit, its
points and the rules that decide it (docs/grading.md states them with their reasons).

Pure data and pure functions: no ROS, no I/O. The scenarios are built from the shipped ones
(``single``, ``table1``) so the workloads are described once; ``scenario`` gives the dict the
simulator loads, with the end left to the grader (its own verdict ends a case).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import yaml

from apds_ros2.ecs.config import scenario_path

MAX_POINTS = 55
REAL_TIME_FACTOR = 2.0         # the course simulator's pace; course programs sleep on the wall
ARRIVAL_RADIUS_FT = 45.0       # 4.5 * eps2: "at" a house or the pickup station (the spec)
EDF_BUTTON_AT_S = 1.0          # case 5: Set EDF pressed before the first package arrives (2 s)

LAP, DELIVER = 'lap', 'deliver'


@dataclass(frozen=True)
class Case:
    """One test case: what it asks (the spec's words), how it is run and decided."""

    number: int
    title: str
    spec: str                    # the spec's sentence, quoted
    points: int
    kind: str                    # LAP: a full lap; DELIVER: every package, in order
    limit_s: float               # simulation s the program has
    base: str = ''               # the shipped scenario the workload comes from (case 1 too:
                                 # an APDS drives when there is a package to take, and house 1
                                 # lies half a lap from the pickup station either way)
    deliveries: int = 0          # packages of ``base`` it uses (0: all)
    order: str = ''              # '', 'FCFS' or 'EDF': the order every pick-up must follow
    edf_button: bool = False     # Set EDF pressed at EDF_BUTTON_AT_S, as the course's button

    @property
    def name(self) -> str:
        return f'case {self.number}'


CASES: tuple[Case, ...] = (
    Case(1, 'drives around the track',
         'The APDS can control the vehicle to drive around the track.',
         10, LAP, limit_s=240.0, base='single'),
    Case(2, 'delivers one package',
         'The APDS can control the vehicle to drive around the track and deliver one package '
         'by stopping at the house by the track.',
         10, DELIVER, limit_s=300.0, base='single'),
    Case(3, 'delivers one, returns, delivers another',
         'The delivery system can drive around the track and deliver one package and return '
         'to the pickup station to pick up another package.',
         5, DELIVER, limit_s=480.0, base='two_in_turn'),
    Case(4, 'Table 1 in FCFS order',
         'When multiple (3+) packages are requested for delivery, the APDS can control the '
         'vehicle to drive around the track, stop at the correct houses to deliver the '
         'packages with an FCFS scheduling algorithm.',
         15, DELIVER, limit_s=1200.0, base='table1', order='FCFS'),
    Case(5, 'Table 1 in EDF order',
         'When multiple (3+) packages are requested for delivery, the APDS can control the '
         'vehicle to drive around the track, stop at the correct houses to deliver the '
         'packages with an EDF scheduling algorithm.',
         15, DELIVER, limit_s=1200.0, base='table1', order='EDF', edf_button=True),
)
assert sum(c.points for c in CASES) == MAX_POINTS


def case(number: int) -> Case:
    """The case numbered ``number`` (1-5); ValueError names the valid ones."""
    for c in CASES:
        if c.number == number:
            return c
    raise ValueError(f'no case {number}: the cases are 1-{len(CASES)}')


def parse_cases(text: str) -> list[Case]:
    """``--cases 1,2,5`` as cases in their order; ValueError with one clear line."""
    parts = [p.strip() for p in text.split(',')]
    if not parts or any(not p.isdigit() for p in parts):
        raise ValueError(f'--cases: a comma-separated list of 1-{len(CASES)}, got {text!r}')
    try:
        return [case(n) for n in sorted({int(p) for p in parts})]
    except ValueError as exc:
        raise ValueError(f'--cases: {exc}') from exc


def scenario(c: Case) -> dict[str, Any]:
    """The scenario the simulator runs for ``c``: FCFS at the start (EDF comes by the button),
    the grader ending the run (``max_time`` is the limit, never reached first)."""
    requests: list[dict[str, Any]] = []
    if c.base:
        data = yaml.safe_load(scenario_path(c.base).read_text())
        requests = list(data.get('requests', []))
        if c.deliveries:
            requests = requests[:c.deliveries]
    out: dict[str, Any] = {
        'name': f'grade-case{c.number}',
        'description': f'./apds grade, {c.name}: {c.title}',
        'algorithm': 'FCFS',
        'end': {'all_delivered': False, 'max_time': c.limit_s + 60.0},
        'requests': requests,
    }
    if c.edf_button:
        out['switches'] = [{'at': EDF_BUTTON_AT_S, 'algorithm': 'EDF'}]
    return out
