# SPDX-License-Identifier: Apache-2.0
"""ROS 2 nodes: thin rclpy shells over the core (controller, simulator, path_publisher).

Each node module has a ``main`` that setup.py installs as ``lib/mpc_tracker/<node>``, so
``ros2 run mpc_tracker <node>`` starts it. Importing this package imports no rclpy.
"""
