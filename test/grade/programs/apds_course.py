"""A course student's APDS, for the grader's tests: one file on ros_shim.py, a state machine.

Drives the track counter-clockwise always (the way the AGV leaves the pickup; it never turns
round), 30 ft/s on the road: it steers its heading at a point of the road ahead (waypoints
read off the course's Figure 7, every 25 ft) and slows down when e(t) says it is off the
middle. At the pickup station it picks the next package by the algorithm /algorithm names
at that moment (FCFS: the earliest id, the queue having no arrival time; EDF: the earliest
deadline, then id), drives to its house, stops, stands still its delivery_time (simulation
seconds from /time) and a margin, reports /delivered, waits until the queue drops the
package, and drives on round to the pickup station. An empty queue: it waits there. It
reacts to readings (a new /time is a control step), never to its own sleeps, so a slow
machine only makes it late, not lost.

The faulty test programs subclass ``CourseApds`` and change one hook each: ``connect``,
``step``, ``choose``, ``house_location``, ``at_house``.
"""

from __future__ import annotations

import contextlib
import json
import math
from typing import Any

from ros_shim import rospy, std_msgs

PICKUP = (52.5, 267.5)                       # the AGV's start: the pickup station (Fig. 7)
HOUSES = {1: (575.0, 265.0), 2: (313.0, 443.0), 3: (290.0, 115.0)}
SPEED = 30.0          # ft/s on the road (the spec's straight-state speed)
SLOW = 4.0            # ft/s: the least speed while closing in on a stop
# The road's middle, counter-clockwise from the pickup, every ~25 ft (read off Fig. 7).
ROAD = [(48.7, 268.1), (53.7, 292.5), (58.3, 316.8), (62.4, 341.3), (66.4, 365.8), (71.7, 390.1),
        (81.8, 412.6), (100.5, 428.4), (124.1, 436.0), (148.7, 439.5), (173.4, 441.4),
        (198.2, 442.1), (223.0, 442.6), (247.8, 442.8), (272.7, 443.0), (297.5, 443.1),
        (322.3, 443.4), (347.1, 442.5), (371.9, 441.7), (396.7, 440.4), (421.4, 438.4),
        (446.1, 435.5), (470.5, 431.0), (494.4, 424.4), (517.2, 414.8), (537.6, 400.7),
        (552.9, 381.3), (562.4, 358.5), (567.2, 334.1), (569.4, 309.4), (570.1, 284.6),
        (570.6, 259.8), (569.8, 235.0), (567.4, 210.3), (562.8, 185.9), (555.3, 162.3),
        (544.4, 140.0), (529.9, 119.9), (512.1, 102.6), (491.4, 89.0), (468.6, 79.4),
        (444.4, 73.8), (419.8, 71.4), (395.0, 72.3), (370.5, 76.4), (346.7, 83.5),
        (324.4, 94.3), (303.9, 108.0), (282.4, 120.5), (260.0, 131.0), (236.4, 138.5),
        (212.1, 143.4), (187.3, 145.5), (162.5, 145.6), (137.7, 144.9), (113.0, 146.3),
        (90.4, 155.8), (73.9, 174.3), (62.6, 196.3), (54.1, 219.6), (47.3, 243.5)]
LOOKAHEAD = 30.0      # ft: the AGV aims at the first waypoint at least this far ahead
APPROACH = 40.0       # ft: within this of the target the AGV slows down
STOP = 6.0            # ft: this close to the target it stops (45 ft is the rule's limit)
K_HEADING = 3.0       # rad/s per rad of heading error
MAX_TURN = 1.5        # rad/s
OFF_ROAD = 6.0        # ft of |e(t)| beyond which the AGV slows down
MARGIN = 1.0          # s of simulation time stood still beyond delivery_time
CONFIRM = 2.0         # s: repost /delivered when the package is still queued after this
RETRIES = 3           # /delivered posts before giving up and driving on


