# Parameters of the ECS simulator node (apds_ros2.ecs.node, docs/simulator.md).
# Use: ecs_sim --ros-args --params-file config/ecs_sim.yaml
# The values here are the node's defaults (apds_ros2/ecs/config.py PARAMETERS);
# test/ecs/test_ecs_node.py and test/system/test_description.py keep the two in step.
ecs_sim:
  ros__parameters:
    track_file: ''            # '' = the course track, apds_ros2/data/course_track.yaml
    scenario_file: ''         # '' = Table 1; a shipped name (one_per_house, ...) or a file
    algorithm: ''             # FCFS | EDF | '' = the scenario's
    mode: lockstep            # lockstep | realtime
    real_time_factor: 2.0     # realtime: sim seconds per wall second (the course: 2.0)
    step: 0.1                 # sim seconds per control step (one /time message)
    physics_substeps: 10      # integration substeps per control step
    request_period: 1.0       # sim seconds between periodic /request messages
    off_track_limit: 20.0     # ft, |e| beyond it is an off-track event (2 * epsilon_2)
    lost_limit: 0.0           # ft, |e| beyond it: lost, the run ends; 0 = out of reach of
                              # every place (docs/simulator.md: 49.4 ft on the course track)
    lockstep_participants: [agv, ss_fcfs, ss_edf, ds, apds_lifecycle_manager]
    lockstep_ack_timeout: 10.0  # wall seconds before a silent member is dropped
    results_file: ''          # '' = write none
    stop_at_end: true
    seed: 0                   # the Add to Q generator's seed
    vehicles: 0               # a fleet's vehicles (docs/fleet.md); 0 = the scenario's (1)
    safety_distance: 20.0     # ft: a fleet's vehicles closer than this: a safety violation
    stall_after: 60.0         # s: a fleet with work and no progress this long is stalled
