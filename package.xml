<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>mpc_tracker</name>
  <version>0.1.0</version>
  <description>
    LTV-MPC path tracker for a car-like robot that tracks its GPS antenna point:
    a ROS-free control core (model, OSQP-based MPC, references, offline simulation)
    with thin rclpy nodes (controller, simulator, path publisher, recorder, replay).
  </description>
  <maintainer email="maintainers@mpc-tracker.dev">mpc_tracker maintainers</maintainer>
  <license>Apache-2.0</license>

  <!-- ROS interfaces used by the nodes. -->
  <exec_depend>rclpy</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>nav_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <!-- Drive-stack interfaces, optional at import (the nodes log when one is missing): from
       apt on a ROS machine; `make setup` builds them from interfaces/ where ROS comes from
       PyPI wheels. -->
  <exec_depend>ackermann_msgs</exec_depend>
  <exec_depend>tf2_msgs</exec_depend>
  <exec_depend>nav2_msgs</exec_depend>
  <exec_depend>map_msgs</exec_depend>
  <exec_depend>action_msgs</exec_depend>
  <!-- launch/*.py files installed into share/mpc_tracker/launch. -->
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>

  <!-- Python libraries, as rosdep keys from rosdistro's rosdep/python.yaml. mcap has no key
       of its own: mcap-ros2-support (a pip key) depends on it, and the bag code reads with
       both. osqp has no key: see README.md, "Dependencies". -->
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-rosbags-pip</exec_depend>
  <exec_depend>mcap-ros2-support</exec_depend>

  <!-- Tests: pytest, catkin_pkg for the package.xml checks, ruff for the lint test. -->
  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-pytest-timeout</test_depend>
  <test_depend>python3-catkin-pkg-modules</test_depend>
  <test_depend>python3-ruff-pip</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
