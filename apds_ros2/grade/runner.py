"""One test case, run for real, in a process of its own (``python -m apds_ros2.grade.runner
SPEC.json``): a fresh simulator at the course's 2x, its ros_shim endpoint listening on
127.0.0.1:3000 *inside* the program's network namespace, the program in its sandbox, the
judge asked between executor slices until it decides; then the evidence written and
everything taken down, whatever happened.

The simulator and its DDS stay in the host's namespace (a ROS domain of their own, discovery
on this host): the program's namespace holds nothing but the endpoint's socket, so HTTP on
127.0.0.1:3000 is the only way out of it. Each case has its own namespace and uid, so the
grader runs the cases side by side.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import sys
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import yaml

from apds_ros2 import constants as c
from apds_ros2.grade import cases as gc
from apds_ros2.grade.judging import CaseJudge, Program, Verdict

SLICE_S = 0.05          # wall s of executor spinning between the judge's looks
LOOK_EVERY_S = 0.25     # wall s between the judge's looks
START_GRACE_S = 15.0    # wall s beyond the case's limit for start-up
# The case's limit is simulated time and is what judges; the wall cap is a backstop for a
# simulator that cannot keep up at all. A loaded machine runs the 2x simulator slower (timer
# ticks come late), so the cap allows it half its rate before calling the case.
WALL_SLACK = 2.0
RATE_LIMIT = 1500.0     # requests/s per client: 1.7x a course program's ~860 (8 topics polled
RATE_BURST = 1500.0     # every 10 ms, 3 velocities posted at 20 Hz)
FILES = ('verdict.json', 'results.json', 'events.txt', 'path.png', 'e.png',
         'program.stdout', 'program.stderr', 'scenario.yaml')


@dataclass
class CaseSpec:
    """What the grader hands a case process (as JSON)."""

    case: int
    out: str                           # the case's folder
    program_dir: str = ''              # a course program: its folder (copied to the scratch)...
    entry: str = ''                    # ... and the file to run, relative to it
    command: str = ''                  # or a shell command (any language)
    timeout_s: float = 0.0             # wall s cap (0: wall_limit's backstop)
    rtf: float = gc.REAL_TIME_FACTOR
    connect_within_s: float = 30.0
    limits: dict[str, Any] = field(default_factory=dict)
    plots: bool = True
    hidden: list[str] = field(default_factory=list)   # emptied for the program: the other
                                                      # submissions, the grade's own outputs
    record: bool = False               # the case's run as a bag in ``out``/bag/


def wall_limit(spec: CaseSpec) -> float:
    """Wall s the case may take at most: its simulated limit at half the simulator's rate."""
    own = gc.case(spec.case).limit_s / spec.rtf * WALL_SLACK + START_GRACE_S
    return min(own, spec.timeout_s) if spec.timeout_s > 0 else own


SYSTEM = frozenset(('/', '/usr', '/bin', '/sbin', '/lib', '/lib64', '/etc', '/dev', '/proc',
                    '/sys', '/var', '/opt'))


def hideable(paths: list[str]) -> list[str]:
    """The folders that may be emptied for the program: existing ones, never the system's
    own (a submission lying in /opt must not take the interpreter's libraries with it)."""
    out = []
    for p in paths:
        real = os.path.realpath(p)
        if real not in SYSTEM and os.path.isdir(real):
            out.append(real)
    return out


def program_argv(spec: CaseSpec) -> list[str]:
    """What the sandbox runs: the venv's Python on the entry file, or the command."""
    if spec.command:
        return ['/bin/sh', '-c', spec.command]
    return [sys.executable, spec.entry]


