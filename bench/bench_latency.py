"""How promptly the AGV answers its sensors in real time: the whole system in one process (as
``./apds run --mode realtime``) at 2x real time on Table 1 (FCFS, to the end; --sim-seconds
to stop earlier), measured three ways.

1. Reaction latency, every control period. t_pub(k): the wall time (perf_counter) just before
   the simulator publishes /displacement for step k; t_done(k): just after the AGV node's
   reaction to step k's /time returns (its machine has reacted and every velocity component
   that changed has been handed to DDS; in real time the AGV reacts on /time, with the
   latest sensor values it holds). Latency = t_done(k) - t_pub(k): the rest of the
   simulator's step, DDS delivery of the samples and /time, the executor's dispatch, and the
   AGV's own work. Measured by wrapping the simulator's /displacement publisher and the AGV's
   reaction (no extra messages).
2. Missed control periods: steps k, from the AGV's first active reaction on, to which it
   reacted not at all or only after the simulator had published step k+1's sample (one
   period late: 50 ms of wall time at 2x). The AGV publishes a velocity component only when
   it changes (in straight nothing changes), so the reaction, not a message, is the signal.
   Also counted: stale reactions, those that ran on an /displacement older than step k's
   (step k's /time overtook its /displacement).
3. Command latency, through DDS: a probe node (its own process) records, with each
   message's MessageInfo, the source timestamp of every /displacement and the source and
   received timestamps of every velocity command (/AGVxVelocity, /AGVyVelocity,
   /AGVangularVelocity); a command's latency is its received timestamp at the probe (a
   subscriber like the simulator) minus the source timestamp of the latest /displacement
   published before it.

Targets: reaction p99 <= 5 ms, no missed period.

    python bench/bench_latency.py [--sim-seconds S] [--rtf 2.0] [--executor events|single]
"""

from __future__ import annotations

import bisect
import os
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import yaml

from apds_ros2 import constants as c
from apds_ros2.tools.bench import (
    bench_args,
    ensure_domain,
    figure,
    figures_table,
    fmt,
    markdown_table,
    percentile,
    write_result,
)

COMMAND = './apds bench latency'
TARGET_P99_MS = 5.0


class StampedPublisher:
    """The simulator's /displacement publisher, noting when step k's sample goes out."""

    def __init__(self, pub: Any, sim: Any, log: dict[int, tuple[float, float]]) -> None:
        self._pub, self._sim, self._log = pub, sim, log
        self.topic_name = pub.topic_name

    def publish(self, msg: Any) -> None:
        self._log[self._sim._k] = (time.perf_counter(), msg.data)
        self._pub.publish(msg)


def probe_process(out: str) -> int:
    """The probe (run as its own process: rclpy 7.1's EventsExecutor cannot hand MessageInfo
    to a callback): until SIGINT, note every /displacement's source timestamp and every
    velocity command's source and received timestamps, then write them to ``out``."""
    import json

    import rclpy
    from rclpy.executors import ExternalShutdownException
    from rclpy.node import Node
    from std_msgs.msg import Float64

    from apds_ros2.node_support import make_executor
    from apds_ros2.qos import qos_for
    rclpy.init()
    node = Node('bench_latency_probe')
    displacement: list[int] = []
    commands: list[tuple[str, int, int]] = []
    node.create_subscription(
        Float64, c.DISPLACEMENT,
        lambda msg, info: displacement.append(int(info['source_timestamp'])),
        qos_for(c.DISPLACEMENT))
    for topic in (c.X_VELOCITY, c.Y_VELOCITY, c.ANGULAR_VELOCITY):
        node.create_subscription(
            Float64, topic, lambda msg, info, topic=topic: commands.append(
                (topic, int(info['source_timestamp']), int(info['received_timestamp']))),
            qos_for(topic))
    executor = make_executor(c.SINGLE_EXECUTOR)
    executor.add_node(node)
    Path(out + '.ready').write_text('')
    try:
        while rclpy.ok():
            executor.spin_once(timeout_sec=0.5)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    Path(out).write_text(json.dumps({'displacement': displacement, 'commands': commands}))
    node.destroy_node()
    rclpy.try_shutdown()
    return 0


class Probe:
    """The probe process, started before the system and stopped after it."""

    def __init__(self, tmp: Path) -> None:
        import subprocess
        self.out = tmp / 'probe.json'
        self._proc = subprocess.Popen([sys.executable, __file__, '--probe-process',
                                       str(self.out)], stdin=subprocess.DEVNULL)
        deadline = time.monotonic() + 60
        while not Path(str(self.out) + '.ready').exists() and time.monotonic() < deadline:
            time.sleep(0.05)
        time.sleep(1.0)                     # let its subscriptions match

    def finish(self) -> dict:
        import json
        import signal
        self._proc.send_signal(signal.SIGINT)
        try:
            self._proc.wait(timeout=30)
        except Exception:
            self._proc.kill()
            self._proc.wait()
        return json.loads(self.out.read_text()) if self.out.is_file() else {}


