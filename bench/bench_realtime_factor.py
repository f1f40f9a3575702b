"""How well the simulator keeps time in realtime mode: a measurement, never a test assertion.

Runs the ECS simulator in realtime mode for 60 simulated seconds (drive_60s.yaml; at the
course's factor 2.0 that is ~30 s of wall time; --quick: 10 s, one executor) with a trivial
driver that answers every /time message with constant velocities, and reports, from the
driver's side of DDS, per executor (each run a process of its own):

* the achieved real-time factor: simulated seconds / wall seconds between the first and the
  last /time message received;
* the jitter of the step period: p50 / p99 / max of the wall time between consecutive /time
  messages, against the nominal step / real_time_factor.

    python bench/bench_realtime_factor.py [--factor 2.0] [--out out/bench] [--quick]
"""

from __future__ import annotations

import itertools
import statistics
import sys
import tempfile
import time
from argparse import SUPPRESS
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
from apds_ros2.tools.bench import (
    bench_args,
    child_run,
    ensure_domain,
    figure,
    figures_table,
    hand_back,
    load_now,
    loads,
    measured,
    percentile,
    require_samples,
    write_result,
)
from apds_ros2.track.geometry import DEFAULT_TRACK

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / 'test'))   # the test kit's track
from kit.synthetic import write_course_like_track

SCENARIO = SCENARIO_DIR / 'drive_60s.yaml'
COMMAND = './apds bench realtime'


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


def one(executor: str, factor: float, sim_seconds: float) -> dict:
    """One run on ``executor``: the /time arrivals the driver saw, summarised."""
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
                Parameter('real_time_factor', value=factor),
                Parameter('scenario_file', value=str(SCENARIO)),
                Parameter('track_file', value=track)])
            driver = TrivialDriver(ctx)
            executor_ = make_executor(executor, ctx)
            executor_.add_node(sim)
            executor_.add_node(driver)
            span = min(sim_seconds, sim.runner.scenario.max_time)
            limit = time.perf_counter() + 3 * span / factor + 10

            def simulated() -> float:
                return driver.samples[-1][1] - driver.samples[0][1] if driver.samples else 0.0
            while (not sim.finished and simulated() < span
                   and time.perf_counter() < limit):
                executor_.spin_once(timeout_sec=0.1)
            end = time.perf_counter() + 0.5                # let the last /time arrive
            while time.perf_counter() < end and not sim.finished and simulated() < span:
                executor_.spin_once(timeout_sec=0.05)
            executor_.shutdown(timeout_sec=1.0)
        finally:
            for node in (driver, sim):
                if node is not None:
                    node.destroy_node()
            rclpy.try_shutdown(context=ctx)
    samples = driver.samples
    periods = [(b[0] - a[0]) * 1e3 for a, b in itertools.pairwise(samples)]
    out = {'executor': executor, 'track': track_note, 'time_messages': len(samples),
           'periods': len(periods)}
    if len(samples) >= 3:
        wall = samples[-1][0] - samples[0][0]
        sim_s = samples[-1][1] - samples[0][1]
        out.update(wall_s=wall, sim_s=sim_s, factor=sim_s / wall,
                   period_ms={'p50': percentile(periods, 0.5), 'p99': percentile(periods, 0.99),
                              'max': max(periods), 'mean': statistics.fmean(periods)})
    return out


def main(argv: list[str] | None = None) -> int:
    p = bench_args('realtime', __doc__.split('\n\n')[0], argv)
    p.add_argument('--factor', type=float, default=c.COURSE_REAL_TIME_FACTOR)
    p.add_argument('--executor', choices=c.EXECUTORS, default='',
                   help='only this executor (default: both)')
    p.add_argument('--sim-seconds', type=float, default=60.0)
    p.add_argument('--one', default='', help=SUPPRESS)
    args = p.parse_args(argv)
    if not (0.1 <= args.factor <= 100 and 1 <= args.sim_seconds <= 600):
        p.error('--factor 0.1..100 and --sim-seconds 1..600')
    span = 10.0 if args.quick else args.sim_seconds
    if args.one:
        hand_back(one(args.one, args.factor, span))
        return 0
    ensure_domain()
    executors = ([args.executor] if args.executor else
                 [c.EVENTS_EXECUTOR] if args.quick else list(c.EXECUTORS))
    runs, figures = [], []
    nominal = c.CONTROL_PERIOD_S / args.factor * 1e3
    for executor in executors:
        started = load_now()
        r, returncode, _ = child_run([sys.executable, __file__, '--one', executor, '--factor',
                                      str(args.factor), '--sim-seconds', str(span)])
        r = (r or {'executor': executor, 'periods': 0}) | {'returncode': returncode}
        require_samples(f'step periods ({executor} executor; exit {returncode})',
                        r['periods'], int(0.8 * span / c.CONTROL_PERIOD_S))
        runs.append(measured(r, started))
        pm = r['period_ms']
        print(f'  {executor}: factor {r["factor"]:.4f}, step period p50 {pm["p50"]:.2f} p99 '
              f'{pm["p99"]:.2f} max {pm["max"]:.2f} ms [load {load_now():.1f}]', flush=True)
        load = loads(runs[-1:])
        figures += [
            figure(f'achieved real-time factor, requested {args.factor:g} ({executor})',
                   r['factor'], 'x', COMMAND, target=f'{args.factor:g} +- 1 %',
                   met=abs(r['factor'] - args.factor) <= 0.01 * args.factor, load=load,
                   readme='performance' if executor == c.EVENTS_EXECUTOR else ''),
            figure(f'step period p99 ({executor}; nominal {nominal:g} ms)', pm['p99'], 'ms',
                   COMMAND, load=load),
            figure(f'step period max ({executor})', pm['max'], 'ms', COMMAND, load=load)]
    md = (f'## Realtime factor (bench/bench_realtime_factor.py, {span:g} sim s of '
          f'{SCENARIO.name})\n\n' + figures_table(figures, 3))
    write_result(args.out, 'realtime', {'figures': figures, 'runs': runs, 'factor': args.factor,
                                        'sim_seconds': span}, md)
    return 0


if __name__ == '__main__':
    sys.exit(main(sys.argv[1:]))
