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
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from apds_ros2 import constants as c

PACKAGE = 'apds_ros2'
FLEET_CONTROLLER = 'tracker'   # a fleet's AGVs' controller unless told (docs/fleet.md)
MAX_VEHICLES = 32             # ecs/world.py's bound (the road holds fewer: fleet/traffic.py)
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
    vehicle: int = 0    # a fleet vehicle's node (in namespace /agv<k>); 0: not one

    @property
    def namespace(self) -> str:
        """Its ROS namespace: a fleet vehicle's, else none."""
        return c.vehicle_namespace(self.vehicle) if self.vehicle else ''

    @property
    def full_name(self) -> str:
        """The name the manager, the barrier and ``node`` know it by (agv2/ds)."""
        return c.vehicle_node(self.name, self.vehicle)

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


VEHICLE_NODES: tuple[NodeSpec, ...] = (AGV, DS)     # a fleet has one of each per vehicle


def for_vehicle(spec: NodeSpec, k: int) -> NodeSpec:
    """Vehicle ``k``'s copy of a per-vehicle node (``VEHICLE_NODES``)."""
    return replace(spec, vehicle=k, attribute=f'{spec.attribute}{k}')


def fleet_nodes(vehicles: int) -> tuple[NodeSpec, ...]:
    """``NODES`` for ``vehicles`` vehicles, in bring-up order: one vehicle is ``NODES`` as
    they are (the course's names, no namespace); a fleet has every vehicle's AGV where the AGV
    is and every vehicle's DS where the DS is (docs/fleet.md)."""
    if vehicles <= 1:
        return NODES
    out: list[NodeSpec] = []
    for spec in NODES:
        if spec in VEHICLE_NODES:
            out += [for_vehicle(spec, k) for k in range(1, vehicles + 1)]
        else:
            out.append(spec)
    return tuple(out)


def vehicle_count(options: SystemOptions) -> int:
    """How many vehicles a run with ``options`` has: its ``vehicles``, or its scenario's."""
    if options.vehicles:
        return options.vehicles
    from apds_ros2.ecs.scenario import find_scenario, load_scenario
    return load_scenario(find_scenario(options.scenario)).vehicles


def nodes(options: SystemOptions) -> tuple[NodeSpec, ...]:
    """The nodes of a run with ``options``, in bring-up order: the recorder first when the
    run is recorded, then ``NODES`` (a fleet's: ``fleet_nodes``)."""
    return ((RECORDER,) if options.record else ()) + fleet_nodes(vehicle_count(options))


def managed_names(vehicles: int) -> tuple[str, ...]:
    """The names the manager manages, in bring-up order, for ``vehicles`` vehicles."""
    return tuple(n.full_name for n in fleet_nodes(vehicles) if n.managed)


def lockstep_members(vehicles: int) -> tuple[str, ...]:
    """The lockstep barrier's members for ``vehicles`` vehicles: every node but the sim."""
    return tuple(n.full_name for n in fleet_nodes(vehicles) if n is not SIM)


def node(name: str) -> NodeSpec:
    """The node called ``name`` (a fleet vehicle's: agv2/ds)."""
    for spec in (*NODES, RECORDER, *OPTIONAL):
        if spec.name == name:
            return spec
    head, _, base = name.partition('/')
    if base and head.startswith(c.VEHICLE_NAMESPACE) and head[len(c.VEHICLE_NAMESPACE):].isdigit():
        for spec in VEHICLE_NODES:
            if spec.name == base:
                return for_vehicle(spec, int(head[len(c.VEHICLE_NAMESPACE):]))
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
    vehicles: int = 0                  # 0 = the scenario's (1 unless it says: docs/fleet.md)

    def __post_init__(self) -> None:
        if self.mode not in c.MODES:
            raise ValueError(f'mode must be one of {c.MODES}')
        if self.algorithm and self.algorithm not in c.ALGORITHMS:
            raise ValueError(f'algorithm must be one of {c.ALGORITHMS}')
        if self.executor not in c.EXECUTORS:
            raise ValueError(f'executor must be one of {c.EXECUTORS}')
        if self.foxglove and self.lockstep:
            raise ValueError('foxglove: the live view needs a realtime run')
        if not (isinstance(self.vehicles, int) and 0 <= self.vehicles <= MAX_VEHICLES):
            raise ValueError(f'vehicles must be an integer from 1 to {MAX_VEHICLES}')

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
    n = vehicle_count(options)
    if spec is SIM:
        values: dict[str, Any] = {
            'mode': options.mode, 'real_time_factor': float(options.real_time_factor),
            'scenario_file': options.scenario, 'algorithm': options.algorithm,
            'results_file': options.results_file if results_file is None else results_file,
            **({'vehicles': options.vehicles} if options.vehicles else {}),
            **options.sim_overrides}
        if options.lockstep:
            members = values.get('lockstep_participants', lockstep_members(n))
            values['lockstep_participants'] = [*members, *extra_participants]
        return values
    if spec is RECORDER:
        return {'bag': options.record, 'run': run_json(options)}
    if spec is LIVE_VIEW:
        return {**({'host': options.foxglove_host} if options.foxglove_host else {}),
                **({'port': options.foxglove_port} if options.foxglove_port >= 0 else {})}
    values = {'lockstep': options.lockstep}
    if spec.vehicle:
        values.update({'vehicle': spec.vehicle, 'vehicles': n})
    if spec.name == AGV.name:
        if spec.vehicle:       # a fleet's AGVs track the centreline (docs/fleet.md)
            values['controller'] = FLEET_CONTROLLER
        values.update(options.agv_overrides)
    if spec.name == DS.name:
        values.update(options.ds_overrides)
        if spec.vehicle:       # a fleet drives one way round, whatever one AGV would choose
            values['direction_rule'] = 'one_way'
    if spec in (SS_FCFS, SS_EDF) and n > 1:
        values['vehicles'] = n
    if spec is MANAGER:
        values['node_names'] = list(managed_names(n))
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
        'controller': options.agv_overrides.get(
            'controller', FLEET_CONTROLLER if vehicle_count(options) > 1 else SPEC),
        'turn_clock': options.agv_overrides.get('turn_clock', AgvParams.turn_clock),
        'direction_rule': options.ds_overrides.get('direction_rule', DsParams.direction_rule),
        'real_time_factor': float(options.real_time_factor)}, sort_keys=True)