def scenario_file(tmp: Path, sim_seconds: float | None) -> str:
    """'' (Table 1 to its end), or Table 1 cut at sim_seconds."""
    if not sim_seconds:
        return ''
    from apds_ros2.ecs.scenario import DEFAULT_SCENARIO
    data = yaml.safe_load(DEFAULT_SCENARIO.read_text())
    data['name'] = f'table1_first_{sim_seconds:g}s'
    data['end'] = {'all_delivered': False, 'max_time': float(sim_seconds)}
    path = tmp / 'table1_cut.yaml'
    path.write_text(yaml.safe_dump(data))
    return str(path)


def run(sim_seconds: float | None, rtf: float, executor: str, probe_on: bool) -> dict:
    import rclpy
    from rclpy.context import Context

    from apds_ros2.system.bringup import ApdsSystem, RunOptions
    with tempfile.TemporaryDirectory() as tmp:
        options = RunOptions(mode='realtime', real_time_factor=rtf, algorithm=c.FCFS,
                             scenario=scenario_file(Path(tmp), sim_seconds),
                             executor=executor, timeout=7200.0)
        context = Context()
        rclpy.init(args=['apds', *options.ros_args()], context=context)
        system = None
        probe = Probe(Path(tmp)) if probe_on else None
        probed: dict = {}
        published: dict[int, tuple[float, float]] = {}
        reactions: dict[int, tuple[float, float, float, bool, bool]] = {}
        try:
            system = ApdsSystem(options, context)
            sim, agv = system.sim, system.agv
            sim._pubs[c.DISPLACEMENT] = StampedPublisher(sim._pubs[c.DISPLACEMENT], sim,
                                                         published)
            react = agv._on_step         # bound before on_configure hands it to the gate

            def timed_reaction(step: int, t: float) -> None:
                start = time.perf_counter()
                e_used = agv._sense['e']
                sent = dict(agv._sent)
                react(step, t)
                done = time.perf_counter()
                pub = agv._pubs.get(c.X_VELOCITY)
                active = pub is not None and pub.is_activated
                reactions[round(t / sim.config.step)] = (start, done, e_used, active,
                                                         agv._sent != sent)
            agv._on_step = timed_reaction
            t0 = time.perf_counter()
            results = system.run()
            wall = time.perf_counter() - t0
        finally:
            if system is not None:
                system.close()
            rclpy.shutdown(context=context)
            if probe is not None:
                probed = probe.finish()
    return analyse(published, reactions, probed, results, wall, rtf)


def analyse(published: dict, reactions: dict, probe: dict, results: dict, wall: float,
            rtf: float) -> dict:
    active = sorted(k for k, r in reactions.items() if r[3])
    first = active[0] if active else None
    steps = sorted(k for k in published if first is not None and k >= first)
    last = steps[-1] if steps else None
    latencies, missed, late, absent, stale, sent = [], [], 0, 0, 0, 0
    for k in steps:
        if k == last:
            break                  # the final step: the run ends as it is published
        r = reactions.get(k)
        t_pub, e_pub = published[k]
        if r is None:
            absent += 1
            missed.append(k)
            continue
        latencies.append((r[1] - t_pub) * 1e3)
        sent += r[4]
        nxt = published.get(k + 1)
        if nxt is not None and r[1] > nxt[0]:
            late += 1
            missed.append(k)
        if r[2] != e_pub:
            stale += 1
    periods = [(published[k + 1][0] - published[k][0]) * 1e3 for k in steps
               if k + 1 in published]
    out = {'sim_time': results['time'], 'wall': wall, 'steps_measured': len(latencies),
           'first_active_step': first, 'reaction_ms': summary(latencies),
           'missed_periods': len(missed), 'missed_absent': absent, 'missed_late': late,
           'missed_steps_first_20': missed[:20], 'stale_reactions': stale,
           'reactions_that_sent_a_command': sent, 'step_period_ms': summary(periods),
           'nominal_period_ms': c.CONTROL_PERIOD_S / rtf * 1e3,
           'complete': results['complete'], 'delivered': results['delivered']}
    if probe.get('displacement'):
        disp = sorted(probe['displacement'])
        cmd_lat, pub_lat = [], []
        for _topic, source, received in probe['commands']:
            i = bisect.bisect_right(disp, source) - 1
            if i < 0:
                continue
            cmd_lat.append((received - disp[i]) / 1e6)
            pub_lat.append((source - disp[i]) / 1e6)
        out['command_ms'] = summary(cmd_lat)
        out['command_source_ms'] = summary(pub_lat)
        out['commands_seen'] = len(probe['commands'])
        out['probe_displacement_samples'] = len(disp)
    return out


