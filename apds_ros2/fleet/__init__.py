"""The fleet (issue 16, docs/fleet.md): N AGVs on the one road. Pure rules here; the ROS side
is the system description's (apds_ros2/system/description.py) per-vehicle nodes."""
