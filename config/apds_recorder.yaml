# Parameters of the recorder node (apds_ros2.record.node, docs/recording.md).
# Use: apds_recorder --ros-args --params-file config/apds_recorder.yaml -p bag:=DIR
# `bag` and `run` are set by whoever starts the recording (./apds run --record DIR).
apds_recorder:
  ros__parameters:
    bag: ''                   # the bag folder to write; refused if it exists
    topics: []                # topics to record; empty = every topic with a publisher
    discovery_period: 0.1     # wall s between looks for new topics (ros2 bag: 100 ms)
    queue_limit: 50000        # messages waiting for the disk at most; beyond: recording stops
    run: '{}'                 # the run's options (JSON) for the bag's apds.run
