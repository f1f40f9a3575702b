<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>apds_ros2</name>
  <version>0.1.0</version>
  <description>Automated package delivery service: AGV, scheduling (FCFS/EDF) and delivery state machines as lifecycle nodes, an ECS simulator that owns the clock, and a ros_shim-compatible bridge.</description>
  <maintainer email="maintainers@apds.example.org">APDS maintainers</maintainer>
  <license>Apache-2.0</license>

  <depend>rclpy</depend>
  <depend>std_msgs</depend>
  <depend>std_srvs</depend>
  <depend>lifecycle_msgs</depend>
  <depend>rosgraph_msgs</depend>
  <depend>apds_interfaces</depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
