"""Faulty: connects and subscribes, never drives (fails every case)."""

from __future__ import annotations

from apds_course import CourseApds, main


class NeverMoves(CourseApds):
    def step(self, t: float) -> None:
        pass                       # reads everything, commands nothing


if __name__ == '__main__':
    main(NeverMoves())
