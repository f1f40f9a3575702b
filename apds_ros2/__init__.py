"""APDS: an automated package delivery service on ROS 2 Jazzy (see README.md)."""
