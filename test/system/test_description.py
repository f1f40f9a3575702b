"""The system is described once (apds_ros2/system/description.py) and every runner reads it:
the in-process bring-up's nodes, the one-process-per-node supervisor's command lines and the
launch file's Node actions are the description's nodes, in its order, with the manager
managing exactly the description's managed nodes."""

from __future__ import annotations

import importlib.util
import sys
import types
from pathlib import Path
from typing import Any

import pytest
import rclpy
from rclpy.context import Context

from apds_ros2 import constants as c
from apds_ros2.system import description as d
from apds_ros2.system.bringup import ApdsSystem, RunOptions
from apds_ros2.system.multiproc import ProcessOptions, commands

LAUNCH_FILE = Path(__file__).resolve().parents[2] / 'launch' / 'apds.launch.py'


@pytest.mark.unit
def test_the_description_names_every_node_once_from_the_constants() -> None:
    assert d.NAMES == (c.SIM_NODE, c.AGV_NODE, c.SS_FCFS_NODE, c.SS_EDF_NODE, c.DS_NODE,
                       c.MANAGER_NODE)
    assert d.MANAGED_NAMES == (c.AGV_NODE, c.SS_FCFS_NODE, c.SS_EDF_NODE, c.DS_NODE)
    assert len({n.script for n in d.NODES}) == len({n.attribute for n in d.NODES}) == 6
    setup = (Path(__file__).resolve().parents[2] / 'setup.py').read_text()
    for spec in d.NODES:
        assert f'{spec.script} = {spec.module}:main' in setup.replace('{PACKAGE}', 'apds_ros2')
    with pytest.raises(KeyError):
        d.node('nobody')


@pytest.mark.unit
def test_parameters_follow_the_options() -> None:
    o = ProcessOptions(mode=c.REALTIME, algorithm=c.EDF, agv_overrides={'controller': 'tracker'},
                       manager_overrides={'heartbeat_period': 0.2})
    assert d.parameters(d.AGV, o) == {'lockstep': False, 'controller': 'tracker'}
    assert d.parameters(d.DS, o, restart=True) == {
        'lockstep': False, 'join_settle': d.RESPAWN_JOIN_SETTLE_S}
    manager = d.parameters(d.MANAGER, o, restart=True, external_respawn=True)
    assert manager == {'lockstep': False, 'node_names': list(d.MANAGED_NAMES),
                       'heartbeat_period': 0.2, 'respawn': d.RESPAWN_EXTERNAL}
    sim = d.parameters(d.SIM, o, results_file='/r.json', extra_participants=('x',))
    assert sim['algorithm'] == c.EDF and sim['mode'] == c.REALTIME
    assert sim['results_file'] == '/r.json' and 'lockstep_participants' not in sim
    with pytest.raises(ValueError, match='mode'):
        RunOptions(mode='fast')
    with pytest.raises(ValueError, match='executor'):
        ProcessOptions(executor='multi')


def _stub_launch() -> dict[str, types.ModuleType]:
    """launch and launch_ros as far as the launch file uses them: every action records its
    arguments (these machines have no launch package)."""
    class Recorder:
        def __init__(self, *args: Any, **kwargs: Any) -> None:
            self.args, self.kwargs = args, kwargs
    names = {'launch': ['LaunchDescription'], 'launch.actions': ['DeclareLaunchArgument'],
             'launch.conditions': ['IfCondition'],
             'launch.substitutions': ['LaunchConfiguration', 'PathJoinSubstitution',
                                      'PythonExpression'],
             'launch_ros': [], 'launch_ros.actions': ['Node'],
             'launch_ros.substitutions': ['FindPackageShare']}
    modules = {}
    for module, classes in names.items():
        mod = types.ModuleType(module)
        for cls in classes:
            setattr(mod, cls, type(cls, (Recorder,), {}))
        modules[module] = mod
    return modules


def launch_nodes(monkeypatch: pytest.MonkeyPatch) -> list[Any]:
    for name, module in _stub_launch().items():
        monkeypatch.setitem(sys.modules, name, module)
    spec = importlib.util.spec_from_file_location('apds_launch', LAUNCH_FILE)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    description = module.generate_launch_description()
    return [a for a in description.args[0] if type(a).__name__ == 'Node']


@pytest.mark.graph
def test_all_three_runners_run_the_described_nodes(monkeypatch: pytest.MonkeyPatch) -> None:
    # The launch file.
    nodes = launch_nodes(monkeypatch)
    assert [n.kwargs['executable'] for n in nodes] == [s.script for s in d.NODES]
    assert [bool(n.kwargs.get('respawn')) for n in nodes] == [s.managed for s in d.NODES]
    manager = nodes[d.NODES.index(d.MANAGER)].kwargs['parameters'][-1]
    assert manager['node_names'] == list(d.MANAGED_NAMES) and 'algorithm' not in manager
    # The supervisor.
    cmds = commands(ProcessOptions(), '/tmp/r.json')
    assert [node for node, _ in cmds] == list(d.NAMES)
    for (node, argv), spec in zip(cmds, d.NODES, strict=True):
        assert any(part.endswith(spec.script) or spec.module in part for part in argv), node
    # The in-process runner: the same nodes, in the same order, and the manager manages the
    # managed ones.
    context = Context()
    rclpy.init(args=['test', *RunOptions().ros_args()], context=context)
    system = None
    try:
        system = ApdsSystem(RunOptions(), context)
        assert [n.get_name() for n in system.nodes] == list(d.NAMES)
        for spec in d.NODES:
            assert system.node(spec.name) is getattr(system, spec.attribute)
        assert (system.manager.get_parameter('node_names').value == list(d.MANAGED_NAMES))
        assert system.agv.get_parameter('lockstep').value is True
    finally:
        if system is not None:
            system.close()
        rclpy.shutdown(context=context)


@pytest.mark.unit
def test_the_simulator_waits_for_the_described_nodes() -> None:
    """The lockstep members a runner gives the simulator are the description's; the
    simulator's own default (a standalone ``ros2 run apds_ros2 ecs_sim``) and
    config/ecs_sim.yaml say the same, so none of the three can drift from the others."""
    import yaml

    from apds_ros2.ecs.config import DEFAULT_PARTICIPANTS
    lockstep = d.SystemOptions(mode=c.LOCKSTEP)
    assert d.parameters(d.SIM, lockstep)['lockstep_participants'] == list(d.LOCKSTEP_MEMBERS)
    assert 'lockstep_participants' not in d.parameters(d.SIM, d.SystemOptions(mode=c.REALTIME))
    assert tuple(DEFAULT_PARTICIPANTS) == d.LOCKSTEP_MEMBERS
    config = yaml.safe_load((d.config_dir() / 'ecs_sim.yaml').read_text())
    assert tuple(config[c.SIM_NODE]['ros__parameters']['lockstep_participants']) == \
        d.LOCKSTEP_MEMBERS
