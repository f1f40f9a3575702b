"""Bring up the whole APDS in one process: AGV, both SS nodes, DS and the lifecycle manager,
with the ECS simulator or without it (for an external one: the course simulator through the
bridge, or `./apds sim` in another process). One executor spins every node. The nodes, their
order and their parameters are the system description's (description.py).

The same nodes run one per process through their console scripts (`ros2 run apds_ros2 ...`
on a full ROS install) or launch/apds.launch.py.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import rclpy
from rclpy.context import Context
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.parameter import Parameter

from apds_ros2 import constants as c
from apds_ros2.node_support import destroy_node, make_executor
from apds_ros2.system import description as d
from apds_ros2.system.description import RESPAWN_JOIN_SETTLE_S, SystemOptions, config_dir

__all__ = ['RESPAWN_JOIN_SETTLE_S', 'ApdsSystem', 'RunOptions', 'config_dir', 'run_once']
KILL_GRACE_S = 0.2          # ApdsSystem.kill: wall s between removing a node and destroying it
RESULTS_WAIT_S = 5.0        # wall s the recorder is given to hear the simulator's record


@dataclass
class RunOptions(SystemOptions):
    """How to run the system in one process; every field is a command-line option of
    ./apds run."""

    with_sim: bool = True
    respawn: bool = True               # the manager brings a lost APDS node back


def _params(values: dict[str, Any]) -> list[Parameter]:
    return [Parameter(k, value=v) for k, v in values.items()]


LATE_JOINER_PROFILE = """<?xml version="1.0" encoding="UTF-8" ?>
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <library_settings><intraprocess_delivery>OFF</intraprocess_delivery></library_settings>
</dds>
"""
FASTDDS_PROFILE_ENV = 'FASTRTPS_DEFAULT_PROFILES_FILE'


def enable_late_joiners() -> bool:
    """Make nodes created late in a run (respawned) hear the nodes that were there before.

    With Fast DDS 2.14's intraprocess delivery (the default), a reader created in a process
    whose writer of that topic has already sent some thousands of samples never receives from
    it (docs/reliability.md): a node respawned in process late in a run would hear nothing from
    the simulator. This turns intraprocess delivery off for the process (about 15% slower on
    the lockstep graph here), through a Fast DDS profile file. It takes effect only if called
    before the process creates its first DDS participant (before the first ``rclpy.init``);
    returns whether it was in time to set it (False: already set, by this or by the user)."""
    if os.environ.get(FASTDDS_PROFILE_ENV):
        return False
    import tempfile
    path = Path(tempfile.gettempdir()) / 'apds-fastdds-late-joiners.xml'
    if not path.is_file() or path.read_text() != LATE_JOINER_PROFILE:
        path.write_text(LATE_JOINER_PROFILE)
    os.environ[FASTDDS_PROFILE_ENV] = str(path)
    return True


def late_joiners_enabled() -> bool:
    """Whether this process runs with the profile of ``enable_late_joiners``."""
    value = os.environ.get(FASTDDS_PROFILE_ENV, '')
    try:
        return bool(value) and 'intraprocess_delivery>OFF' in Path(value).read_text()
    except OSError:
        return False


def close_recording(recorder: Any, executor: Any, sim: Any = None) -> bool:
    """Close a recorder's bag once the simulator's record on /ecs/results is in it: at the
    run's end the simulator has published it; before the end (a stop, Ctrl-C, a timeout) the
    simulator ``sim`` in this process publishes it now with reason 'stopped'. ``executor``
    (spinning the simulator and the recorder) is spun ``RESULTS_WAIT_S`` wall s at most for
    it, and the log says so if it never came. Whether the bag is whole (RecorderNode.close).
    """
    if recorder.writer.closed:
        return recorder.writer.path.is_dir()
    ok = executor.context.ok()
    if ok and sim is not None and not sim.finished:
        sim.publish_record('stopped')
    from rclpy.task import Future
    never = Future()
    deadline = time.monotonic() + RESULTS_WAIT_S
    while ok and not recorder.results_heard and time.monotonic() < deadline:
        executor.spin_until_future_complete(never, timeout_sec=0.05)
        ok = executor.context.ok()
    if not recorder.results_heard:
        recorder.get_logger().warning(
            f'closing the bag without the simulator\'s record on {c.RESULTS}: '
            + (f'none came within {RESULTS_WAIT_S:g} s' if ok else 'ROS was shut down'))
    return recorder.close()


class ApdsSystem:
    """The nodes of one run, in one context, spun by one executor."""

    def __init__(self, options: RunOptions, context: Context | None = None) -> None:
        self.options = options
        self.context = context
        self.sim: Node | None = None
        self.recorder: Node | None = None
        self._destroyed: list[Node] = []            # killed or replaced (ids are not unique)
        self.respawned: list[str] = []
        self._warned = False
        # The description's nodes in bring-up order, each as ApdsSystem.<attribute> (the
        # recorder first, if the run is recorded: it hears the run from step 0).
        for spec in d.nodes(options):
            if spec is d.SIM and not options.with_sim:
                continue
            extra = {}
            if spec is d.MANAGER:
                extra['respawn'] = self.respawn if options.respawn else None
            setattr(self, spec.attribute, self._make(spec, d.parameters(spec, options), extra))
        for spec in d.optional(options):           # the live view: after the simulator
            try:
                setattr(self, spec.attribute, self._make(spec, d.parameters(spec, options)))
            except BaseException:                  # its port in use, say: nothing left behind
                for node in self.nodes:
                    destroy_node(node)
                raise
        self.executor = make_executor(options.executor, context)
        for node in self.nodes:
            self.executor.add_node(node)

    def _make(self, spec: d.NodeSpec, values: dict[str, Any],
              extra: dict[str, Any] | None = None) -> Node:
        common = {'context': self.context} if self.context is not None else {}
        if spec.vehicle:
            common['namespace'] = spec.namespace
        return spec.node_class()(parameter_overrides=_params(values), **common, **(extra or {}))

    @property
    def nodes(self) -> list[Node]:
        """The nodes now, in the description's order (the simulator only if there is one)."""
        return [n for n in (getattr(self, s.attribute, None)
                            for s in (*d.nodes(self.options), *d.optional(self.options)))
                if n is not None]

    def run(self, progress: Callable[[ApdsSystem], None] | None = None,
            progress_period: float = 0.5) -> dict | None:
        """Spin until the simulator ends the run (or forever without one); its results.

        The executor spins uninterrupted (``spin_until_future_complete``); a wall timer
        reports progress and notices the end, so no Python runs between callbacks.
        """
        from rclpy.task import Future
        done = Future()
        deadline = time.monotonic() + self.options.timeout
        host = self.sim if self.sim is not None else self.manager

        def check() -> None:
            if progress is not None:
                progress(self)
            if self.sim is not None and self.sim.finished and not done.done():
                done.set_result(True)
            if time.monotonic() > deadline and not done.done():
                done.set_result(False)
        timer = host.create_timer(progress_period, check)
        try:
            while not done.done() and self.executor.context.ok():
                self.executor.spin_until_future_complete(done, timeout_sec=1.0)
                if self.sim is not None and self.sim.finished and not done.done():
                    done.set_result(True)
        finally:
            host.destroy_timer(timer)
        if done.done() and done.result() is False:
            raise TimeoutError(f'run did not finish within {self.options.timeout:.0f} s')
        if progress is not None:
            progress(self)
        self.finish_recording()
        return self.sim.results() if self.sim is not None else None

    def finish_recording(self) -> None:
        """Close the run's bag once the simulator's record is in it (``close_recording``)."""
        if self.recorder is not None:
            close_recording(self.recorder, self.executor, self.sim)

    def kill(self, name: str) -> Node:
        """Take APDS node ``name`` out of the run as a crash would, with no transition and no
        goodbye: out of the executor at once (call this from a callback of the executor), and
        destroyed ``KILL_GRACE_S`` later, once the executor can no longer hold an event of it
        (the EventsExecutor may still run one already queued: the node's last act). The
        manager's heartbeat finds it lost."""
        node = self.node(name)
        self.executor.remove_node(node)
        host = next(n for n in self.nodes if n is not node)

        def destroy() -> None:
            host.destroy_timer(timer)
            self._destroy(node)
        timer = host.create_timer(KILL_GRACE_S, destroy)
        return node

    def respawn(self, name: str) -> bool:
        """The lifecycle manager's respawn hook: replace node ``name`` (an APDS node the
        manager manages) by a fresh one of its kind, with the old one's parameters, spun by
        this executor. The manager then configures it, loads its checkpoint and activates it.
        Late in a run this needs ``enable_late_joiners`` (docs/reliability.md)."""
        if name not in d.managed_names(d.vehicle_count(self.options)):
            return False
        spec = d.node(name)
        old = getattr(self, spec.attribute)
        if not late_joiners_enabled() and not self._warned:
            self._warned = True
            old.get_logger().warning(
                'respawning with Fast DDS intraprocess delivery on: late in a run the new '
                'node may hear nothing (see enable_late_joiners, docs/reliability.md)')
        values = {k: p.value for k, p in old.get_parameters_by_prefix('').items()
                  if k != 'use_sim_time'}
        values['join_settle'] = RESPAWN_JOIN_SETTLE_S
        if old in self.executor.get_nodes():         # lost without a crash: hung, say
            self.executor.remove_node(old)
        self._destroy(old)
        node = self._make(spec, values)
        setattr(self, spec.attribute, node)
        self.executor.add_node(node)
        self.respawned.append(name)
        return True

    @property
    def retired(self) -> list[Node]:
        """The nodes killed or replaced so far, in that order (their counters stay readable)."""
        return list(self._destroyed)

    def node(self, name: str) -> Node:
        """The APDS node called ``name`` now (a respawned node replaces the old object)."""
        return getattr(self, d.node(name).attribute)

    def _destroy(self, node: Node) -> None:
        if not any(n is node for n in self._destroyed):
            self._destroyed.append(node)
            destroy_node(node)

    def close(self) -> None:
        self.finish_recording()
        self.executor.shutdown(timeout_sec=1.0)
        for node in self.nodes:
            self._destroy(node)