def run_case(spec: CaseSpec) -> dict[str, Any]:
    """Run one case to its verdict; the verdict record (also in ``out``/verdict.json)."""
    from apds_ros2.grade.sandbox import Limits, NetNamespace, Sandbox, default_readonly
    from apds_ros2.tools.bench import lock_free_domain

    case = gc.case(spec.case)
    out = Path(spec.out)
    out.mkdir(parents=True, exist_ok=True)
    scratch = out / 'work'
    if scratch.exists():
        shutil.rmtree(scratch)
    if spec.program_dir:
        shutil.copytree(spec.program_dir, scratch, symlinks=False,
                        ignore=shutil.ignore_patterns('__pycache__', '*.pyc', '.git'))
    else:
        scratch.mkdir()
    scenario_file = out / 'scenario.yaml'
    scenario_file.write_text(yaml.safe_dump(gc.scenario(case), sort_keys=False))
    domain, lock = lock_free_domain(exclude=(int(os.environ.get('ROS_DOMAIN_ID', '0') or 0),))
    os.environ['ROS_DOMAIN_ID'] = str(domain)
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    record: dict[str, Any] = {'case': case.number, 'title': case.title,
                              'max_points': case.points, 'limit_s': case.limit_s}
    netns = NetNamespace(f'c{case.number}')
    sandbox = None
    try:
        with netns:
            sock = netns.listen('127.0.0.1', c.SHIM_PORT)
            bag = out / 'bag' if spec.record else None
            if bag is not None and bag.is_dir():
                shutil.rmtree(bag)                 # an earlier grade's
            sim, shim, executor, context, recorder = _simulator(scenario_file, spec.rtf, sock,
                                                                bag)
            try:
                limits = Limits(**spec.limits) if spec.limits else Limits(
                    cpu_s=wall_limit(spec) + 30.0)
                sandbox = Sandbox(netns, scratch, limits, readonly=default_readonly(),
                                  hidden=[Path(h) for h in hideable(spec.hidden)])
                with open(out / 'program.stdout', 'wb') as so, \
                        open(out / 'program.stderr', 'wb') as se:
                    began = time.monotonic()
                    proc = sandbox.start(program_argv(spec), so, se)
                    verdict, judge = _watch(spec, case, sim, shim, executor, proc, sandbox)
                    record['wall_s'] = round(time.monotonic() - began, 1)
                    sandbox.stop()
                    record['exit'] = sandbox.describe_exit(proc.poll())
                results = sim.results()
                record['endpoint'] = shim.stats()
            finally:
                _shut(sim, shim, executor, context, recorder)
    finally:
        if sandbox is not None:
            sandbox.close()
        netns.close()
        lock.close()
    record.update(passed=verdict.passed, points=case.points if verdict.passed else 0,
                  reason=verdict.reason, decided_at=verdict.time, evidence=judge.evidence,
                  files=[f for f in FILES if f not in ('path.png', 'e.png') or spec.plots]
                  + (['bag/'] if spec.record and (out / 'bag').is_dir() else []))
    _write_evidence(out, results, record, spec.plots)
    return record


def _simulator(scenario_file: Path, rtf: float, sock: Any,
               bag: Path | None = None) -> tuple[Any, Any, Any, Any, Any]:
    """The case's simulator and endpoint (serving on ``sock``), in a context of their own,
    with an executor this process spins itself (the judge reads the World between slices);
    and the recorder of the case's bag beside them (made first), when ``bag`` is given."""
    import rclpy
    from rclpy.context import Context
    from rclpy.signals import SignalHandlerOptions

    from apds_ros2.node_support import make_executor
    from apds_ros2.tools.sim_endpoint import endpoint_nodes, simulator_args

    context = Context()
    rclpy.init(args=simulator_args('grade'), context=context,
               signal_handler_options=SignalHandlerOptions.NO)
    recorder = None
    if bag is not None:
        from rclpy.parameter import Parameter

        from apds_ros2.system import description as d
        options = d.SystemOptions(mode=c.REALTIME, scenario=str(scenario_file),
                                  real_time_factor=float(rtf), record=str(bag))
        recorder = d.RECORDER.node_class()(context=context, parameter_overrides=[
            Parameter(k, value=v) for k, v in d.parameters(d.RECORDER, options).items()])
    sim, shim = endpoint_nodes(
        context, {'mode': 'realtime', 'real_time_factor': float(rtf),
                  'scenario_file': str(scenario_file), 'stop_at_end': False},
        port=c.SHIM_PORT, shim_params={'rate_limit': RATE_LIMIT, 'rate_burst': RATE_BURST},
        host='127.0.0.1', listen_socket=sock)
    executor = make_executor(c.EVENTS_EXECUTOR, context)
    for node in (recorder, sim, shim):
        if node is not None:
            executor.add_node(node)
    return sim, shim, executor, context, recorder


