"""Every ROS name of the system in one place: topics, services, nodes.

Course topics keep the course's spelling (they are the ECS interface, and the ros_shim bridge
maps them one to one); the APDS's internal links live under /apds, the simulator's own
additions under /ecs. QoS per topic is chosen in ``apds_ros2.qos``.
"""

from typing import Final

# --- Course topics (ECS <-> APDS), as the course simulator names them ----------------------
REQUEST: Final = '/request'                 # PackageQueue, ECS -> APDS: the whole queue
ADD_REQUEST: Final = '/addRequest'          # PackageRequest, anyone -> ECS: a new package
PICKUP: Final = '/pickup'                   # PickupRequest, DS -> ECS
DELIVERED: Final = '/delivered'             # DeliveryReport, DS -> ECS
TIME: Final = '/time'                       # Float64 s, ECS -> APDS
X_POSITION: Final = '/AGVxPosition'         # Float64 ft, ECS -> APDS
Y_POSITION: Final = '/AGVyPosition'         # Float64 ft, ECS -> APDS
ANGLE_POSITION: Final = '/AGVanglePosition'  # Float64 rad, ECS -> APDS
ANGLE_POSITION_SPEC: Final = '/AVGanglePosition'  # the spec's spelling, published too
DISPLACEMENT: Final = '/displacement'       # Float64 ft, ECS -> APDS: e(t)
X_VELOCITY: Final = '/AGVxVelocity'         # Float64 ft/s, AGV -> ECS
Y_VELOCITY: Final = '/AGVyVelocity'         # Float64 ft/s, AGV -> ECS
ANGULAR_VELOCITY: Final = '/AGVangularVelocity'  # Float64 rad/s, AGV -> ECS
ALGORITHM: Final = '/algorithm'             # String FCFS|EDF, ECS -> APDS

# --- Internal APDS links ----------------------------------------------------------------
SELECTED: Final = '/apds/selected'          # Selection, SS -> DS
AVAILABLE: Final = '/apds/available'        # Availability, DS -> SS
CMD: Final = '/apds/cmd'                    # AgvCommand, DS -> AGV
AGV_STATE: Final = '/apds/agv/state'        # AgvState, AGV -> watchers
DS_STATE: Final = '/apds/ds/state'          # DeliveryStatus, DS -> watchers
SS_READY: Final = '/apds/ss/ready'          # LockstepAck, SS -> manager: done with the step
                                            # in which /algorithm changed (lockstep switch)
APDS_EVENTS: Final = '/apds/events'         # SimEvent, APDS -> anyone: inputs refused, why
LIFECYCLE_EVENTS: Final = '/apds/lifecycle/events'  # ManagedNodeEvent, manager -> supervisors

# --- Simulator additions ------------------------------------------------------------------
CLOCK: Final = '/clock'                     # rosgraph_msgs/Clock, ECS -> use_sim_time nodes
EVENTS: Final = '/ecs/events'               # SimEvent, ECS -> anyone
RESULTS: Final = '/ecs/results'             # RunResults, ECS -> recorders, reports: the record
FLEET_STATE: Final = '/ecs/fleet'           # FleetState, ECS -> every AGV of a fleet: all poses
TICK: Final = '/ecs/tick'                   # LockstepTick, ECS -> lockstep participants
ACK: Final = '/ecs/ack'                     # LockstepAck, participants -> ECS
SUBMIT_REQUEST: Final = '/ecs/submit_request'  # SubmitRequest service, anyone -> ECS
ADD_RANDOM: Final = '/ecs/add_random'          # std_srvs/Trigger: the Add to Q button
SET_EDF: Final = '/ecs/set_edf'                # std_srvs/Trigger: the Set EDF button
SET_FCFS: Final = '/ecs/set_fcfs'              # std_srvs/Trigger: the Set FIFO button

# --- Algorithms ---------------------------------------------------------------------------
FCFS: Final = 'FCFS'
EDF: Final = 'EDF'
ALGORITHMS: Final = (FCFS, EDF)

# --- How a run is run: the choices every runner and command line offers ------------------
LOCKSTEP: Final = 'lockstep'                # as fast as the graph answers, deterministic
REALTIME: Final = 'realtime'                # paced at a real-time factor
MODES: Final = (LOCKSTEP, REALTIME)
EVENTS_EXECUTOR: Final = 'events'           # rclpy.experimental.EventsExecutor (default)
SINGLE_EXECUTOR: Final = 'single'           # rclpy SingleThreadedExecutor
EXECUTORS: Final = (EVENTS_EXECUTOR, SINGLE_EXECUTOR)

# --- Nodes --------------------------------------------------------------------------------
AGV_NODE: Final = 'agv'
SS_FCFS_NODE: Final = 'ss_fcfs'
SS_EDF_NODE: Final = 'ss_edf'
SS_NODE_FOR: Final = {FCFS: SS_FCFS_NODE, EDF: SS_EDF_NODE}
DS_NODE: Final = 'ds'
MANAGER_NODE: Final = 'apds_lifecycle_manager'
SIM_NODE: Final = 'ecs_sim'
BRIDGE_NODE: Final = 'ros_shim_bridge'
LIVE_VIEW_NODE: Final = 'apds_live_view'   # optional: the Foxglove live view (--foxglove)
RECORDER_NODE: Final = 'apds_recorder'      # writes the run's bag (apds_ros2/record)

