"""Launch the APDS one node per process on a full ROS 2 Jazzy install.

    ros2 launch apds_ros2 apds.launch.py                 # with the ECS simulator, real time
    ros2 launch apds_ros2 apds.launch.py sim:=false      # for an external simulator
    ros2 launch apds_ros2 apds.launch.py mode:=lockstep  # deterministic, as fast as possible

The nodes are the system description's (apds_ros2/system/description.py), in its order. The
managed APDS nodes are respawned when their process dies (launch's ``respawn``), and the
lifecycle manager, told so (``respawn: external``), waits for each, configures it, restores
its checkpoint and activates it (docs/reliability.md). These machines have no `launch`
package (it is not on PyPI); ``python -m apds_ros2.system.multiproc --respawn`` starts and
supervises the same processes without it.
"""

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.conditions import IfCondition
from launch.substitutions import LaunchConfiguration, PathJoinSubstitution, PythonExpression
from launch_ros.actions import Node
from launch_ros.substitutions import FindPackageShare

from apds_ros2 import constants as c
from apds_ros2.system import description as d

RESPAWN_DELAY_S = 0.5      # between a process ending and its restart


def generate_launch_description() -> LaunchDescription:
    config = PathJoinSubstitution([FindPackageShare(d.PACKAGE), 'config'])
    mode = LaunchConfiguration('mode')
    lockstep = {'lockstep': PythonExpression(["'", mode, "' == 'lockstep'"])}
    apds_params = [PathJoinSubstitution([config, 'apds.yaml']), lockstep]
    nodes = []
    for spec in d.NODES:
        if spec is d.SIM:
            nodes.append(Node(package=d.PACKAGE, executable=spec.script, output='screen',
                              condition=IfCondition(LaunchConfiguration('sim')),
                              parameters=[PathJoinSubstitution([config, 'ecs_sim.yaml']),
                                          {'mode': mode}]))
        elif spec.managed:
            # A (re)started node waits join_settle for its latched inputs before it joins.
            nodes.append(Node(package=d.PACKAGE, executable=spec.script, output='screen',
                              respawn=True, respawn_delay=RESPAWN_DELAY_S,
                              parameters=[*apds_params,
                                          {'join_settle': d.RESPAWN_JOIN_SETTLE_S}]))
        elif spec is d.MANAGER:
            nodes.append(Node(package=d.PACKAGE, executable=spec.script, output='screen',
                              parameters=[*apds_params,
                                          {'node_names': list(d.MANAGED_NAMES),
                                           'respawn': d.RESPAWN_EXTERNAL}]))
    return LaunchDescription([
        DeclareLaunchArgument('sim', default_value='true',
                              description='Start the ECS simulator too'),
        DeclareLaunchArgument('mode', default_value=c.REALTIME,
                              description="'realtime' (paced, 2x) or 'lockstep'"),
        *nodes,
    ])
