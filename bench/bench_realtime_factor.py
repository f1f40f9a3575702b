"""How well the simulator keeps time in realtime mode: a measurement, never a test assertion.

Runs the ECS simulator in realtime mode for 60 simulated seconds (drive_60s.yaml; at the
course's factor 2.0 that is ~30 s of wall time) with a trivial driver that answers every
/time message with constant velocities, and reports, from the driver's side of DDS:

* the achieved real-time factor: simulated seconds / wall seconds between the first and the
  last /time message received;
* the jitter of the step period: p50 / p99 / max of the wall time between consecutive /time
  messages, against the nominal step / real_time_factor.

Usage (after ``source scripts/env.sh``, with ROS_DOMAIN_ID set to a free domain):

    python bench/bench_realtime_factor.py [--factor 2.0] [--executor single|events]
"""

from __future__ import annotations

import argparse
import itertools
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

import rclpy
from rclpy.context import Context
from rclpy.node import Node
from rclpy.parameter import Parameter
from std_msgs.msg import Float64

from apds_ros2 import constants as c
from apds_ros2.ecs.node import EcsSimNode
from apds_ros2.ecs.scenario import SCENARIO_DIR
from apds_ros2.node_support import make_executor
from apds_ros2.qos import qos_for
from apds_ros2.track.geometry import DEFAULT_TRACK

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / 'test'))   # the test kit's track
from kit.synthetic import write_course_like_track

SCENARIO = SCENARIO_DIR / 'drive_60s.yaml'


class TrivialDriver(Node):
    """Answers every /time with the same velocities and records when each /time arrived."""

    def __init__(self, context: Context) -> None:
        super().__init__('bench_driver', context=context)
        self.samples: list[tuple[float, float]] = []     # (wall s, sim s)
        self.pubs = [(self.create_publisher(Float64, t, qos_for(t)), v)
                     for t, v in ((c.X_VELOCITY, 0.0), (c.Y_VELOCITY, 1.0),
                                  (c.ANGULAR_VELOCITY, 0.0))]
        self.create_subscription(Float64, c.TIME, self._on_time, qos_for(c.TIME))

    def _on_time(self, msg: Float64) -> None:
        self.samples.append((time.perf_counter(), msg.data))
        for pub, value in self.pubs:
            pub.publish(Float64(data=value))


def percentile(values: list[float], q: float) -> float:
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, round(q * (len(ordered) - 1)))]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--factor', type=float, default=c.COURSE_REAL_TIME_FACTOR)
    parser.add_argument('--executor', choices=c.EXECUTORS, default=c.SINGLE_EXECUTOR)
    args = parser.parse_args()
    if 'ROS_DOMAIN_ID' not in os.environ:
        print('set ROS_DOMAIN_ID to a free DDS domain first (e.g. ROS_DOMAIN_ID=42)')
        return 2
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')

    with tempfile.TemporaryDirectory() as tmp:
        if DEFAULT_TRACK.is_file():
            track, track_note = '', f'course track ({DEFAULT_TRACK.name})'
        else:
            track = str(write_course_like_track(Path(tmp) / 'track.yaml'))
            track_note = 'synthetic course-like track (no course_track.yaml yet)'
        ctx = Context()
        rclpy.init(context=ctx)
        sim = driver = None
        try:
            sim = EcsSimNode(context=ctx, parameter_overrides=[
                Parameter('mode', value='realtime'),
                Parameter('real_time_factor', value=args.factor),
                Parameter('scenario_file', value=str(SCENARIO)),
                Parameter('track_file', value=track)])
            driver = TrivialDriver(ctx)
            executor = make_executor(args.executor, ctx)
            executor.add_node(sim)
            executor.add_node(driver)
            started = time.perf_counter()
            limit = started + 3 * sim.runner.scenario.max_time / args.factor + 10
            while not sim.finished and time.perf_counter() < limit:
                executor.spin_once(timeout_sec=0.1)
            end = time.perf_counter() + 0.5                # let the last /time arrive
            while time.perf_counter() < end:
                executor.spin_once(timeout_sec=0.05)
            executor.shutdown(timeout_sec=1.0)
        finally:
            for node in (driver, sim):
                if node is not None:
                    node.destroy_node()
            rclpy.try_shutdown(context=ctx)

    samples = driver.samples
    if len(samples) < 3:
        print(f'only {len(samples)} /time messages received: nothing to measure')
        return 1
    wall = samples[-1][0] - samples[0][0]
    simulated = samples[-1][1] - samples[0][1]
    periods = [(b[0] - a[0]) * 1e3 for a, b in itertools.pairwise(samples)]
    nominal = c.CONTROL_PERIOD_S / args.factor * 1e3
    print(f'ECS simulator, realtime mode, {args.executor} executor, {track_note}')
    print(f'  requested factor      {args.factor:.3f}  (step {c.CONTROL_PERIOD_S} s of sim time '
          f'every {nominal:.1f} ms wall)')
    print(f'  /time received        {len(samples)} messages, {simulated:.1f} sim s in '
          f'{wall:.2f} wall s')
    print(f'  achieved factor       {simulated / wall:.4f}')
    print(f'  step period (ms)      p50 {percentile(periods, 0.5):.2f}  '
          f'p99 {percentile(periods, 0.99):.2f}  max {max(periods):.2f}  '
          f'mean {statistics.fmean(periods):.2f}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
