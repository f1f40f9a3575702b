"""Faulty: starts and then waits, never sending a single request (fails every case: the
grader says it never connected)."""

from __future__ import annotations

import time

if __name__ == '__main__':
    print('not connecting', flush=True)
    time.sleep(3600)
