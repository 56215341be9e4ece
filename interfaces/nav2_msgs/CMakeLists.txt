# Upstream: github.com/ros-navigation/navigation2, tag 1.3.13, nav2_msgs. Reduced to
# action/FollowPath.action and msg/SpeedLimit.msg (Nav2's controller_server interfaces), which
# need only packages the ROS wheels have: geographic_msgs and nav2_common's nav2_package() are
# not needed for them.
cmake_minimum_required(VERSION 3.5)
project(nav2_msgs)

find_package(ament_cmake REQUIRED)
find_package(builtin_interfaces REQUIRED)
find_package(nav_msgs REQUIRED)
find_package(geometry_msgs REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(std_msgs REQUIRED)
find_package(action_msgs REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/SpeedLimit.msg"
  "action/FollowPath.action"
  DEPENDENCIES builtin_interfaces geometry_msgs std_msgs action_msgs nav_msgs
)

ament_export_dependencies(rosidl_default_runtime)

ament_package()
