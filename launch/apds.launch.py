"""Launch the APDS one node per process on a full ROS 2 Jazzy install.

    ros2 launch apds_ros2 apds.launch.py                 # with the ECS simulator, real time
    ros2 launch apds_ros2 apds.launch.py sim:=false      # for an external simulator
    ros2 launch apds_ros2 apds.launch.py mode:=lockstep  # deterministic, as fast as possible

The four managed APDS nodes are respawned when their process dies (launch's ``respawn``),
and the lifecycle manager, told so (``respawn: external``), waits for each, configures it,
restores its checkpoint and activates it (docs/reliability.md). These machines have no
`launch` package (it is not on PyPI); ``python -m apds_ros2.system.multiproc --respawn`` starts and
supervises the same processes without it.
"""

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.conditions import IfCondition
from launch.substitutions import LaunchConfiguration, PathJoinSubstitution, PythonExpression
from launch_ros.actions import Node
from launch_ros.substitutions import FindPackageShare

MANAGED = ('agv_node', 'ss_fcfs_node', 'ss_edf_node', 'ds_node')
RESPAWN_DELAY_S = 0.5      # between a process ending and its restart
JOIN_SETTLE_S = 0.5        # a (re)started node's wait before joining the lockstep barrier


def generate_launch_description() -> LaunchDescription:
    config = PathJoinSubstitution([FindPackageShare('apds_ros2'), 'config'])
    mode = LaunchConfiguration('mode')
    lockstep = {'lockstep': PythonExpression(["'", mode, "' == 'lockstep'"])}
    apds_params = [PathJoinSubstitution([config, 'apds.yaml']), lockstep]
    nodes = [Node(package='apds_ros2', executable=exe, output='screen', respawn=True,
                  respawn_delay=RESPAWN_DELAY_S,
                  parameters=[*apds_params, {'join_settle': JOIN_SETTLE_S}])
             for exe in MANAGED]
    nodes.append(Node(package='apds_ros2', executable='lifecycle_manager', output='screen',
                      parameters=[*apds_params, {'respawn': 'external'}]))
    sim = Node(package='apds_ros2', executable='ecs_sim', output='screen',
               condition=IfCondition(LaunchConfiguration('sim')),
               parameters=[PathJoinSubstitution([config, 'ecs_sim.yaml']), {'mode': mode}])
    return LaunchDescription([
        DeclareLaunchArgument('sim', default_value='true',
                              description='Start the ECS simulator too'),
        DeclareLaunchArgument('mode', default_value='realtime',
                              description="'realtime' (paced, 2x) or 'lockstep'"),
        sim, *nodes,
    ])
