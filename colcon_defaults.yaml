# Read by colcon (colcon-defaults) when run from this folder. The repository root is itself
# the ament_python package apds_ros2, and colcon stops crawling at a package, so the
# interfaces package below it is named here: plain `colcon build` builds both, in order.
build:
  base-paths: [".", "apds_interfaces"]
  symlink-install: true
test:
  base-paths: [".", "apds_interfaces"]
list:
  base-paths: [".", "apds_interfaces"]
graph:
  base-paths: [".", "apds_interfaces"]