class CourseApds:
    """AGV + scheduler + delivery in one state machine, run from ``step`` per new /time."""

    def __init__(self) -> None:
        self.t: float | None = None
        self.x = self.y = self.theta = self.e = None
        self.queue: list[dict[str, Any]] = []
        self.algorithm = 'FCFS'
        self.phase = 'at_pickup'
        self.package: dict[str, Any] | None = None
        self.delivered: set[int] = set()
        self.last_t: float | None = None
        self.waypoint = 0
        self.closest = math.inf
        self.still_since: float | None = None
        self.posted_at = 0.0
        self.posts = 0
        self.pub: dict[str, Any] = {}

    # --- connection ---------------------------------------------------------------------
    def connect(self) -> None:
        """Subscribe to the simulator's topics and make the publishers (later API style)."""
        rospy.init_node('apds')
        f64 = std_msgs.Float64
        for topic, attr in (('/AGVxPosition', 'x'), ('/AGVyPosition', 'y'),
                            ('/AGVanglePosition', 'theta'), ('/displacement', 'e')):
            rospy.Subscriber(topic, f64, self.setter(attr))
        rospy.Subscriber('/request', std_msgs.List, self.on_queue)
        rospy.Subscriber('/algorithm', std_msgs.String, self.on_algorithm)
        rospy.Subscriber('/time', f64, self.on_time)
        for topic in ('/AGVxVelocity', '/AGVyVelocity', '/AGVangularVelocity'):
            self.pub[topic] = rospy.Publisher(topic, f64)
        for topic in ('/pickup', '/delivered'):
            self.pub[topic] = rospy.Publisher(topic, std_msgs.Dictionary)

    # A callback that raised would end its subscriber for good (the course shim's rule), so
    # each one keeps the last good value when a reading makes no sense.
    def setter(self, attr: str) -> Any:
        def store(value: Any) -> None:
            if isinstance(value, (int, float)) and math.isfinite(value):
                setattr(self, attr, float(value))
        return store

    def on_queue(self, value: Any) -> None:
        try:
            queue = json.loads(value) if isinstance(value, str) else value
            entries = [json.loads(p) if isinstance(p, str) else p for p in queue]
            self.queue = [p for p in entries if isinstance(p, dict) and 'id' in p]
        except (TypeError, ValueError):
            pass

    def on_algorithm(self, value: Any) -> None:
        name = str(value).strip().upper()
        if name in ('FCFS', 'FIFO', 'EDF'):
            self.algorithm = 'EDF' if name == 'EDF' else 'FCFS'

    def on_time(self, value: Any) -> None:
        if isinstance(value, (int, float)) and math.isfinite(value):
            self.t = float(value)

    def publish(self, topic: str, value: Any) -> None:
        if isinstance(value, dict):
            value = json.dumps(value)       # std_msgs/Dictionary travels as given
        self.pub[topic].publish(value)

    def velocity(self, vx: float, vy: float, omega: float) -> None:
        self.publish('/AGVxVelocity', vx)
        self.publish('/AGVyVelocity', vy)
        self.publish('/AGVangularVelocity', omega)

    # --- hooks (one per faulty variant) -----------------------------------------------------
    def choose(self, waiting: list[dict[str, Any]], algorithm: str) -> dict[str, Any]:
        """The next package: FCFS the earliest id, EDF the earliest deadline (then id)."""
        if algorithm == 'EDF':
            return min(waiting, key=lambda p: (float(p['deadline']), int(p['id'])))
        return min(waiting, key=lambda p: int(p['id']))

    def house_location(self, package: dict[str, Any]) -> tuple[float, float]:
        """Where the package goes: its queue entry's location (the house's when absent)."""
        x, y = package.get('locationX'), package.get('locationY')
        if x is None or y is None:
            return HOUSES[int(package['houseNumber'])]
        return float(x), float(y)

    def at_house(self, t: float) -> None:
        """Reached the house: stop and stand still (the /delivered rule)."""
        self.halt(t)
        self.phase = 'delivering'

    # --- the machine --------------------------------------------------------------------
    def run(self) -> None:
        """Connect, then one control step per new /time reading until shutdown."""
        self.connect()
        self.velocity(0.0, 0.0, 0.0)
        rate = rospy.Rate(100)
        while not rospy.is_shutdown():
            rate.sleep()
            t = self.t
            if t is None or t == self.last_t or None in (self.x, self.y, self.theta, self.e):
                continue
            self.last_t = t
            self.step(t)

    def step(self, t: float) -> None:
        if self.phase == 'at_pickup':
            self.pick(t)
        elif self.phase == 'picked':
            if t - self.posted_at >= 0.5:          # stand still while /pickup is applied
                self.start_leg('to_house')
        elif self.phase == 'to_house':
            if self.drive(t, self.house_location(self.package)):
                self.at_house(t)
        elif self.phase == 'delivering':
            self.deliver(t)
        elif self.phase == 'to_pickup' and self.drive(t, PICKUP):
            self.halt(t)
            self.phase = 'at_pickup'

    def pick(self, t: float) -> None:
        waiting = [p for p in self.queue if int(p['id']) not in self.delivered]
        if not waiting:
            return
        self.package = self.choose(waiting, self.algorithm)
        print(f'{t:7.1f} s: pick up package {self.package["id"]} ({self.algorithm}) for '
              f'house {self.package["houseNumber"]}', flush=True)
        self.publish('/pickup', {'id': int(self.package['id'])})
        self.posted_at = t
        self.phase = 'picked'

    def deliver(self, t: float) -> None:
        pid = int(self.package['id'])
        queued = any(int(p['id']) == pid for p in self.queue)
        if self.posts and not queued:
            print(f'{t:7.1f} s: package {pid} delivered', flush=True)
            self.delivered.add(pid)
            self.start_leg('to_pickup')
        elif self.posts == 0 and t - self.still_since >= \
                float(self.package['delivery_time']) + MARGIN:
            self.report(t, pid)
        elif self.posts and t - self.posted_at >= CONFIRM:
            if self.posts >= RETRIES:
                print(f'{t:7.1f} s: /delivered for package {pid} not taken: driving on',
                      flush=True)
                self.start_leg('to_pickup')
            else:
                self.report(t, pid)

    def report(self, t: float, pid: int) -> None:
        self.publish('/delivered', {'id': pid, 'time': round(t, 3)})
        self.posted_at, self.posts = t, self.posts + 1

    def start_leg(self, phase: str) -> None:
        self.phase, self.closest, self.posts = phase, math.inf, 0

    def halt(self, t: float) -> None:
        self.velocity(0.0, 0.0, 0.0)
        self.still_since = t

    def drive(self, t: float, target: tuple[float, float]) -> bool:
        """One step along the road towards ``target``; True once stopped by it."""
        d = math.dist((self.x, self.y), target)
        passing = d < APPROACH and d > self.closest + 1.0
        self.closest = min(self.closest, d)
        if d <= STOP or passing:
            return True
        speed = SPEED if d >= APPROACH else max(SLOW, SPEED * (d - STOP) / (APPROACH - STOP))
        if abs(self.e) > OFF_ROAD:
            speed = max(SLOW, speed * OFF_ROAD / abs(self.e))
        self.velocity(speed * math.cos(self.theta), speed * math.sin(self.theta),
                      self.turn())
        return False

    def turn(self) -> float:
        """The turn rate that points the heading at the road LOOKAHEAD ft ahead."""
        here = (self.x, self.y)
        n = len(ROAD)
        # the nearest waypoint, searched a few ahead of the last (the AGV only goes forward)
        near = min(range(self.waypoint - 2, self.waypoint + 6),
                   key=lambda i: math.dist(here, ROAD[i % n]))
        if math.dist(here, ROAD[near % n]) > 2 * LOOKAHEAD:      # lost the place: look again
            near = min(range(n), key=lambda i: math.dist(here, ROAD[i]))
        self.waypoint = near % n
        aim = next(ROAD[(near + k) % n] for k in range(1, n)
                   if math.dist(here, ROAD[(near + k) % n]) >= LOOKAHEAD)
        error = math.atan2(aim[1] - self.y, aim[0] - self.x) - self.theta
        error = math.atan2(math.sin(error), math.cos(error))
        return max(-MAX_TURN, min(MAX_TURN, K_HEADING * error))


def main(apds: CourseApds | None = None) -> None:
    with contextlib.suppress(KeyboardInterrupt):      # Ctrl-C: stop quietly
        (apds or CourseApds()).run()


if __name__ == '__main__':
    main()