def summary(values: list[float]) -> dict:
    if not values:
        return {'n': 0, 'p50': None, 'p99': None, 'max': None, 'mean': None}
    return {'n': len(values), 'p50': percentile(values, 0.5), 'p99': percentile(values, 0.99),
            'p999': percentile(values, 0.999), 'max': max(values),
            'mean': sum(values) / len(values)}


def argparse_hidden() -> str:
    import argparse
    return argparse.SUPPRESS


def main(argv: list[str] | None = None) -> int:
    p = bench_args('latency', __doc__.split('\n\n')[0], argv)
    p.add_argument('--sim-seconds', type=float, default=0.0,
                   help='stop after this many sim seconds (default: Table 1 to its end)')
    p.add_argument('--rtf', type=float, default=c.COURSE_REAL_TIME_FACTOR)
    p.add_argument('--executor', choices=c.EXECUTORS, default=c.EVENTS_EXECUTOR)
    p.add_argument('--no-probe', action='store_true', help='without the DDS probe process')
    p.add_argument('--probe-process', default='', help=argparse_hidden())
    args = p.parse_args(argv)
    if args.probe_process:
        return probe_process(args.probe_process)
    ensure_domain()
    sim_seconds = 60.0 if args.quick else (args.sim_seconds or None)
    print(f'  realtime x{args.rtf:g}, {args.executor} executor, Table 1 FCFS'
          f'{f" first {sim_seconds:g} s" if sim_seconds else " to the end"} '
          f'[load {os.getloadavg()[0]:.1f}]', flush=True)
    r = run(sim_seconds, args.rtf, args.executor, not args.no_probe)
    rl = r['reaction_ms']
    span = f'{r["sim_time"]:.1f} sim s in {r["wall"]:.1f} wall s'
    figures = [
        figure('reaction latency p50', rl['p50'], 'ms', COMMAND, note=span),
        figure('reaction latency p99', rl['p99'], 'ms', COMMAND,
               target=f'<= {TARGET_P99_MS:g} ms',
               met=rl['p99'] is not None and rl['p99'] <= TARGET_P99_MS),
        figure('reaction latency max', rl['max'], 'ms', COMMAND),
        figure('missed control periods', r['missed_periods'], f'of {r["steps_measured"]}',
               COMMAND, target='0', met=r['missed_periods'] == 0,
               note=f'{r["missed_absent"]} without reaction, {r["missed_late"]} late'),
        figure('stale reactions (/time before /displacement)', r['stale_reactions'],
               f'of {r["steps_measured"]}', COMMAND),
    ]
    if 'command_ms' in r:
        cm = r['command_ms']
        figures += [
            figure('command latency p50 (DDS stamps)', cm['p50'], 'ms', COMMAND,
                   note=f'{r["commands_seen"]} velocity messages'),
            figure('command latency p99 (DDS stamps)', cm['p99'], 'ms', COMMAND),
            figure('command latency max (DDS stamps)', cm['max'], 'ms', COMMAND)]
    sp = r['step_period_ms']
    rows = [['reaction: /displacement out -> AGV reaction done', rl['n'], fmt(rl['p50'], 3),
             fmt(rl['p99'], 3), fmt(rl['max'], 3)]]
    if 'command_ms' in r:
        cm, cs = r['command_ms'], r['command_source_ms']
        rows += [['command: /displacement source -> velocity received (probe)', cm['n'],
                  fmt(cm['p50'], 3), fmt(cm['p99'], 3), fmt(cm['max'], 3)],
                 ['  of which /displacement source -> velocity source', cs['n'],
                  fmt(cs['p50'], 3), fmt(cs['p99'], 3), fmt(cs['max'], 3)]]
    rows.append([f'simulator step period (nominal {r["nominal_period_ms"]:.0f} ms)', sp['n'],
                 fmt(sp['p50'], 3), fmt(sp['p99'], 3), fmt(sp['max'], 3)])
    md = (f'## Latency: realtime x{args.rtf:g}, one process ({args.executor}), Table 1 FCFS\n\n'
          f'{span}; {r["steps_measured"]} control periods measured; missed '
          f'{r["missed_periods"]}, stale {r["stale_reactions"]}; `{COMMAND}`.\n\n'
          + markdown_table(('delay', 'n', 'p50 ms', 'p99 ms', 'max ms'), rows)
          + '\n' + figures_table(figures, 3))
    write_result(args.out, 'latency', {'command': COMMAND, 'figures': figures, 'run': r,
                                       'rtf': args.rtf, 'executor': args.executor}, md)
    return 0


if __name__ == '__main__':
    sys.exit(main(sys.argv[1:]))
