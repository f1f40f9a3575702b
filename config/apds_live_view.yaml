# Parameters of the live view node (apds_ros2.live.node, docs/foxglove.md): the Foxglove
# WebSocket server of `--foxglove` (./apds run, sim, demo; realtime mode only).
# The values here are the node's defaults; test/live/test_live_units.py keeps the two in step.
apds_live_view:
  ros__parameters:
    host: 127.0.0.1           # this machine only; 0.0.0.0 opens it to the network
    port: 8765                # Foxglove's default; 0 = any free port
    track_file: ''            # '' = the course track, apds_ros2/data/course_track.yaml
    epsilon_1: 7.0            # ft: keep equal to the agv's (config/apds.yaml): the e(t) bands
    epsilon_2: 10.0           # ft
    arrival_radius: 45.0      # ft: the circle drawn around the pickup station
