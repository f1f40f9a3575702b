"""The one reading of an algorithm's name, for every way one comes in: the manager's
/algorithm, scenario files, the ros_shim endpoint's /algorithm route, the bridge and the CLI.

One rule everywhere, so that a value one entry point takes is never refused by another:
FCFS, EDF, or FIFO (the course simulator's button, meaning FCFS), in any ASCII letter case,
with spaces, tabs, CRs and LFs around; at most ``MAX_CHARS`` characters as given. Plain ASCII
only, so that look-alikes ('ＥＤＦ', 'ﬁfo', which ``str.upper`` maps onto the real names) are
refused rather than guessed. Pure: no ROS, no I/O.
"""

from __future__ import annotations

from typing import Any

from apds_ros2 import constants as c

MAX_CHARS = 16            # a value longer than this (blanks included) is refused unread
BLANKS = ' \t\r\n'        # what may stand around a name
NAMES = {'FCFS': c.FCFS, 'FIFO': c.FCFS, 'EDF': c.EDF}   # upper-cased spelling -> algorithm
SPELLINGS = 'FCFS, EDF or FIFO'


def parse_algorithm(text: Any) -> tuple[str, str | None]:
    """``(algorithm, None)`` for a name the rule accepts, else ``('', why not)``."""
    if not isinstance(text, str):
        return '', f'not text but {type(text).__name__}'
    if len(text) > MAX_CHARS:
        return '', f'{len(text)} characters, more than {MAX_CHARS}'
    value = text.strip(BLANKS)
    if not value.isascii():
        return '', 'not plain ASCII'
    name = NAMES.get(value.upper())
    if name is None:
        return '', f'not one of {", ".join(c.ALGORITHMS)} (or FIFO)'
    return name, None