def run_once(options: RunOptions, progress: Callable[[ApdsSystem], None] | None = None,
             domain_args: Sequence[str] = ()) -> dict | None:
    """One run in a fresh context; returns the simulator's results."""
    context = Context()
    rclpy.init(args=['apds', *options.ros_args(), *domain_args], context=context)
    system = None
    try:
        system = ApdsSystem(options, context)
        return system.run(progress)
    finally:
        if system is not None:
            system.close()
        rclpy.shutdown(context=context)


def parse_args(argv: Sequence[str] | None = None) -> argparse.Namespace:
    p = argparse.ArgumentParser(prog='apds_bringup', description=__doc__.split('\n\n')[0])
    p.add_argument('--mode', choices=c.MODES, default=c.LOCKSTEP,
                   help='lockstep: as fast as the graph answers, deterministic; '
                        'realtime: paced by --rtf')
    p.add_argument('--rtf', type=float, default=c.COURSE_REAL_TIME_FACTOR,
                   help='real-time factor (realtime mode)')
    p.add_argument('--scenario', default='', help='scenario YAML (default: Table 1)')
    p.add_argument('--algorithm', choices=c.ALGORITHMS, default='',
                   help="initial algorithm (default: the scenario's)")
    p.add_argument('--results', default='', help='write the simulator results JSON here')
    p.add_argument('--no-sim', action='store_true',
                   help='APDS nodes only, for an external simulator (bridge or ./apds sim)')
    p.add_argument('--executor', choices=c.EXECUTORS, default=c.EVENTS_EXECUTOR)
    p.add_argument('--params-file', action='append', default=[],
                   help='parameter YAML (repeatable; default config/apds.yaml, ecs_sim.yaml)')
    argv = list(sys.argv if argv is None else argv)
    return p.parse_args(rclpy.utilities.remove_ros_args(argv)[1:])


def main(argv: Sequence[str] | None = None) -> None:
    args = parse_args(argv)
    enable_late_joiners()          # before the first participant: respawns late in a run
    options = RunOptions(mode=args.mode, real_time_factor=args.rtf, scenario=args.scenario,
                         algorithm=args.algorithm, results_file=args.results,
                         with_sim=not args.no_sim, params_files=args.params_file,
                         executor=args.executor, timeout=float('inf'))
    try:
        results = run_once(options)
    except (KeyboardInterrupt, ExternalShutdownException):
        return
    if results is not None and args.results:
        print(f'results written to {os.path.abspath(args.results)}')


if __name__ == '__main__':
    main()