# --- Services (relative names resolve under the node) -------------------------------------
SS_GET_STATE: Final = '~/get_state_snapshot'   # GetSchedulerState
SS_SET_STATE: Final = '~/load_state_snapshot'  # SetSchedulerState
MANAGE_NODES: Final = '~/manage_nodes'         # ManageNodes
IS_ACTIVE: Final = '~/is_active'               # std_srvs/Trigger
SS_CHECKPOINT: Final = '~/checkpoint'          # SchedulerState topic, latched: the active
                                               # SS's state, kept by the manager for recovery
DS_LOAD_CHECKPOINT: Final = '~/load_checkpoint'  # SetDeliveryStatus: restore a restarted DS
LIFECYCLE_CHANGE_STATE: Final = '~/change_state'  # lifecycle_msgs ChangeState (every node)
LIFECYCLE_GET_STATE: Final = '~/get_state'        # lifecycle_msgs GetState (every node)
LIFECYCLE_TRANSITION_EVENT: Final = '~/transition_event'  # lifecycle_msgs TransitionEvent


# --- A fleet (docs/fleet.md): vehicle k's own topics under the namespace /agv<k> ---------------
VEHICLE_NAMESPACE: Final = 'agv'            # + k: ROS names may not start with a digit
VEHICLE_TOPICS: Final = (X_POSITION, Y_POSITION, ANGLE_POSITION, ANGLE_POSITION_SPEC,
                         DISPLACEMENT, X_VELOCITY, Y_VELOCITY, ANGULAR_VELOCITY, CMD,
                         AGV_STATE, DS_STATE)   # the others (/request, /pickup, ...) are shared


def vehicle_namespace(k: int) -> str:
    """The ROS namespace of a fleet's vehicle ``k`` (1..N): /agv<k>."""
    return f'/{VEHICLE_NAMESPACE}{k}'


def for_vehicle(topic: str, k: int) -> str:
    """Vehicle ``k``'s name of a per-vehicle topic (``VEHICLE_TOPICS``); ``k`` 0: the course's
    one AGV, whose topics keep the course's names."""
    return topic if not k else vehicle_namespace(k) + topic


def vehicle_node(node: str, k: int) -> str:
    """The name the manager and the lockstep barrier know vehicle ``k``'s node ``node`` by
    (agv2/ds); ``k`` 0: the node's own name."""
    return node if not k else f'{VEHICLE_NAMESPACE}{k}/{node}'


def under(node: str, name: str) -> str:
    """The absolute name ``/<node>/<name>`` a node's relative ``~/name`` resolves to, for
    another node to reach it (no namespaces are used in the APDS)."""
    if not name.startswith('~/'):
        raise ValueError(f'{name!r} is not a node-relative name (~/...)')
    return f'/{node}/{name[2:]}'


# --- Course numbers (spec) ----------------------------------------------------------------
EPSILON_1_FT: Final = 7.0
EPSILON_2_FT: Final = 10.0
ARRIVAL_RADIUS_FT: Final = 4.5 * EPSILON_2_FT   # 45 ft: "at" a house or the station
STRAIGHT_SPEED_FTPS: Final = 30.0
TURN_RATE_RADPS: Final = 3.141592653589793 / 16.0
CONTROL_PERIOD_S: Final = 0.1                    # one /time reading = 0.1 s of sim time
COURSE_REAL_TIME_FACTOR: Final = 2.0

# --- ros_shim: the course's HTTP protocol (apds_ros2/shim, apds_ros2/bridge) ---------------
SHIM_NODE: Final = 'ros_shim_server'       # the simulator's HTTP endpoint and web page
SHIM_HOST: Final = '127.0.0.1'             # bind address: this machine only, unless asked
SHIM_PORT: Final = 3000                    # where course programs look for the simulator
SHIM_URL: Final = 'http://localhost:3000'  # the bridge's default simulator
RESET: Final = '/ecs/reset'                # std_srvs/Trigger: the Reset button
SECOND_DOMAIN_OFFSET: Final = 100          # tests needing a 2nd DDS domain use ROS_DOMAIN_ID+100

# --- The live view in Foxglove (apds_ros2/live, docs/foxglove.md) ----------------------------
LIVE_VIEW_HOST: Final = '127.0.0.1'        # bind address: this machine only, unless asked
LIVE_VIEW_PORT: Final = 8765               # Foxglove's default WebSocket port
# Its Foxglove channels (WebSocket topics, not ROS topics; the layout file names them).
LIVE_SCENE: Final = '/live/scene'          # foxglove.SceneUpdate: track, places, AGV, path
LIVE_TF: Final = '/live/tf'                # foxglove.FrameTransform: course -> agv
LIVE_POSE: Final = '/live/pose'            # JSON {t, x, y, theta, e}: the course's units
LIVE_DISPLACEMENT: Final = '/live/displacement'   # JSON e(t) with the eps1/eps2 bands
LIVE_VELOCITY: Final = '/live/velocity'    # JSON: the commanded velocities
LIVE_QUEUE: Final = '/live/queue'          # JSON: the package queue
LIVE_EVENTS: Final = '/live/events'        # foxglove.Log: the simulator's events
LIVE_ALGORITHM: Final = '/live/algorithm'  # JSON: FCFS | EDF
LIVE_APDS: Final = '/live/apds'            # JSON: the AGV's state and the DS's phase
