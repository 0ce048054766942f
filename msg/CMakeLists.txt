cmake_minimum_required(VERSION 3.8)
project(empower_msgs)

find_package(ament_cmake REQUIRED)
find_package(builtin_interfaces REQUIRED)
find_package(rosidl_default_generators REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/MsgHeader.msg"
  "msg/LayerShape.msg"
  "msg/GridMap.msg"
  "msg/EmpowermentMap.msg"
  "msg/TransitionBatch.msg"
  "msg/PolicyWeights.msg"
  "msg/PolicyRows.msg"
  "msg/EvalResult.msg"
  "msg/TrainStats.msg"
  DEPENDENCIES builtin_interfaces
)

ament_export_dependencies(rosidl_default_runtime)
ament_package()
