cmake_minimum_required(VERSION 3.8)
project(apds_interfaces)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(builtin_interfaces REQUIRED)

# Alphabetical; each file opens with who publishes it and why (docs/interfaces.md).
rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/AgvCommand.msg"
  "msg/AgvState.msg"
  "msg/Availability.msg"
  "msg/DeliveryReport.msg"
  "msg/DeliveryStatus.msg"
  "msg/FleetState.msg"
  "msg/LockstepAck.msg"
  "msg/LockstepTick.msg"
  "msg/ManagedNodeEvent.msg"
  "msg/PackageQueue.msg"
  "msg/PackageRequest.msg"
  "msg/PickupRequest.msg"
  "msg/RunResults.msg"
  "msg/SchedulerState.msg"
  "msg/Selection.msg"
  "msg/SimEvent.msg"
  "srv/GetSchedulerState.srv"
  "srv/ManageNodes.srv"
  "srv/SetDeliveryStatus.srv"
  "srv/SetSchedulerState.srv"
  "srv/SubmitRequest.srv"
  DEPENDENCIES builtin_interfaces
)

ament_export_dependencies(rosidl_default_runtime)
ament_package()
