"""The layout's rules, checked on the source (README, "Layout"): what each folder may import,
pure cores free of ROS, nodes that never import each other, every ROS name in constants.py,
modules under 500 lines, and nothing of the test kit shipped in the package."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

pytestmark = pytest.mark.unit

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / 'apds_ros2'
MAX_LINES = 500
ROS = ('rclpy', 'apds_interfaces', 'std_msgs', 'std_srvs', 'lifecycle_msgs', 'rosgraph_msgs',
       'rcl_interfaces', 'builtin_interfaces', 'launch', 'launch_ros', 'ament_index_python')
# Pure cores: the machines, the world, the composition and the analysis run with no ROS.
PURE = ('package.py', 'algorithm.py', 'agv/machine.py', 'agv/tracker.py', 'agv/controllers.py',
        'scheduler/machine.py', 'scheduler/policies.py', 'delivery/machine.py',
        'ecs/world.py', 'ecs/scenario.py', 'track', 'system/composition.py',
        'system/offline.py', 'analysis/service.py', 'analysis/optimal.py',
        'grade/cases.py', 'grade/judging.py', 'grade/report.py', 'live/scene.py',
        'live/records.py', 'live/layout.py', 'replay', 'fleet', 'scheduler/fleet.py',
        'analysis/fleet_optimum.py', 'ecs/vehicle.py', 'ecs/records.py', 'ecs/fleet_judge.py')
# Who may import whom, by first folder under apds_ros2/ (a module at the root is its own
# name; 'folder.module' allows one module of a folder). A folder not named here may import
# the shared modules only.
SHARED = {'constants', 'qos', 'package', 'messages', 'node_support', 'lifecycle_node',
          'algorithm', 'lockstep', 'track', 'latency_trace', 'fleet'}
MAY_IMPORT = {
    'agv': SHARED,
    'scheduler': SHARED | {'delivery.machine'},   # the SS reads the DS's phase (recovery)
    'delivery': SHARED,
    'manager': SHARED,
    'ecs': SHARED,
    'lockstep': {'constants', 'qos'},
    'track': {'constants'},
    'fleet': {'constants', 'track'},   # the fleet's traffic rule: pure, read by AGV, DS, ECS
    'shim': SHARED | {'ecs'},
    'bridge': SHARED | {'ecs', 'shim', 'tools'},
    'analysis': SHARED | {'agv', 'scheduler', 'delivery', 'ecs', 'system'},
    'report': SHARED | {'analysis', 'ecs', 'system', 'agv', 'scheduler', 'delivery', 'manager'},
    'grade': SHARED | {'ecs', 'shim', 'system', 'report', 'tools.bench', 'tools.sim_endpoint'},
    'live': SHARED,     # the live view: its node, the Foxglove outlet, the pure scene
    'replay': SHARED | {'ecs'},   # a bag read back: the record's rounding, the scenarios
    'record': SHARED | {'report.graph'},   # the bag's graph, captured as the demo captures it
    'system': None,     # the runners compose everything
    'tools': None,      # the commands use everything
}


def modules() -> list[Path]:
    return sorted(p for p in PACKAGE.rglob('*.py') if '__pycache__' not in p.parts)


def rel(path: Path) -> str:
    return path.relative_to(PACKAGE).as_posix()


def imported(path: Path) -> set[str]:
    """The top-level names a module imports, absolute, e.g. 'rclpy', 'apds_ros2.ecs.world'."""
    out: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            out.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and not node.level:
            out.add(node.module)
            out.update(f'{node.module}.{alias.name}' for alias in node.names)
    return out


def folder(name: str) -> str:
    """'apds_ros2.ecs.world' -> 'ecs'; 'apds_ros2.constants' -> 'constants'."""
    return name.split('.')[1]


def test_no_module_over_500_lines():
    long = {rel(p): n for p in modules() if (n := len(p.read_text().splitlines())) > MAX_LINES}
    assert not long, f'modules over {MAX_LINES} lines: {long}'


@pytest.mark.parametrize('pure', PURE)
def test_pure_cores_import_no_ros(pure):
    paths = [PACKAGE / pure] if pure.endswith('.py') else sorted((PACKAGE / pure).glob('*.py'))
    for path in paths:
        if not path.exists():
            pytest.skip(f'{pure} does not exist')
        ros = {n for n in imported(path) if n.split('.')[0] in ROS}
        assert not ros, f'{rel(path)} is a pure core but imports {sorted(ros)}'
        impure = {n for n in imported(path) if n.startswith('apds_ros2.')
                  and any(n.startswith(f'apds_ros2.{x}') for x in ('messages', 'node_support',
                                                                     'qos', 'lockstep'))}
        assert not impure, f'{rel(path)} is a pure core but imports {sorted(impure)}'


def test_each_folder_imports_only_what_it_may():
    wrong = []
    for path in modules():
        parts = rel(path).split('/')
        if len(parts) == 1:
            continue            # the shared modules at the root
        own = parts[0]
        allowed = MAY_IMPORT.get(own, SHARED)
        if allowed is None:
            continue
        for name in imported(path):
            if not name.startswith('apds_ros2.') or name.count('.') < 1:
                continue
            other = folder(name)
            module = '.'.join(name.split('.')[1:3])
            if (other != own and other not in allowed and module not in allowed
                    and (PACKAGE / other).exists()):
                wrong.append(f'{rel(path)} imports {name}')
    assert not wrong, '\n'.join(sorted(set(wrong)))


def test_nodes_never_import_each_other():
    nodes = [p for p in modules() if p.name == 'node.py' or p.name.endswith('_node.py')]
    wrong = []
    for path in nodes:
        own = rel(path).split('/')[0]
        for name in imported(path):
            parts = name.split('.')
            if (len(parts) >= 3 and parts[0] == 'apds_ros2' and parts[1] != own
                    and (PACKAGE / parts[1]).is_dir()
                    and (parts[2] == 'node' or parts[2].endswith('_node'))):
                wrong.append(f'{rel(path)} imports {name}')
    assert not wrong, '\n'.join(wrong)


def test_every_ros_name_comes_from_constants():
    """No topic, service or client made with a name written in place: each comes from
    apds_ros2/constants.py (a ROS name written twice is a name that can drift)."""
    makers = {'create_publisher', 'create_lifecycle_publisher', 'create_subscription',
              'create_service', 'create_client'}
    wrong = []
    for path in modules():
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if (isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute)
                    and node.func.attr in makers and len(node.args) >= 2):
                name = node.args[1]
                if isinstance(name, ast.JoinedStr) or (
                        isinstance(name, ast.Constant) and isinstance(name.value, str)):
                    wrong.append(f'{rel(path)}:{node.lineno} {node.func.attr}('
                                 f'{ast.unparse(name)})')
    assert not wrong, '\n'.join(wrong)


def test_the_package_ships_no_test_harness():
    wrong = [rel(p) for p in modules() if any(n.split('.')[0] in ('kit', 'pytest', 'hypothesis')
                                               for n in imported(p))]
    assert not wrong, f'modules importing test code: {wrong}'
