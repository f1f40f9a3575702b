"""Faulty: takes each package to the next house round (1 -> 2 -> 3 -> 1), stops there its
delivery_time and reports it (refused: too far from the right house); passes case 1 only.
Through the older API (50 ms polls): a dozen faulty programs run at once in the tests.
"""

from __future__ import annotations

from typing import Any

from apds_course import HOUSES, main
from apds_course_old import OldStyleApds


class WrongHouse(OldStyleApds):
    def house_location(self, package: dict[str, Any]) -> tuple[float, float]:
        return HOUSES[int(package['houseNumber']) % len(HOUSES) + 1]


if __name__ == '__main__':
    main(WrongHouse())
