"""A course program, written the way course programs are, completes a whole delivery against
the endpoint, for each known ros_shim version; the simulator's own results judge it.

``CourseShim`` below stands in for the course's ros_shim.py (HTTP with urllib, a polling
thread per subscriber, the version's type names and value encoding); ``course_program`` is
what a student writes on top of it: subscribe to /time and the pose, add a package with
/addRequest, pick it up, drive along the road to its house with plain velocity commands, stop,
wait its delivery_time, report /delivered, and drive back to the pickup station.
"""

from __future__ import annotations

import json
import math
import threading
import time
import urllib.parse
import urllib.request
from dataclasses import dataclass
from typing import Any

import pytest
from kit.shim_harness import scenario_file, sim_endpoint

from apds_ros2 import constants as c
from apds_ros2.track.geometry import default_track

pytestmark = pytest.mark.system

TRACK = default_track()
RTF = 5.0
SPEED = 30.0            # ft/s
LOOKAHEAD = 25.0        # ft along the waypoints
HOUSE = 2


# --- the two ros_shim versions, as course programs see them -------------------------------
@dataclass(frozen=True)
class Version:
    name: str
    float64: str
    dictionary: str      # the type name the program uses for package dictionaries
    queue: str
    period: float        # subscriber polling period, wall s
    encode_json: bool    # later version: values of non-std_msgs types are json.dumps'ed


OLDER = Version('older', 'Float64', 'Dictionary', 'List', 0.05, False)
LATER = Version('later', 'std_msgs/Float64', 'nav_msgs/Delivery', 'std_msgs/List', 0.01, True)


class CourseShim:
    """rospy as the course's ros_shim.py gives it: HTTP to the simulator, nothing else."""

    def __init__(self, version: Version, url: str) -> None:
        self.v, self.url = version, url
        self.errors: list[str] = []
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []

    def init_node(self, name: str) -> None:
        try:
            with urllib.request.urlopen(self.url + '/', timeout=2) as r:
                json.loads(r.read())
        except Exception:
            print('No simulation program found running!')
            raise SystemExit(1) from None

    def publish(self, topic: str, type_name: str, value: Any) -> dict:
        if self.v.encode_json and not type_name.startswith('std_msgs/'):
            value = json.dumps(value)
        query = urllib.parse.urlencode({type_name: value}, doseq=True)
        req = urllib.request.Request(f'{self.url}{topic}?{query}', method='POST')
        with urllib.request.urlopen(req, timeout=2) as r:
            reply = json.loads(r.read())
        assert type_name in reply, reply
        return reply

    def subscribe(self, topic: str, type_name: str, callback: Any) -> None:
        def poll() -> None:
            while not self._stop.is_set():
                try:
                    with urllib.request.urlopen(self.url + topic, timeout=2) as r:
                        callback(json.loads(r.read())[type_name])
                except Exception as exc:
                    print('ERROR PROCESSING REQUEST')
                    self.errors.append(f'{topic}: {type(exc).__name__}: {exc}')
                    return
                self._stop.wait(self.v.period)
        t = threading.Thread(target=poll, daemon=True)
        t.start()
        self._threads.append(t)

    def shutdown(self) -> None:
        self._stop.set()
        for t in self._threads:
            t.join(timeout=2)


# --- the student's program ----------------------------------------------------------------
def waypoints(s_from: float, s_to: float, direction: int, spacing: float = 5.0) -> list:
    """Points along the road from s_from to s_to (a student would read them off Fig. 7)."""
    n = max(2, int(TRACK.distance_along(s_from, s_to, direction) / spacing))
    d = TRACK.distance_along(s_from, s_to, direction)
    return [TRACK.point_at((s_from + direction * d * i / n) % TRACK.length)
            for i in range(n + 1)]


