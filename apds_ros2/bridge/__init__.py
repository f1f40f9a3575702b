"""The ros_shim bridge: the project's APDS (ROS 2) drives a course simulator (HTTP)."""
