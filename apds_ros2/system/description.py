"""The one description of the system: which nodes it has, how each is started, in what order,
which the lifecycle manager manages, and how each node's parameters follow from a run's
options. The in-process runner (bringup.ApdsSystem), the one-process-per-node supervisor
(multiproc) and launch/apds.launch.py all read it, so a node added or renamed here is added
or renamed in all three.

ROS-free on import (the node classes are imported when asked for), so the launch file and the
command lines can read it cheaply.
"""

from __future__ import annotations

import importlib
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from apds_ros2 import constants as c

PACKAGE = 'apds_ros2'
RESPAWN_JOIN_SETTLE_S = 0.5    # a respawned node's join_settle (docs/reliability.md)
RESPAWN_EXTERNAL = 'external'  # the manager's respawn mode when a supervisor restarts nodes
PARAMETER_FILES = ('apds.yaml', 'ecs_sim.yaml', 'apds_recorder.yaml',   # in config/
                   'apds_live_view.yaml')


@dataclass(frozen=True)
class NodeSpec:
    """One node of the system."""

    name: str           # its ROS name (constants)
    script: str         # its console script (setup.py)
    module: str         # the module whose main() the script runs
    class_name: str     # its node class, in ``module``
    attribute: str      # ApdsSystem's attribute holding it
    managed: bool       # the lifecycle manager manages it: it may be killed and respawned

    def node_class(self) -> type:
        """The node class, imported now (importing it imports rclpy)."""
        return getattr(importlib.import_module(self.module), self.class_name)


SIM = NodeSpec(c.SIM_NODE, 'ecs_sim', 'apds_ros2.ecs.node', 'EcsSimNode', 'sim', False)
AGV = NodeSpec(c.AGV_NODE, 'agv_node', 'apds_ros2.agv.node', 'AgvNode', 'agv', True)
SS_FCFS = NodeSpec(c.SS_FCFS_NODE, 'ss_fcfs_node', 'apds_ros2.scheduler.fcfs_node',
                   'FcfsSchedulerNode', 'ss_fcfs', True)
SS_EDF = NodeSpec(c.SS_EDF_NODE, 'ss_edf_node', 'apds_ros2.scheduler.edf_node',
                  'EdfSchedulerNode', 'ss_edf', True)
DS = NodeSpec(c.DS_NODE, 'ds_node', 'apds_ros2.delivery.node', 'DeliveryNode', 'ds', True)
MANAGER = NodeSpec(c.MANAGER_NODE, 'lifecycle_manager', 'apds_ros2.manager.node',
                   'LifecycleManagerNode', 'manager', False)

# Bring-up order: the simulator first, so that it is there when the nodes join; the manager
# last, so that the nodes it manages are there when it starts bringing them up.
NODES: tuple[NodeSpec, ...] = (SIM, AGV, SS_FCFS, SS_EDF, DS, MANAGER)
# The recorder (apds_ros2/record): a node of the run only when its options ask for a bag
# (``record``); not managed, not a lockstep member (it must never hold a step back), and made
# before the others so that it hears the run from step 0.
RECORDER = NodeSpec(c.RECORDER_NODE, 'apds_recorder', 'apds_ros2.record.node', 'RecorderNode',
                    'recorder', False)
MANAGED: tuple[NodeSpec, ...] = tuple(n for n in NODES if n.managed)
MANAGED_NAMES: tuple[str, ...] = tuple(n.name for n in MANAGED)
NAMES: tuple[str, ...] = tuple(n.name for n in NODES)
# The lockstep barrier's members: every node but the simulator, which runs the barrier.
LOCKSTEP_MEMBERS: tuple[str, ...] = tuple(n.name for n in NODES if n is not SIM)
# Optional nodes: made only when a run's options ask for them (``optional``), never managed,
# never lockstep members.
LIVE_VIEW = NodeSpec(c.LIVE_VIEW_NODE, 'apds_live_view', 'apds_ros2.live.node', 'LiveViewNode',
                     'live_view', False)
OPTIONAL: tuple[NodeSpec, ...] = (LIVE_VIEW,)


def nodes(options: SystemOptions) -> tuple[NodeSpec, ...]:
    """The nodes of a run with ``options``, in bring-up order: the recorder first when the
    run is recorded, then ``NODES``."""
    return ((RECORDER,) if options.record else ()) + NODES


def node(name: str) -> NodeSpec:
    """The node called ``name``."""
    for spec in (*NODES, RECORDER, *OPTIONAL):
        if spec.name == name:
            return spec
    raise KeyError(f'no node {name!r} in the system; nodes: {NAMES}')


def config_dir() -> Path:
    """config/ of the source tree when run from it, else the installed share folder."""
    here = Path(__file__).resolve().parents[2] / 'config'
    if here.is_dir():
        return here
    from ament_index_python.packages import get_package_share_directory
    return Path(get_package_share_directory(PACKAGE)) / 'config'


