"""Faulty: always FCFS, whatever /algorithm says (passes cases 1-4, fails 5).
Through the older API (50 ms polls): a dozen faulty programs run at once in the tests.
"""

from __future__ import annotations

from typing import Any

from apds_course import main
from apds_course_old import OldStyleApds


class IgnoresAlgorithm(OldStyleApds):
    def choose(self, waiting: list[dict[str, Any]], algorithm: str) -> dict[str, Any]:
        return super().choose(waiting, 'FCFS')


if __name__ == '__main__':
    main(IgnoresAlgorithm())
