# SPDX-License-Identifier: Apache-2.0
"""Topic names, message types and QoS of a run, shared by the nodes, the recorder and bags.

Names are relative (``odom``, not ``/odom``) so namespaces and remapping work; ``~/`` names
are private to the publishing node. QoS is described as plain data so the ROS-free bag code
can write the same ``offered_qos_profiles`` that the nodes offer.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class QosSpec:
    """The QoS a topic is offered with (reliability, durability, history depth)."""

    reliable: bool = True
    transient_local: bool = False
    depth: int = 10


SENSOR = QosSpec(reliable=False, transient_local=False, depth=5)  # accepts any publisher
# Reliable reaches any subscriber. Depth 100, not 10: a reliable writer drops the samples a
# slow reader has not acknowledged once they fall out of its history, and a recorder busy
# writing a lockstep run (some 800 messages a second) fell 10 behind with both cores loaded:
# the bag then lacked commands and ground truth the run's metrics had. Depth costs only memory
# and plays no part in QoS matching.
COMMAND = QosSpec(reliable=True, transient_local=False, depth=100)
LATCHED = QosSpec(reliable=True, transient_local=True, depth=1)  # late joiners get it


@dataclass(frozen=True)
class TopicSpec:
    """One topic of a run."""

    name: str  # as the node uses it (relative or private)
    message_type: str  # ROS 2 type name, e.g. nav_msgs/msg/Odometry
    qos: QosSpec
    description: str


# Odometry is offered reliable, as robot_localization and Gazebo's drive plugins offer it: a
# reliable subscriber (Nav2's controller_server, a recorder that must not lose a step) matches
# it, and a best-effort one still does. The controller subscribes with SENSOR, which accepts a
# best-effort GPS driver too.
ODOMETRY = TopicSpec("odom", "nav_msgs/msg/Odometry", COMMAND,
                     "GPS antenna pose (frame map) and twist (frame gps_link)")
ODOMETRY_SUBSCRIPTION = SENSOR
COMMAND_VELOCITY = TopicSpec("cmd_vel", "geometry_msgs/msg/TwistStamped", COMMAND,
                             "linear.x = v (m/s, rear axle), angular.z = v tan(alpha) / L")
REFERENCE_PATH = TopicSpec("reference_path", "nav_msgs/msg/Path", LATCHED,
                           "antenna path; strictly increasing stamps make it a timed trajectory")
PREDICTED_PATH = TopicSpec("~/predicted_path", "nav_msgs/msg/Path", COMMAND,
                           "the MPC's predicted antenna positions")
REFERENCE_HORIZON = TopicSpec("~/reference_horizon", "nav_msgs/msg/Path", COMMAND,
                              "the reference the MPC tracked this step")
DIAGNOSTICS = TopicSpec("/diagnostics", "diagnostic_msgs/msg/DiagnosticArray", COMMAND,
                        "solver status and timing, tracking errors, steering angle")
GROUND_TRUTH = TopicSpec("~/ground_truth", "nav_msgs/msg/Odometry", COMMAND,
                         "noise-free antenna odometry from the simulator")
# Transient local with 20 s of history at 50 Hz: a recorder that discovers the controller a
# little late still gets the first steps.
STEPS = TopicSpec("~/steps", "diagnostic_msgs/msg/DiagnosticArray",
                  QosSpec(reliable=True, transient_local=True, depth=1000),
                  "what each control step decided on (odometry, clock, path): replay-check "
                  "reproduces any run from it")
CLOCK = TopicSpec("/clock", "rosgraph_msgs/msg/Clock", QosSpec(reliable=True, depth=1),
                  "simulated time in lockstep mode")

# Nav2's speed limit topic (its controller_server's default ``speed_limit_topic``), with the QoS
# its controller_server subscribes and its costmap SpeedFilter publishes: rclcpp::QoS(10),
# reliable, volatile, depth 10. Volatile: a limit published before the controller came is not
# received (the filter publishes on a change only).
SPEED_LIMIT = TopicSpec("speed_limit", "nav2_msgs/msg/SpeedLimit",
                        QosSpec(reliable=True, transient_local=False, depth=10),  # Nav2's QoS(10)
                        "the stack's speed limit: percent of speed_limit or m/s, 0 none")

# Nav2's local costmap (its controller_server's ``local_costmap/costmap``), with the QoS its
# costmap_2d publisher offers: rclcpp::QoS(1).transient_local().reliable().
COSTMAP = TopicSpec("local_costmap/costmap", "nav_msgs/msg/OccupancyGrid", LATCHED,
                    "the costmap the plan is checked against (use_costmap): 100 lethal, "
                    "-1 unknown")
# Nav2's costmap publisher sends the changed cells here between whole grids (reliable,
# transient_local, depth 1); subscribed volatile, which matches it and any other publisher.
COSTMAP_UPDATES = TopicSpec("local_costmap/costmap_updates", "map_msgs/msg/OccupancyGridUpdate",
                            QosSpec(reliable=True, depth=10),
                            "changed cells of the costmap (use_costmap)")

MAP_FRAME = "map"
ANTENNA_FRAME = "gps_link"

# Drive-stack interfaces (optional packages: ackermann_msgs, tf2_msgs).
ACKERMANN_COMMAND = TopicSpec("ackermann_cmd", "ackermann_msgs/msg/AckermannDriveStamped",
                              COMMAND, "steering angle and rear-axle speed with their rates "
                              "from the MPC's plan")
# tf2's own QoS: /tf reliable, volatile, depth 100; /tf_static latched, depth 1.
TF = TopicSpec("/tf", "tf2_msgs/msg/TFMessage", QosSpec(reliable=True, depth=100),
               "frame_id -> base_link of the simulated robot, every step")
TF_STATIC = TopicSpec("/tf_static", "tf2_msgs/msg/TFMessage", LATCHED,
                      "base_link -> gps_link (the antenna offset)")
# A listener keeps the latched message of every static broadcaster (tf2's listener: 100).
TF_STATIC_SUBSCRIPTION = QosSpec(reliable=True, transient_local=True, depth=100)
BASE_FRAME = "base_link"
