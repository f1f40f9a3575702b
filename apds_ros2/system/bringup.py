"""Bring up the whole APDS in one process: AGV, both SS nodes, DS and the lifecycle manager,
with the ECS simulator or without it (for an external one: the course simulator through the
bridge, or `./apds sim` in another process). One executor spins every node.

The same nodes run one per process through their console scripts (`ros2 run apds_ros2 ...`
on a full ROS install) or launch/apds.launch.py.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import rclpy
from rclpy.context import Context
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter

from apds_ros2 import constants as c
from apds_ros2.node_support import destroy_node

MODES = ('lockstep', 'realtime')
KILL_GRACE_S = 0.2          # ApdsSystem.kill: wall s between removing a node and destroying it
RESPAWN_JOIN_SETTLE_S = 0.5  # a respawned node's join_settle (docs/reliability.md)
EXECUTORS = ('single', 'events')


def config_dir() -> Path:
    """config/ of the source tree when run from it, else the installed share folder."""
    here = Path(__file__).resolve().parents[2] / 'config'
    if here.is_dir():
        return here
    from ament_index_python.packages import get_package_share_directory
    return Path(get_package_share_directory('apds_ros2')) / 'config'


@dataclass
class RunOptions:
    """How to run the system; every field is a command-line option of ./apds run."""

    mode: str = 'lockstep'
    scenario: str = ''                 # '' = Table 1
    algorithm: str = ''                # '' = the scenario's
    real_time_factor: float = 2.0
    results_file: str = ''
    with_sim: bool = True
    params_files: list[str] = field(default_factory=list)
    executor: str = 'events'
    timeout: float = 600.0             # wall s before giving up on a run
    respawn: bool = True               # the manager brings a lost APDS node back
    agv_overrides: dict[str, Any] = field(default_factory=dict)
    sim_overrides: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            raise ValueError(f'mode must be one of {MODES}')
        if self.algorithm and self.algorithm not in c.ALGORITHMS:
            raise ValueError(f'algorithm must be one of {c.ALGORITHMS}')
        if self.executor not in EXECUTORS:
            raise ValueError(f'executor must be one of {EXECUTORS}')

    def ros_args(self) -> list[str]:
        files = self.params_files or [str(config_dir() / 'apds.yaml'),
                                      str(config_dir() / 'ecs_sim.yaml')]
        args = ['--ros-args']
        for f in files:
            if Path(f).is_file():
                args += ['--params-file', f]
        return args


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


class ApdsSystem:
    """The nodes of one run, in one context, spun by one executor."""

    def __init__(self, options: RunOptions, context: Context | None = None) -> None:
        from apds_ros2.agv.node import AgvNode
        from apds_ros2.delivery.node import DeliveryNode
        from apds_ros2.manager.node import LifecycleManagerNode
        from apds_ros2.scheduler.edf_node import EdfSchedulerNode
        from apds_ros2.scheduler.fcfs_node import FcfsSchedulerNode

        self.options = options
        self.context = context
        lockstep = options.mode == 'lockstep'
        common = {'context': context} if context is not None else {}
        self.sim = None
        if options.with_sim:
            from apds_ros2.ecs.node import EcsSimNode
            sim_params = {'mode': options.mode, 'real_time_factor': options.real_time_factor,
                          'scenario_file': options.scenario, 'algorithm': options.algorithm,
                          'results_file': options.results_file, **options.sim_overrides}
            self.sim = EcsSimNode(parameter_overrides=_params(sim_params), **common)
        ls = _params({'lockstep': lockstep})
        manager_params = {'lockstep': lockstep}
        if options.algorithm:
            manager_params['algorithm'] = options.algorithm
        # The APDS nodes the manager manages: attribute, class, parameter overrides.
        self._kinds: dict[str, tuple[str, type[Node]]] = {
            c.AGV_NODE: ('agv', AgvNode), c.SS_FCFS_NODE: ('ss_fcfs', FcfsSchedulerNode),
            c.SS_EDF_NODE: ('ss_edf', EdfSchedulerNode), c.DS_NODE: ('ds', DeliveryNode)}
        self.agv = AgvNode(parameter_overrides=ls + _params(options.agv_overrides), **common)
        self.ss_fcfs = FcfsSchedulerNode(parameter_overrides=ls, **common)
        self.ss_edf = EdfSchedulerNode(parameter_overrides=ls, **common)
        self.ds = DeliveryNode(parameter_overrides=ls, **common)
        self._destroyed: list[Node] = []            # killed or replaced (ids are not unique)
        self.respawned: list[str] = []
        self._warned = False
        self.manager = LifecycleManagerNode(parameter_overrides=_params(manager_params),
                                            respawn=self.respawn if options.respawn else None,
                                            **common)
        if options.executor == 'events':
            from rclpy.experimental import EventsExecutor
            self.executor = EventsExecutor(context=context)
        else:
            self.executor = SingleThreadedExecutor(context=context)
        for node in self.nodes:
            self.executor.add_node(node)

    @property
    def nodes(self) -> list[Node]:
        apds = [self.agv, self.ss_fcfs, self.ss_edf, self.ds, self.manager]
        return ([self.sim] if self.sim is not None else []) + apds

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
        return self.sim.results() if self.sim is not None else None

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
        if name not in self._kinds:
            return False
        attr, kind = self._kinds[name]
        old = getattr(self, attr)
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
        common = {'context': self.context} if self.context is not None else {}
        node = kind(parameter_overrides=_params(values), **common)
        setattr(self, attr, node)
        self.executor.add_node(node)
        self.respawned.append(name)
        return True

    @property
    def retired(self) -> list[Node]:
        """The nodes killed or replaced so far, in that order (their counters stay readable)."""
        return list(self._destroyed)

    def node(self, name: str) -> Node:
        """The APDS node called ``name`` now (a respawned node replaces the old object)."""
        if name == c.MANAGER_NODE:
            return self.manager
        return getattr(self, self._kinds[name][0])

    def _destroy(self, node: Node) -> None:
        if not any(n is node for n in self._destroyed):
            self._destroyed.append(node)
            destroy_node(node)

    def close(self) -> None:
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
    p.add_argument('--mode', choices=MODES, default='lockstep',
                   help='lockstep: as fast as the graph answers, deterministic; '
                        'realtime: paced by --rtf')
    p.add_argument('--rtf', type=float, default=2.0, help='real-time factor (realtime mode)')
    p.add_argument('--scenario', default='', help='scenario YAML (default: Table 1)')
    p.add_argument('--algorithm', choices=c.ALGORITHMS, default='',
                   help="initial algorithm (default: the scenario's)")
    p.add_argument('--results', default='', help='write the simulator results JSON here')
    p.add_argument('--no-sim', action='store_true',
                   help='APDS nodes only, for an external simulator (bridge or ./apds sim)')
    p.add_argument('--executor', choices=EXECUTORS, default='events')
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
