cmake_minimum_required(VERSION 3.16)
project(hexapod_interfaces NONE)
# C/C++ are needed by the typesupport generators; enable them explicitly.
enable_language(C CXX)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(builtin_interfaces REQUIRED)
find_package(geometry_msgs REQUIRED)
find_package(std_msgs REQUIRED)
find_package(action_msgs REQUIRED)
find_package(trajectory_msgs REQUIRED)

file(GLOB _msg RELATIVE "${CMAKE_CURRENT_SOURCE_DIR}" CONFIGURE_DEPENDS "msg/*.msg")
file(GLOB _srv RELATIVE "${CMAKE_CURRENT_SOURCE_DIR}" CONFIGURE_DEPENDS "srv/*.srv")
file(GLOB _action RELATIVE "${CMAKE_CURRENT_SOURCE_DIR}" CONFIGURE_DEPENDS "action/*.action")

rosidl_generate_interfaces(${PROJECT_NAME}
  ${_msg} ${_srv} ${_action}
  DEPENDENCIES builtin_interfaces geometry_msgs std_msgs action_msgs trajectory_msgs
)

ament_export_dependencies(rosidl_default_runtime)
ament_package()
