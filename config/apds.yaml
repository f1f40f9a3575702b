# Parameters of the APDS nodes, in the standard `node: ros__parameters:` layout.
# Load with `--ros-args --params-file config/apds.yaml` (./apds and apds_bringup do).
# `lockstep` is set by whoever starts the system (./apds run --mode), not here.
agv:
  ros__parameters:
    epsilon_1: 7.0            # ft: a turn ends when |e| < epsilon_1
    epsilon_2: 10.0           # ft: a turn starts when |e| > epsilon_2
    straight_speed: 30.0      # ft/s in straight; ceiling of 30/(1+e^-(t-5)) in turns
    turn_rate: 0.19634954084936207   # rad/s = pi/16 in left and right
    turn_clock: state         # t in the turn speed: since entering the turn ('state') or 'run'
    turn_around_rate: 0.39269908169872414   # rad/s = pi/8 while turning in place
ss_fcfs:
  ros__parameters: {}
ss_edf:
  ros__parameters: {}
ds:
  ros__parameters:
    track_file: ''            # empty = the course track (apds_ros2/data/course_track.yaml)
    arrival_radius: 45.0      # ft = 4.5 * epsilon_2
    resend_after: 1.0         # s of sim time between /delivered reports until confirmed
    max_reports: 5
    # The way round to a house or back: by the expected time, the distance at `speed` plus a
    # turn-around (half a turn at `turn_around_rate`) when the AGV faces the other way. Both
    # are the AGV's own parameters of those names: keep them equal to the agv's above.
    direction_rule: expected_time   # or shorter_way: the distance only (the old rule)
    speed: 30.0                     # ft/s, the agv's straight_speed
    turn_around_rate: 0.39269908169872414   # rad/s = pi/8: a turn-around costs pi/rate = 8 s
apds_lifecycle_manager:
  ros__parameters:
    # node_names: given by whoever starts the system, from apds_ros2/system/description.py
    # (the SS activated first is the simulator's algorithm, heard on the latched /algorithm)
    autostart: true
    transition_timeout: 10.0  # wall s
    heartbeat_period: 1.0     # wall s
