"""Faulty: connects and subscribes, never drives (fails every case).
Through the older API (50 ms polls): a dozen faulty programs run at once in the tests.
"""

from __future__ import annotations

from apds_course import main
from apds_course_old import OldStyleApds


class NeverMoves(OldStyleApds):
    def step(self, t: float) -> None:
        pass                       # reads everything, commands nothing


if __name__ == '__main__':
    main(NeverMoves())
