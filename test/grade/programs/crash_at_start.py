"""Faulty: connects and subscribes, then raises (fails every case)."""

from __future__ import annotations

from apds_course import CourseApds


class CrashAtStart(CourseApds):
    def connect(self) -> None:
        super().connect()
        raise RuntimeError('crash_at_start: a bug at start-up')


if __name__ == '__main__':
    CrashAtStart().run()