class CourseProgram:
    """The delivery state machine, run from the /time callback as the spec's Fig. 6 does."""

    def __init__(self, rospy: CourseShim, version: Version) -> None:
        self.rospy, self.v = rospy, version
        self.x = self.y = self.t = None
        self.queue: list[dict] = []
        self.phase = 'request'
        self.route: list = []
        self.package: dict | None = None
        self.wait_until = 0.0
        self.done = threading.Event()
        self.log: list[str] = []
        self._lock = threading.Lock()

    def start(self) -> None:
        r, v = self.rospy, self.v
        r.init_node('apds')
        r.subscribe('/AGVxPosition', v.float64, lambda d: setattr(self, 'x', d))
        r.subscribe('/AGVyPosition', v.float64, lambda d: setattr(self, 'y', d))
        r.subscribe('/request', v.queue, lambda d: setattr(self, 'queue', d))
        r.subscribe('/time', v.float64, self.on_time)

    def velocity(self, vx: float, vy: float) -> None:
        self.rospy.publish('/AGVxVelocity', self.v.float64, vx)
        self.rospy.publish('/AGVyVelocity', self.v.float64, vy)
        self.rospy.publish('/AGVangularVelocity', self.v.float64, 0.0)

    def dictionary(self, value: dict) -> Any:
        # The older ros_shim sends values raw: the program JSON-encodes dicts itself.
        return value if self.v.encode_json else json.dumps(value)

    def steer(self) -> bool:
        """Velocity toward a point LOOKAHEAD ahead on the route; True once at its end."""
        here = (self.x, self.y)
        dists = [math.dist(here, q) for q in self.route]
        i = dists.index(min(dists))
        self.route = self.route[i:]
        if math.dist(here, self.route[-1]) < 8.0:
            self.velocity(0.0, 0.0)
            return True
        target = next((q for q in self.route if math.dist(here, q) >= LOOKAHEAD),
                      self.route[-1])
        d = math.dist(here, target)
        speed = min(SPEED, 2.0 * math.dist(here, self.route[-1]) + 5.0)
        self.velocity(speed * (target[0] - here[0]) / d, speed * (target[1] - here[1]) / d)
        return False

    def on_time(self, t: float) -> None:
        if self.x is None or self.y is None or not self._lock.acquire(blocking=False):
            return
        try:
            self.t = t
            self.react(t)
        finally:
            self._lock.release()

    def react(self, t: float) -> None:
        house = TRACK.houses[HOUSE]
        if self.phase == 'request':
            self.rospy.publish('/addRequest', self.v.dictionary, self.dictionary({
                'delivery_time': 2, 'locationX': house.x, 'locationY': house.y,
                'houseNumber': HOUSE, 'deadline': 500}))
            self.phase = 'wait_queue'
        elif self.phase == 'wait_queue' and self.queue:
            self.package = self.queue[0]
            self.rospy.publish('/pickup', self.v.dictionary, self.dictionary(self.package))
            direction, _ = TRACK.shorter_direction(TRACK.pickup.s, house.s)
            self.route = waypoints(TRACK.pickup.s, house.s, direction)
            self.phase = 'to_house'
        elif self.phase == 'to_house' and self.steer():
            self.wait_until = t + self.package['delivery_time'] + 1.0
            self.phase = 'delivering'
        elif self.phase == 'delivering' and t >= self.wait_until:
            self.rospy.publish('/delivered', self.v.dictionary,
                               self.dictionary({'id': self.package['id'], 'time': t}))
            direction, _ = TRACK.shorter_direction(house.s, TRACK.pickup.s)
            self.route = waypoints(house.s, TRACK.pickup.s, direction)
            self.phase = 'returning'
        elif self.phase == 'returning' and self.steer():
            self.phase = 'home'
            self.done.set()
        self.log.append(f'{t:.1f} {self.phase}')


@pytest.mark.parametrize('version', [OLDER, LATER], ids=lambda v: v.name)
def test_course_program_delivers_a_package(tmp_path, version):
    scenario = scenario_file(tmp_path / 'empty.yaml', [], max_time=100000.0,
                             all_delivered=False)
    with sim_endpoint(scenario=scenario, rtf=RTF) as ep:
        rospy = CourseShim(version, ep.url)
        program = CourseProgram(rospy, version)
        try:
            program.start()
            assert program.done.wait(timeout=60), (program.phase, program.log[-5:],
                                                   rospy.errors)
            time.sleep(0.3)
            results = ep.sim.results()
        finally:
            rospy.shutdown()
    assert rospy.errors == [], 'a subscriber hit ERROR PROCESSING REQUEST'
    assert results['requested'] == results['delivered'] == 1
    assert results['refusals'] == 0, [e for e in results['events'] if e['kind'] == 'refused']
    (package,) = results['packages']
    assert package['house'] == HOUSE and package['source'] == 'topic'
    assert package['picked_up'] is not None and package['dropped_off'] > package['picked_up']
    rows = results['trace']
    at_drop = min(rows, key=lambda r: abs(r[0] - package['dropped_off']))
    house = TRACK.houses[HOUSE]
    assert math.dist(at_drop[1:3], (house.x, house.y)) <= c.ARRIVAL_RADIUS_FT
    last = rows[-1]
    assert math.dist(last[1:3], (TRACK.pickup.x, TRACK.pickup.y)) <= c.ARRIVAL_RADIUS_FT
    assert results['displacement']['max_abs'] < TRACK.half_width + 5.0
