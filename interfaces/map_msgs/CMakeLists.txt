# Upstream: github.com/ros-planning/navigation_msgs, tag 2.4.0, map_msgs. Reduced to
# msg/OccupancyGridUpdate.msg, what Nav2's costmap publisher sends on <costmap>_updates (the
# other messages and the services, with their nav_msgs/sensor_msgs dependencies, are not used
# here); the linter tests are left out.
cmake_minimum_required(VERSION 3.5)

project(map_msgs)

# Default to C++17
if(NOT CMAKE_CXX_STANDARD)
  set(CMAKE_CXX_STANDARD 17)
  set(CMAKE_CXX_STANDARD_REQUIRED ON)
endif()
if(CMAKE_COMPILER_IS_GNUCXX OR CMAKE_CXX_COMPILER_ID MATCHES "Clang")
  add_compile_options(-Wall -Wextra -Wpedantic)
endif()

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)

find_package(std_msgs REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/OccupancyGridUpdate.msg"
  DEPENDENCIES std_msgs
)

ament_export_dependencies(rosidl_default_runtime)

ament_package()