def _watch(spec: CaseSpec, case: gc.Case, sim: Any, shim: Any, executor: Any, proc: Any,
           sandbox: Any) -> tuple[Verdict, CaseJudge]:
    """Spin the simulator and ask the judge until it decides or the wall limit passes."""
    from rclpy.task import Future
    judge = CaseJudge(case, rate_limit=RATE_LIMIT, connect_within_s=spec.connect_within_s)
    never = Future()
    started = time.monotonic()
    limit = wall_limit(spec)
    next_look = started
    heard, heard_at = 0, started        # the request count, and when it last grew
    while True:
        executor.spin_until_future_complete(never, timeout_sec=SLICE_S)
        now = time.monotonic()
        if now < next_look:
            continue
        next_look = now + LOOK_EVERY_S
        code = proc.poll()
        stats = shim.stats()
        if stats['requests'] != heard:
            heard, heard_at = stats['requests'], now
        program = Program(running=code is None,
                          exit='' if code is None else sandbox.describe_exit(code),
                          requests=stats['requests'], rate_limited=stats['rate_limited'],
                          wall_s=now - started, silent_s=now - heard_at)
        verdict = judge.observe(sim.world, program)
        if verdict is not None:
            return verdict, judge
        if now - started >= limit:
            why = (f'--timeout {spec.timeout_s:g} s (wall) reached'
                   if spec.timeout_s > 0 and limit == spec.timeout_s
                   else f'{limit:.0f} s of wall time passed')
            return judge.timeout(sim.world, why), judge


def _shut(sim: Any, shim: Any, executor: Any, context: Any, recorder: Any = None) -> None:
    import rclpy

    from apds_ros2.node_support import destroy_node
    if recorder is not None:     # the simulator's record in the bag, then the bag closed
        from apds_ros2.system.bringup import close_recording
        close_recording(recorder, executor, sim)
    executor.shutdown(timeout_sec=1.0)
    for node in (shim, sim, *([recorder] if recorder is not None else [])):
        destroy_node(node)
    if context.ok():
        rclpy.shutdown(context=context)


def _write_evidence(out: Path, results: dict[str, Any], record: dict[str, Any],
                    plots: bool) -> None:
    from apds_ros2.ecs.world import results_json
    (out / 'results.json').write_text(results_json(results))
    lines = [f'{e["time"]:9.2f}  {e["kind"]:<14} {e.get("topic") or "-":<14} '
             f'{e.get("package_id") or "":>3}  {e.get("reason") or e.get("detail") or ""}'
             for e in results['events']]
    (out / 'events.txt').write_text('\n'.join(lines) + '\n')
    if plots:
        from apds_ros2.report.plots import displacement_plot, track_plot
        label = f'case {record["case"]}'
        track_plot(results, label, out / 'path.png')
        displacement_plot(results, label, out / 'e.png')
    (out / 'verdict.json').write_text(json.dumps(record, indent=1) + '\n')


def main(argv: list[str] | None = None) -> int:
    """``python -m apds_ros2.grade.runner SPEC.json``: 0 once the verdict is written."""
    args = sys.argv[1:] if argv is None else argv
    if len(args) != 1:
        print('usage: python -m apds_ros2.grade.runner SPEC.json', file=sys.stderr)
        return 2
    spec = CaseSpec(**json.loads(Path(args[0]).read_text()))

    def interrupted(signum: int, _frame: Any) -> None:
        raise KeyboardInterrupt(f'signal {signum}')   # unwinds: the cleanup in run_case runs
    for s in (signal.SIGTERM, signal.SIGINT):
        signal.signal(s, interrupted)
    try:
        run_case(spec)
    except KeyboardInterrupt:
        print(f'case {spec.case}: interrupted; cleaned up', file=sys.stderr)
        return 130
    return 0


def spec_json(spec: CaseSpec) -> str:
    return json.dumps(asdict(spec), indent=1)


if __name__ == '__main__':
    sys.exit(main())
