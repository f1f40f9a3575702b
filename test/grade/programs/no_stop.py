"""Faulty: posts /delivered while driving past the house, never stopping (the simulator refuses
it: the AGV has not stood still); laps the track all the same (passes case 1 only).
Through the older API (50 ms polls): a dozen faulty programs run at once in the tests.
"""

from __future__ import annotations

from apds_course import main
from apds_course_old import OldStyleApds


class NoStop(OldStyleApds):
    def at_house(self, t: float) -> None:
        pid = int(self.package['id'])
        print(f'{t:7.1f} s: passing the house: /delivered {pid} without stopping', flush=True)
        self.publish('/delivered', {'id': pid, 'time': round(t, 3)})
        self.start_leg('to_pickup')


if __name__ == '__main__':
    main(NoStop())