@dataclass
class SystemOptions:
    """What every runner of the system is told; the command lines' run options."""

    mode: str = c.LOCKSTEP
    scenario: str = ''                 # '' = Table 1
    algorithm: str = ''                # '' = the scenario's
    real_time_factor: float = c.COURSE_REAL_TIME_FACTOR
    results_file: str = ''
    params_files: list[str] = field(default_factory=list)   # [] = config/apds.yaml, ecs_sim
    executor: str = c.EVENTS_EXECUTOR
    timeout: float = 600.0             # wall s before giving up on a run
    agv_overrides: dict[str, Any] = field(default_factory=dict)
    ds_overrides: dict[str, Any] = field(default_factory=dict)
    sim_overrides: dict[str, Any] = field(default_factory=dict)
    manager_overrides: dict[str, Any] = field(default_factory=dict)
    foxglove: bool = False             # the live view in Foxglove (realtime runs only)
    foxglove_host: str = ''            # '' = config/apds_live_view.yaml's
    foxglove_port: int = -1            # -1 = config/apds_live_view.yaml's; 0 = any free
    record: str = ''                   # the bag folder to record the run into; '' = none

    def __post_init__(self) -> None:
        if self.mode not in c.MODES:
            raise ValueError(f'mode must be one of {c.MODES}')
        if self.algorithm and self.algorithm not in c.ALGORITHMS:
            raise ValueError(f'algorithm must be one of {c.ALGORITHMS}')
        if self.executor not in c.EXECUTORS:
            raise ValueError(f'executor must be one of {c.EXECUTORS}')
        if self.foxglove and self.lockstep:
            raise ValueError('foxglove: the live view needs a realtime run')

    @property
    def lockstep(self) -> bool:
        return self.mode == c.LOCKSTEP

    def ros_args(self) -> list[str]:
        """``--ros-args`` with the parameter files that exist (every node reads them all)."""
        files = self.params_files or [str(config_dir() / name) for name in PARAMETER_FILES]
        args = ['--ros-args']
        for f in files:
            if Path(f).is_file():
                args += ['--params-file', f]
        return args


def optional(options: SystemOptions) -> tuple[NodeSpec, ...]:
    """The optional nodes a run with ``options`` has."""
    return (LIVE_VIEW,) if options.foxglove else ()


def parameters(spec: NodeSpec, options: SystemOptions, *, results_file: str | None = None,
               restart: bool = False, external_respawn: bool = False,
               extra_participants: tuple[str, ...] = ()) -> dict[str, Any]:
    """Node ``spec``'s parameter overrides for a run with ``options`` (on top of the files).

    ``results_file`` replaces the options' (a supervisor's temporary file); ``restart``: the
    node joins a run under way (it must hear its latched inputs before it joins the barrier);
    ``external_respawn``: a supervisor restarts lost nodes, the manager waits for them;
    ``extra_participants``: lockstep members beyond the APDS nodes (a supervisor timing kills).
    """
    if spec is SIM:
        values: dict[str, Any] = {
            'mode': options.mode, 'real_time_factor': float(options.real_time_factor),
            'scenario_file': options.scenario, 'algorithm': options.algorithm,
            'results_file': options.results_file if results_file is None else results_file,
            **options.sim_overrides}
        if options.lockstep:
            members = values.get('lockstep_participants', LOCKSTEP_MEMBERS)
            values['lockstep_participants'] = [*members, *extra_participants]
        return values
    if spec is RECORDER:
        return {'bag': options.record, 'run': run_json(options)}
    if spec is LIVE_VIEW:
        return {**({'host': options.foxglove_host} if options.foxglove_host else {}),
                **({'port': options.foxglove_port} if options.foxglove_port >= 0 else {})}
    values = {'lockstep': options.lockstep}
    if spec is AGV:
        values.update(options.agv_overrides)
    if spec is DS:
        values.update(options.ds_overrides)
    if spec is MANAGER:
        values['node_names'] = list(MANAGED_NAMES)
        values.update(options.manager_overrides)
        if external_respawn:
            values.setdefault('respawn', RESPAWN_EXTERNAL)
    if restart and spec.managed:
        values['join_settle'] = RESPAWN_JOIN_SETTLE_S
    return values


def run_json(options: SystemOptions) -> str:
    """What a report needs to compute the optimum beside a recorded run (the demo's
    OfflineOptions and the run's mode): the bag's ``apds.run`` (docs/recording.md)."""
    from apds_ros2.agv.controllers import SPEC
    from apds_ros2.agv.machine import AgvParams
    from apds_ros2.delivery.machine import DsParams
    return json.dumps({
        'mode': options.mode, 'scenario': options.scenario, 'algorithm': options.algorithm,
        'controller': options.agv_overrides.get('controller', SPEC),
        'turn_clock': options.agv_overrides.get('turn_clock', AgvParams.turn_clock),
        'direction_rule': options.ds_overrides.get('direction_rule', DsParams.direction_rule),
        'real_time_factor': float(options.real_time_factor)}, sort_keys=True)
