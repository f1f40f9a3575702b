"""Faulty: always FCFS, whatever /algorithm says (passes cases 1-4, fails 5)."""

from __future__ import annotations

from typing import Any

from apds_course import CourseApds, main


class IgnoresAlgorithm(CourseApds):
    def choose(self, waiting: list[dict[str, Any]], algorithm: str) -> dict[str, Any]:
        return super().choose(waiting, 'FCFS')


if __name__ == '__main__':
    main(IgnoresAlgorithm())
