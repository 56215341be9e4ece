# SPDX-License-Identifier: Apache-2.0
"""One parameter schema for the nodes, the offline command and the YAML files.

Every tunable number is declared once here with its type, default, range and description.
Nodes declare ROS parameters from it, the CLI validates ``--params`` files against it, and
ROS 2 parameter files (``/**: ros__parameters: ...``) are read with :func:`load_parameter_file`;
:func:`ros_value` writes a value for a node's ``-p name:=value`` command line.
"""

from __future__ import annotations

import difflib
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

ParameterValue = bool | int | float | str | list[float]


class ParameterError(ValueError):
    """A parameter value, name or file that cannot be used; the message says why."""


# The top of every cost weight's range and of the MPC's per-step rate weights: a bound on
# the numbers OSQP's cost is given, whatever the parameters.
WEIGHT_LIMIT = 1e6


@dataclass(frozen=True)
class ParamSpec:
    """Declaration of one parameter."""

    name: str
    default: ParameterValue
    description: str
    minimum: float | None = None
    maximum: float | None = None
    choices: tuple[str, ...] = ()
    length: int | None = None  # for float arrays
    nodes: tuple[str, ...] = ("controller",)
    read_only: bool = False
    # A check of the whole (validated) value: the problem in a few words, "" when none.
    check: Callable[[Any], str] | None = None

    @property
    def takes_bool(self) -> bool:
        """A choice of ``auto``/``true``/``false``: YAML's and ROS's true/false read as those."""
        return {"true", "false"} <= set(self.choices)

    @property
    def kind(self) -> type:
        """Python type of the value: bool, int, float, str or list (of floats)."""
        return type(self.default)

    def validate(self, value: Any) -> ParameterValue:
        """Return ``value`` coerced to this parameter's type, or raise ParameterError."""
        kind = self.kind
        if kind is list:
            numbers = self._validate_array(value)
            problem = self.check(numbers) if self.check is not None else ""
            if problem:
                raise ParameterError(f"{self.name}: {problem}")
            return numbers
        if kind is bool:
            if not isinstance(value, bool):
                raise ParameterError(f"{self.name}: expected true/false, got {value!r}")
            return value
        if kind is str:
            if isinstance(value, bool) and self.takes_bool:
                value = "true" if value else "false"
            if not isinstance(value, str):
                raise ParameterError(f"{self.name}: expected a string, got {value!r}")
            if self.choices and value not in self.choices:
                raise ParameterError(
                    f"{self.name}: {value!r} is not one of {', '.join(self.choices)}"
                )
            return value
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ParameterError(f"{self.name}: expected a number, got {value!r}")
        if kind is int:
            if float(value) != int(value):
                raise ParameterError(f"{self.name}: expected an integer, got {value!r}")
            value = int(value)
        else:
            value = float(value)
        self._check_range(value)
        return value

    def _validate_array(self, value: Any) -> list[float]:
        if not isinstance(value, list | tuple):
            raise ParameterError(f"{self.name}: expected a list of numbers, got {value!r}")
        if self.length is not None and len(value) != self.length:
            raise ParameterError(
                f"{self.name}: expected {self.length} numbers, got {len(value)}"
            )
        numbers = []
        for item in value:
            if isinstance(item, bool) or not isinstance(item, int | float):
                raise ParameterError(f"{self.name}: {item!r} is not a number")
            self._check_range(float(item))
            numbers.append(float(item))
        return numbers

    def _check_range(self, number: float) -> None:
        if not math.isfinite(number):
            raise ParameterError(f"{self.name}: {number!r} is not finite")
        if self.minimum is not None and number < self.minimum:
            raise ParameterError(f"{self.name}: {number} is below the minimum {self.minimum}")
        if self.maximum is not None and number > self.maximum:
            raise ParameterError(f"{self.name}: {number} is above the maximum {self.maximum}")


def _segments_cross(p: tuple[float, float], q: tuple[float, float], r: tuple[float, float],
                    s: tuple[float, float]) -> bool:
    """Whether segments pq and rs share a point (touching and collinear overlap included)."""
    def side(a: tuple[float, float], b: tuple[float, float], c: tuple[float, float]) -> float:
        return (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0])

    def within(a: tuple[float, float], b: tuple[float, float], c: tuple[float, float]) -> bool:
        return (min(a[0], b[0]) <= c[0] <= max(a[0], b[0])
                and min(a[1], b[1]) <= c[1] <= max(a[1], b[1]))

    d1, d2, d3, d4 = side(r, s, p), side(r, s, q), side(p, q, r), side(p, q, s)
    if ((d1 > 0) != (d2 > 0) and d1 != 0 and d2 != 0
            and (d3 > 0) != (d4 > 0) and d3 != 0 and d4 != 0):
        return True
    return ((d1 == 0 and within(r, s, p)) or (d2 == 0 and within(r, s, q))
            or (d3 == 0 and within(p, q, r)) or (d4 == 0 and within(p, q, s)))


def polygon_problem(numbers: list[float]) -> str:
    """What makes a flat [x1, y1, x2, y2, ...] list no simple polygon; "" for none or a good one.

    An empty list is "not given" (the car's rectangle is used). Otherwise at least three
    points, no repeated point, no two edges crossing or touching except neighbours at their
    shared corner (a simple segment test, O(n^2) for the few corners of a footprint), and an
    area: a self-intersecting footprint has no inside to check the costmap against.
    """
    if not numbers:
        return ""
    if len(numbers) % 2:
        return f"{len(numbers)} numbers are no list of x, y pairs"
    points = list(zip(numbers[0::2], numbers[1::2], strict=True))
    count = len(points)
    if count < 3:
        return f"{count} points are no polygon (at least 3 needed)"
    edges = [(points[i], points[(i + 1) % count]) for i in range(count)]
    for i, (start, end) in enumerate(edges):
        if start == end:
            return f"points {i + 1} and {(i + 1) % count + 1} are the same"
        after = edges[(i + 1) % count][1]  # an edge folding back along this one: a spike
        ux, uy, vx, vy = end[0] - start[0], end[1] - start[1], after[0] - end[0], after[1] - end[1]
        if ux * vy - uy * vx == 0.0 and ux * vx + uy * vy < 0.0:
            return f"edges {i + 1} and {(i + 1) % count + 1} fold back on each other"
    for i in range(count):
        for j in range(i + 2, count):
            if i == 0 and j == count - 1:
                continue  # neighbours: they share a corner
            if _segments_cross(*edges[i], *edges[j]):
                return f"edges {i + 1} and {j + 1} intersect: the polygon crosses itself"
    area = 0.5 * sum(p[0] * q[1] - q[0] * p[1] for p, q in edges)
    if area == 0.0:
        return "the polygon has no area"
    return ""


_VEHICLE = ("controller", "simulator", "path_publisher")

SCHEMA: tuple[ParamSpec, ...] = (
    # Vehicle geometry (REP-103: metres, radians).
    ParamSpec("wheelbase", 2.5, "Distance rear axle to front axle L (m)", 0.1, 20.0,
              nodes=_VEHICLE),
    ParamSpec("gps_offset_forward", 1.25,
              "Antenna offset a ahead of the rear-axle centre (m)", -10.0, 10.0, nodes=_VEHICLE),
    ParamSpec("gps_offset_left", 0.0,
              "Antenna offset b left of the rear-axle centre (m)", -10.0, 10.0, nodes=_VEHICLE),
    ParamSpec("steering_limit", math.radians(30.0), "Largest front steering angle |alpha| (rad)",
              0.01, 1.5, nodes=_VEHICLE),
    ParamSpec("speed_limit", 2.0,
              "Largest forward rear-axle speed v (m/s); reversing: reverse_speed_limit",
              0.01, 50.0, nodes=_VEHICLE),
    ParamSpec("steering_rate_limit", 1.0, "Largest steering rate |d alpha/dt| (rad/s)",
              0.01, 100.0, nodes=_VEHICLE),
    ParamSpec("acceleration_limit", 2.0, "Largest |dv/dt| of the commanded speed (m/s^2)",
              0.01, 100.0, nodes=_VEHICLE),
    ParamSpec("vehicle_front_overhang", 0.9,
              "Body ahead of the front axle (m): the default footprint's front is at "
              "wheelbase + this from the rear-axle centre", 0.0, 20.0),
    ParamSpec("vehicle_rear_overhang", 0.9,
              "Body behind the rear axle (m): the default footprint's back", 0.0, 20.0),
    ParamSpec("vehicle_width", 1.8, "Body width (m): the default footprint's; the tyres' "
              "spread in the three_point_turn scenario", 0.01, 20.0,
              nodes=("controller", "path_publisher")),
    # Controller.
    ParamSpec("horizon_steps", 20, "Prediction horizon N (steps)", 2, 200),
    ParamSpec("step_time", 0.1, "Prediction step dt of the MPC (s)", 0.001, 1.0),
    ParamSpec("state_weights", [10.0, 10.0, 20.0],
              "Diagonal of Q on the error [x (1/m^2), y (1/m^2), heading (1/rad^2)]", 0.0,
              WEIGHT_LIMIT, length=3),
    ParamSpec("terminal_weights", [300.0, 300.0, 600.0],
              "Diagonal of the terminal weight on the last predicted error", 0.0, WEIGHT_LIMIT,
              length=3),
    ParamSpec("input_weights", [0.01, 0.01],
              "Diagonal of R on the input deviation [speed (s^2/m^2), steering (1/rad^2)]",
              0.0, WEIGHT_LIMIT, length=2),
    ParamSpec("input_rate_weights", [0.1, 1.0],
              "Weight on the change of input between steps [speed, steering]", 0.0, WEIGHT_LIMIT,
              length=2),
    ParamSpec("lateral_jerk_weight", 0.0,
              "Weight on the lateral jerk v^2 d(steering)/dt / wheelbase ((s^3/m)^2): adds "
              "weight v^4 / (wheelbase step_time)^2 to the steering's rate weight at each "
              "step's reference speed v (held to the speed limits), damping the steering at "
              "speed only; it scales with 1/step_time^2, so retune it with step_time "
              "(0: off; the car files ship 5e-5)", 0.0, 1e-2),
    ParamSpec("model", "exact", "Prediction model: exact Jacobians, or the study's printed A, B",
              choices=("exact", "study")),
    ParamSpec("discretization", "rk4", "Discretisation of the exact model",
              choices=("euler", "rk4")),
    ParamSpec("solver_max_iterations", 4000, "OSQP iteration limit per step", 10, 100000),
    ParamSpec("solver_tolerance", 1e-5, "OSQP absolute and relative tolerance", 1e-9, 1e-1),
    # Collision checking of the plan against a costmap (Nav2's local costmap).
    ParamSpec("use_costmap", False,
              "Check the MPC's planned footprints against the costmap on local_costmap/costmap "
              "each step and brake to stop before an obstacle; without a fresh costmap the robot "
              "stops. A costmap in another frame than the path's (Nav2's local costmap: odom) "
              "is placed through /tf and /tf_static", read_only=True),
    ParamSpec("footprint", [],
              "Footprint polygon [x1, y1, x2, y2, ...] (m) in base_frame (rear-axle centre, x "
              "ahead, y left), at least 3 points, not self-intersecting; empty: the rectangle "
              "from wheelbase, vehicle_front_overhang, vehicle_rear_overhang and vehicle_width",
              -50.0, 50.0, check=polygon_problem),
    ParamSpec("collision_cost_threshold", 100,
              "Occupancy value at or above which a costmap cell is an obstacle (Nav2's "
              "OccupancyGrid: 100 lethal, 99 inscribed, -1 unknown: free)", 1, 100),
    ParamSpec("costmap_timeout", 1.0,
              "A costmap older than this (s, by its stamp and the node's clock) stops the robot "
              "(Nav2's local costmap publishes at 2 Hz by default); 0: no age check",
              0.0, 3600.0),
    ParamSpec("transform_timeout", 1.0,
              "With use_costmap and a costmap in another frame than the path's: a transform "
              "between the two frames on /tf older than this (s, by its stamp and the node's "
              "clock) stops the robot; /tf_static never ages; 0: no age check", 0.0, 3600.0),
    ParamSpec("collision_timeout", 10.0,
              "A FollowPath goal whose path stays blocked by an obstacle this long (s) aborts "
              "with NO_VALID_CONTROL (106); one without a fresh costmap this long with "
              "CONTROLLER_TIMED_OUT (107), or TF_ERROR (102) when no transform places it",
              0.0, 3600.0),
    # ROS nodes: controller.
    ParamSpec("odom_timeout", 0.5,
              "Odometry older than this (s, by the node's clock) makes the controller stop",
              0.01, 60.0),
    ParamSpec("odom_future_tolerance", 0.1,
              "Odometry stamped more than this (s) ahead of the node's clock is refused (a "
              "clock that jumped or a wrong stamp): the controller stops. Under use_sim_time "
              "with a lockstep simulator, at least its step: its /clock can arrive one step "
              "after the odometry it precedes", 0.0, 60.0),
    ParamSpec("path_durability", "transient_local",
              "Durability of the reference_path subscription (volatile matches Nav2's planner)",
              choices=("transient_local", "volatile"), read_only=True),
    ParamSpec("diagnostics_period", 0.1,
              "Shortest time between two /diagnostics messages (s); idle: one per second",
              0.0, 1.0),
    ParamSpec("cpu_wakeup_latency_us", -1,
              "While the node runs, ask Linux (PM QoS, /dev/cpu_dma_latency) to keep CPU "
              "wake-up latency at or below this (us); -1 leaves the system alone. 0 keeps "
              "idle cores out of deep sleep: a faster, steadier loop for more power. Needs "
              "write access to the device; without it the node warns and runs on",
              -1, 1_000_000, nodes=("controller", "simulator"), read_only=True),
    # ROS nodes: drive-stack interfaces (commands, odometry point, frames, Nav2 action).
    # twist_stamped is what `twist` meant before (docs/nav2.md, "command_type: migration").
    ParamSpec("command_type", "twist_stamped",
              "Commands on the drive's input: twist_stamped (geometry_msgs/TwistStamped on "
              "cmd_vel), twist (unstamped geometry_msgs/Twist on cmd_vel, as Jazzy's Nav2 "
              "velocity_smoother and twist_mux take it; no lockstep), ackermann "
              "(AckermannDriveStamped on ackermann_cmd) or both (TwistStamped and Ackermann). "
              "The simulator listens on cmd_vel for the same type",
              choices=("twist_stamped", "twist", "ackermann", "both"),
              nodes=("controller", "simulator"), read_only=True),
    ParamSpec("odometry_point", "antenna",
              "Point the odometry describes: the GPS antenna (child frame antenna_frame) or the "
              "rear-axle centre (child frame base_frame, e.g. a base_link EKF); the controller "
              "moves base_link odometry to the antenna through gps_offset_forward/left",
              choices=("antenna", "base_link"), nodes=("controller", "simulator"),
              read_only=True),
    ParamSpec("antenna_frame", "gps_link", "Frame of the GPS antenna (REP-105 child of "
              "base_frame)", nodes=("controller", "simulator"), read_only=True),
    ParamSpec("base_frame", "base_link",
              "Frame of the rear-axle centre: commands are stamped in it (REP-105 base_link)",
              nodes=("controller", "simulator"), read_only=True),
    ParamSpec("follow_path_action", "follow_path",
              "Name of the nav2_msgs/action/FollowPath server (Nav2's controller_server's)",
              read_only=True),
    ParamSpec("lifecycle", False,
              "Run the controller as a managed (lifecycle) node: it starts unconfigured with "
              "only its parameters; configure creates its topics and FollowPath server, "
              "activate drives, deactivate stops, cleanup removes them (ros2 lifecycle, Nav2's "
              "lifecycle_manager with bond_timeout 0.0). false: it drives from the start",
              read_only=True),
    ParamSpec("reference_path_during_goal", "replace",
              "A path on reference_path while a FollowPath goal runs: replace (the newest path "
              "wins, the goal is aborted with UNKNOWN, 100) or ignore (the goal holds, the "
              "message is dropped with a warning)", choices=("replace", "ignore")),
    ParamSpec("publish_tf", True,
              "Publish /tf (frame_id -> base_frame) and /tf_static (base_frame -> antenna_frame)",
              nodes=("simulator",), read_only=True),
    # ROS nodes: simulator.
    ParamSpec("mode", "realtime",
              "realtime: step on a timer at 'rate'; lockstep: publish /clock and step when "
              "the command for the current step arrived", choices=("realtime", "lockstep"),
              nodes=("simulator",), read_only=True),
    ParamSpec("rate", 50.0, "Simulation and odometry rate (Hz); one step lasts 1/rate", 0.1,
              1000.0, nodes=("simulator",), read_only=True),
    ParamSpec("command_timeout", 0.5,
              "A command received longer ago than this (s) stops the simulated vehicle",
              0.01, 60.0, nodes=("simulator",)),
    ParamSpec("lockstep_timeout", 5.0,
              "Lockstep: wall seconds to wait for the command of a step before stopping for it",
              0.1, 600.0, nodes=("simulator",)),
    ParamSpec("lockstep_start_timeout", 60.0,
              "Lockstep: wall seconds to wait for the first command (a controller still "
              "starting, building its path) before stopping for that step; simulated time "
              "does not run meanwhile", 0.1, 3600.0, nodes=("simulator",)),
    ParamSpec("stop_after", 0.0,
              "Simulated seconds after which the simulator stops and exits (0: never)",
              0.0, 1e6, nodes=("simulator",), read_only=True),
    ParamSpec("initial_x", 0.0, "Initial antenna x (m)", -1e6, 1e6, nodes=("simulator",),
              read_only=True),
    ParamSpec("initial_y", 0.0, "Initial antenna y (m)", -1e6, 1e6, nodes=("simulator",),
              read_only=True),
    ParamSpec("initial_yaw", 0.0, "Initial heading (rad)", -1e3, 1e3, nodes=("simulator",),
              read_only=True),
    ParamSpec("initial_speed", 0.0,
              "Speed (m/s) the first odometry reports; the controller's rate limits start there",
              0.0, 50.0, nodes=("simulator",), read_only=True),
    ParamSpec("initial_steering", 0.0, "Initial steering angle of the wheels (rad)", -1.5, 1.5,
              nodes=("simulator",), read_only=True),
    ParamSpec("plant_substeps", 10, "RK4 substeps per simulation step", 1, 1000,
              nodes=("simulator",), read_only=True),
    ParamSpec("plant_gps_noise_std", 0.0, "Simulated GPS noise on each coordinate (m)",
              0.0, 10.0, nodes=("simulator",), read_only=True),
    ParamSpec("plant_heading_noise_std", 0.0, "Simulated heading noise (rad)", 0.0, 1.0,
              nodes=("simulator",), read_only=True),
    ParamSpec("plant_actuation_delay", 0.0, "Simulated delay from command to wheels (s)",
              0.0, 10.0, nodes=("simulator",), read_only=True),
    ParamSpec("plant_steering_time_constant", 0.0,
              "Simulated first-order steering lag (s; 0: none)", 0.0, 10.0,
              nodes=("simulator",), read_only=True),
    ParamSpec("plant_speed_scale", 1.0, "Simulated actual speed / commanded speed", 0.1, 10.0,
              nodes=("simulator",), read_only=True),
    ParamSpec("plant_seed", 0, "Seed of the simulated sensor noise", 0, 2**31 - 1,
              nodes=("simulator",), read_only=True),
    ParamSpec("ground_truth_log", "",
              "CSV file the simulator writes one row per step to (empty: none)",
              nodes=("simulator",), read_only=True),
    # ROS nodes: simulator and path_publisher.
    ParamSpec("frame_id", "map", "Frame of the published odometry and path poses",
              nodes=("simulator", "path_publisher"), read_only=True),
    # ROS nodes: path_publisher.
    ParamSpec("scenario", "study3",
              "What to publish: a study run (its reference robot, timed), a track, or a "
              "manoeuvre with cusps (three_point_turn, parallel_parking, tight_parking or "
              "parking, the same as tight_parking; for this vehicle, Smac-style headings)",
              nodes=("path_publisher",)),
    ParamSpec("path_file", "",
              "CSV file of x,y[,speed] rows to publish instead of the scenario (empty: none)",
              nodes=("path_publisher",)),
    ParamSpec("trajectory_start_time", 0.0,
              "ROS time (s) of a timed trajectory's first pose; 0: the node's clock when it "
              "publishes (0 in a lockstep run, whose /clock waits at 0 for the first command)",
              0.0, 1e10, nodes=("path_publisher",)),
    ParamSpec("trajectory_sample_time", 0.1, "Time between the poses of a timed trajectory (s)",
              0.001, 10.0, nodes=("path_publisher",)),
    ParamSpec("trajectory_duration", 0.0,
              "Length of a published timed trajectory (s; 0: the scenario's duration)",
              0.0, 1e5, nodes=("path_publisher",)),
    ParamSpec("republish_rate", 0.0,
              "Publish the path again this often (Hz, on the node's clock), as a planner "
              "re-sends its plan; 0: once (and after a parameter change)", 0.0, 1000.0,
              nodes=("path_publisher",)),
    # Paths: how a nav_msgs/Path or CSV becomes a reference.
    ParamSpec("path_speed", 2.0,
              "Cruise speed of the antenna along a geometric (untimed) path (m/s); the "
              "profile also keeps the rear-axle speed within speed_limit", 0.01, 50.0),
    ParamSpec("lateral_acceleration_limit", 2.0,
              "Largest lateral acceleration on a geometric path, v <= sqrt(a_lat/|kappa|) (m/s^2)",
              0.01, 100.0),
    ParamSpec("path_acceleration_limit", 1.0,
              "Acceleration of the speed profile along a path, and of the start from rest (m/s^2)",
              0.01, 100.0),
    ParamSpec("path_deceleration_limit", 1.0,
              "Deceleration of the speed profile before curves and the end of a path (m/s^2)",
              0.01, 100.0),
    ParamSpec("max_path_distance", 5.0,
              "A robot farther than this from the path (m) is reported and not driven",
              0.01, 1e6),
    ParamSpec("goal_tolerance", 0.1,
              "Distance before the end of an open path (m) at which the goal counts as reached",
              0.001, 100.0),
    # Nav2's controller contract: its SimpleGoalChecker and SimpleProgressChecker, by name.
    ParamSpec("xy_goal_tolerance", 0.25,
              "Once the robot is stopped within goal_tolerance of the end along the path, its "
              "antenna must be within this (m) of the path's last pose for the goal to count "
              "as reached (Nav2's SimpleGoalChecker); else the goal is reported missed",
              0.001, 100.0),
    ParamSpec("yaw_goal_tolerance", 0.25,
              "Largest heading error (rad) at the goal, of the vehicle's heading against the "
              "last pose's orientation (a reverse end's too); not judged for a path without "
              "orientations (NavFn's, Theta*'s)", 0.001, math.pi),
    ParamSpec("goal_check_stateful", True,
              "Once the position is within xy_goal_tolerance only the heading is judged, as "
              "Nav2's stateful goal checker"),
    ParamSpec("required_movement_radius", 0.5,
              "While the path asks the robot to move, it must get this far (m) from where it "
              "was movement_time_allowance ago, else it stops with a reason and a FollowPath "
              "goal aborts with FAILED_TO_MAKE_PROGRESS (Nav2's SimpleProgressChecker)",
              0.001, 100.0),
    ParamSpec("movement_time_allowance", 10.0,
              "Time (s, odometry stamps) the robot has to move required_movement_radius",
              0.01, 3600.0),
    ParamSpec("path_resolution", 0.1, "Arc-length spacing of the resampled path (m)",
              0.005, 10.0),
    ParamSpec("path_smoothing", 0.0,
              "Bandwidth (m) of extra local quadratic smoothing of waypoints (0: none); noisy "
              "waypoints are smoothed by their estimated jitter in any case",
              0.0, 100.0),
    ParamSpec("undrivable_turn", "follow",
              "A turn tighter than the vehicle can drive: follow a drivable curve near it "
              "(reported once with where and how far off), or stop before it",
              choices=("follow", "stop")),
    ParamSpec("allow_reversing", False,
              "Drive paths with cusps: reverse segments (poses facing against the travel, or "
              "the path folding back) are driven backwards, stopping at each cusp; false (as "
              "Nav2's Regulated Pure Pursuit): the path ends at its first cusp"),
    ParamSpec("reverse_speed_limit", 1.0,
              "Largest rear-axle speed |v| when reversing (m/s): half the default speed_limit, "
              "as a driver backs up slower than forward with the antenna trailing; 0 refuses "
              "paths that need reversing. Simulator: how fast its vehicle can reverse "
              "(kinematic and ks plants; st and mb drive forward only)", 0.0, 50.0,
              nodes=("controller", "simulator")),
    ParamSpec("cusp_tolerance", 0.1,
              "Distance before a cusp (m along the path) within which the robot, once stopped, "
              "switches to the next direction segment", 0.001, 10.0),
    ParamSpec("path_max_poses", 200_000,
              "Paths with more poses than this are refused (bounds the work per path)",
              2, 100_000_000),
    ParamSpec("path_max_samples", 1_000_000,
              "Paths needing more resampled points than this (length / path_resolution) are "
              "refused before anything that size is allocated", 10, 1_000_000_000),
    ParamSpec("delay_compensation", 0.0,
              "Known delay from command to wheels (s): the controller plans from the state "
              "predicted through the commands still in flight (0: none)", 0.0, 2.0),
    ParamSpec("measurement_filter_time", 0.3,
              "Time constant (s) of the model-based GPS filter: measurements are blended with "
              "the state predicted from the commands sent (0: use raw measurements)", 0.0, 10.0),
    ParamSpec("measurement_filter_distance", 2.0,
              "Distance (m) the GPS filter averages the position across the heading over at "
              "least: below measurement_filter_distance / measurement_filter_time its time "
              "constant there is the time this distance takes at the vehicle's speed, up to "
              "measurement_filter_time_limit; along the heading and of the heading it stays "
              "measurement_filter_time (0: measurement_filter_time at every speed)",
              0.0, 100.0),
    ParamSpec("measurement_filter_noise", 0.0,
              "GPS noise (m, sigma of each coordinate) at which the filter's time constants "
              "are measurement_filter_time's: the estimator measures the noise from the fixes "
              "and shrinks them in proportion below it, to none on a fix good to millimetres "
              "(0: the configured times at any noise)", 0.0, 1.0),
    ParamSpec("measurement_filter_heading_noise", 0.0,
              "Heading noise (rad) at which the filter's time constant of the heading is "
              "measurement_filter_time's: the estimator measures the heading's noise apart "
              "from the position's and shrinks it in proportion below it, to none on an exact "
              "heading; measurement_filter_distance shrinks as that noise grows, to none at it "
              "(0: the heading follows the position's noise, the distance stays)", 0.0, 1.0),
    ParamSpec("measurement_filter_time_limit", 2.0,
              "Longest time constant (s) of the GPS filter across the heading at low speed and "
              "at rest (with measurement_filter_distance; never below measurement_filter_time)",
              0.0, 10.0),
    # Controller: the vehicle beyond the kinematic model (0 / kinematic: today's model).
    ParamSpec("steering_time_constant", 0.0,
              "Time constant (s) of the steering servo the MPC and the estimator predict with: "
              "the wheels' angle is a state lagging the command (0: the wheels follow at once)",
              0.0, 5.0),
    ParamSpec("speed_time_constant", 0.0,
              "Time constant (s) of the vehicle's speed loop the MPC and the estimator predict "
              "with: the rear-axle speed is a state lagging the commanded speed (0: the speed "
              "follows the command at once); a path's speed profile plans its start from rest "
              "and its stops with it (braking no harder than v / tau near a stop)", 0.0, 5.0),
    ParamSpec("prediction_model", "kinematic",
              "kinematic, or dynamic: the linear-tyre single track (vehicle_mass, "
              "cog_to_rear_axle, cornering_stiffness_*) with its lateral modes settled",
              choices=("kinematic", "dynamic")),
    ParamSpec("vehicle_mass", 1000.0, "Mass m of the vehicle (kg; prediction_model dynamic)",
              1.0, 1e6),
    ParamSpec("cog_to_rear_axle", 1.25,
              "Distance l_r of the centre of gravity ahead of the rear axle (m)", 0.0, 20.0),
    ParamSpec("cornering_stiffness_front", 1e5,
              "Cornering stiffness C_f of the front axle (N/rad)", 1.0, 1e8),
    ParamSpec("cornering_stiffness_rear", 1e5,
              "Cornering stiffness C_r of the rear axle (N/rad)", 1.0, 1e8),
    ParamSpec("disturbance_time_constant", 0.0,
              "Time constant (s) of the estimator's learning of a slow lateral-velocity and "
              "yaw-rate disturbance growing with the lateral acceleration, which the MPC then "
              "predicts (offset-free; 0: none)",
              0.0, 1000.0),
    ParamSpec("disturbance_turn_speed", 2.0,
              "Speed v0 (m/s) added to |v| in the lateral disturbance's regressor, (|v| + v0) w "
              "instead of v w: what grows with the yaw rate alone (a turning point off the rear "
              "axle) is learnt in slow turns too, where v w is too small to learn from (0: v w)",
              0.0, 20.0),
    ParamSpec("use_measured_twist", "auto",
              "The estimator dead-reckons between fixes on the odometry's twist (wheel speed, "
              "yaw rate), learning the sensors' biases; auto: once the odometry carries a twist "
              "(a non-zero one has arrived), true: always, false: on the commands sent only",
              choices=("auto", "true", "false")),
    # ROS nodes, continued.
    ParamSpec("plant_steering_rate_limit", 0.0,
              "Simulated steering actuator's largest rate (rad/s; 0: unlimited)", 0.0, 100.0,
              nodes=("simulator",), read_only=True),
    # Simulated plant: vehicle model and actuators (ks, st, mb from commonroad-vehicle-models).
    ParamSpec("plant_model", "kinematic",
              "Simulated vehicle: kinematic (the controller's own antenna model), or "
              "CommonRoad's ks (kinematic single track), st (single track with tyres) or mb "
              "(multi-body); the controller's wheelbase must be the vehicle's",
              choices=("kinematic", "ks", "st", "mb"), nodes=("simulator",), read_only=True),
    ParamSpec("vehicle", 2,
              "CommonRoad parameter set of a ks/st/mb plant (1 Ford Escort, 2 BMW 320i, "
              "3 VW Vanagon); config/vehicle_N.yaml has its geometry and limits", 1, 3,
              nodes=("simulator",), read_only=True),
    ParamSpec("plant_speed_time_constant", 0.0,
              "Simulated first-order lag of the speed loop (s; 0: none)", 0.0, 10.0,
              nodes=("simulator",), read_only=True),
    ParamSpec("plant_acceleration_limit", 0.0,
              "Simulated speed loop's largest |dv/dt| (m/s^2; 0: unlimited, or the CommonRoad "
              "vehicle's own limit)", 0.0, 100.0, nodes=("simulator",), read_only=True),
    ParamSpec("plant_steering_limit", 0.0,
              "Simulated steering servo's largest wheel angle (rad; 0: unlimited, or the "
              "CommonRoad vehicle's own limit)", 0.0, 1.5, nodes=("simulator",), read_only=True),
    ParamSpec("plant_integration_step", 0.001,
              "RK4 step of the CommonRoad plants (s)", 1e-5, 0.1, nodes=("simulator",),
              read_only=True),
    ParamSpec("plant_speed_noise_std", 0.0, "Simulated wheel-speed noise (m/s)", 0.0, 10.0,
              nodes=("simulator",), read_only=True),
    ParamSpec("plant_speed_bias", 0.0, "Simulated wheel-speed bias (m/s)", -10.0, 10.0,
              nodes=("simulator",), read_only=True),
    ParamSpec("plant_yaw_rate_noise_std", 0.0, "Simulated IMU yaw-rate noise (rad/s)", 0.0, 10.0,
              nodes=("simulator",), read_only=True),
    ParamSpec("plant_yaw_inertia_scale", 1.0,
              "Simulated ST/MB vehicle's yaw inertia I_z as a multiple of the CommonRoad car's",
              0.1, 10.0, nodes=("simulator",), read_only=True),
    ParamSpec("plant_cornering_stiffness_scale", 1.0,
              "Simulated ST/MB vehicle's tyre cornering stiffness (p_ky1) as a multiple of the "
              "CommonRoad car's", 0.1, 10.0, nodes=("simulator",), read_only=True),
    ParamSpec("plant_yaw_rate_bias", 0.0, "Simulated IMU yaw-rate bias (rad/s)", -1.0, 1.0,
              nodes=("simulator",), read_only=True),
    ParamSpec("track_speed", 0.0,
              "Publish a track as a timed trajectory at this antenna speed (m/s); 0: as a "
              "geometric path, driven at the controller's speed profile", 0.0, 50.0,
              nodes=("path_publisher",)),
)

SCHEMA_BY_NAME: dict[str, ParamSpec] = {spec.name: spec for spec in SCHEMA}


def defaults(node: str | None = None) -> dict[str, ParameterValue]:
    """Default values, optionally only those a given node declares."""
    return {
        spec.name: list(spec.default) if isinstance(spec.default, list) else spec.default
        for spec in SCHEMA
        if node is None or node in spec.nodes
    }


def with_defaults(values: Mapping[str, Any]) -> dict[str, Any]:
    """``values`` with the schema's default for every name they leave out (not validated).

    The one place a caller's partial values meet the defaults, so every ``from_parameters``
    reads the same merged mapping and no default is written twice.
    """
    return {**defaults(), **values}


def validate(values: Mapping[str, Any], *, allow_unknown: bool = False) -> dict[str, Any]:
    """Validate a mapping of overrides; unknown names are an error unless allowed."""
    checked: dict[str, Any] = {}
    for name, value in values.items():
        spec = SCHEMA_BY_NAME.get(name)
        if spec is None:
            if allow_unknown:
                checked[name] = value
                continue
            raise ParameterError(unknown_parameter_message([name], SCHEMA_BY_NAME, "parameters"))
        checked[name] = spec.validate(value)
    return checked


def resolve(overrides: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """All parameters: defaults updated with validated overrides."""
    return with_defaults(validate(overrides or {}))


def ros_value(value: Any) -> str:
    """A parameter value as ``-p name:=value`` reads it (floats keep their decimal point)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return repr(value)
    return str(value)


# Parameters every rclpy node has, and ROS's own families (rclpy reads qos_overrides.* itself).
ROS_PARAMETERS = frozenset({"use_sim_time", "start_type_description_service"})
ROS_PARAMETER_PREFIXES = ("qos_overrides.",)
WILDCARD_TOKENS = ("*", "**")


def is_ros_parameter(name: str) -> bool:
    """Whether ``name`` is one of ROS's own parameters rather than one of the schema's."""
    return name in ROS_PARAMETERS or name.startswith(ROS_PARAMETER_PREFIXES)


def node_parameter_names(node: str) -> frozenset[str]:
    """The schema parameters ``node`` declares."""
    return frozenset(spec.name for spec in SCHEMA if node in spec.nodes)


def section_matches(section: str, node: str, namespace: str = "/") -> bool:
    """Whether a parameter file's node key applies to ``namespace/node``, as rcl decides.

    rcl reads a key without a leading slash as a root-namespace name (``controller`` is
    ``/controller``), ``*`` as one name token and ``**`` as any number of tokens, none included.
    """
    tokens = [t for t in section.strip("/").split("/") if t]
    target = [t for t in namespace.strip("/").split("/") if t] + [node]
    return _tokens_match(tokens, target)


def _tokens_match(pattern: list[str], target: list[str]) -> bool:
    if not pattern:
        return not target
    head, rest = pattern[0], pattern[1:]
    if head == "**":
        return any(_tokens_match(rest, target[skip:]) for skip in range(len(target) + 1))
    if not target:
        return False
    return (head == "*" or head == target[0]) and _tokens_match(rest, target[1:])


def flatten_parameters(values: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """Nested mappings as dotted names, as rcl reads them (``a: {b: 1}`` is ``a.b``)."""
    flat: dict[str, Any] = {}
    for key, value in values.items():
        name = f"{prefix}{key}"
        if isinstance(value, Mapping):
            flat.update(flatten_parameters(value, f"{name}."))
        else:
            flat[name] = value
    return flat


def unknown_parameter_message(names: list[str], known: Mapping[str, Any] | frozenset[str],
                              where: str) -> str:
    """One line naming each unknown parameter and the closest known name, if any."""
    parts = []
    for name in names:
        close = difflib.get_close_matches(name, sorted(known), n=1)
        parts.append(f"{name!r}" + (f" (did you mean {close[0]!r}?)" if close else ""))
    noun = "parameter" if len(names) == 1 else "parameters"
    return f"{where}: unknown {noun} {', '.join(parts)}"


def check_section_names(names: list[str], node: str | None, section: str,
                        path: Path | str) -> None:
    """Raise ParameterError for names of ``section`` that ``node`` cannot take.

    A section addressed to the node by name takes the node's own parameters; a wildcard
    section (``/**``, ``/ns/*``) reaches every node, so any node's schema parameters are fine.
    ROS's own parameters are always fine.
    """
    last = section.rstrip("/").rsplit("/", 1)[-1]
    own = node is not None and last not in WILDCARD_TOKENS
    known = node_parameter_names(node) if own and node else frozenset(SCHEMA_BY_NAME)
    unknown = [n for n in names if n not in known and not is_ros_parameter(n)]
    if not unknown:
        return
    where = f"{path}: section {section!r}"
    message = unknown_parameter_message(unknown, known, where)
    foreign = [n for n in unknown if n in SCHEMA_BY_NAME]
    if foreign:
        owners = ", ".join(sorted({o for n in foreign for o in SCHEMA_BY_NAME[n].nodes}))
        message += f"; {', '.join(map(repr, foreign))} belong to another node ({owners})"
    raise ParameterError(message)


def load_parameter_file(path: str | Path, node: str | None = None, namespace: str = "/",
                        schema_node: str | None = None,
                        require_section: bool = True) -> dict[str, Any]:
    """Read a ROS 2 parameter YAML file: the sections that apply to ``namespace/node``.

    Sections are ``<node key>: ros__parameters: {...}``; they apply as rcl applies them (see
    :func:`section_matches`), later ones overriding earlier ones, and without ``node`` only
    ``/**`` applies. Values are validated and unknown names are an error naming the closest
    known one (ROS itself would silently ignore them); sections of other nodes are not checked.
    ``schema_node`` is the schema's name of a node running under another name (default ``node``);
    ``require_section=False`` accepts a file with no section for the node (a node given a file
    shared by several nodes), which is otherwise an error.
    """
    path = Path(path)
    try:
        document = yaml.safe_load(path.read_text())
    except OSError as error:
        raise ParameterError(f"cannot read parameter file {path}: {error.strerror}") from None
    except yaml.YAMLError as error:
        reason = " ".join(str(error).split())
        raise ParameterError(f"parameter file {path} is not valid YAML: {reason}") from None
    if not isinstance(document, dict):
        raise ParameterError(f"parameter file {path} has no '/**: ros__parameters:' section")
    merged: dict[str, Any] = {}
    found = False
    for key, section in document.items():
        key = str(key)
        applies = (key.strip("/") == "**" if node is None
                   else section_matches(key, node, namespace))
        if not applies:
            continue  # another node's section
        if not isinstance(section, dict) or not isinstance(
            section.get("ros__parameters"), dict
        ):
            raise ParameterError(f"{path}: section {key!r} lacks a 'ros__parameters' mapping")
        values = flatten_parameters(section["ros__parameters"])
        check_section_names(list(values), schema_node or node, key, path)
        merged.update(values)
        found = True
    if not found and require_section:
        sections = ["/**"] + ([node, f"/{node}"] if node else [])
        raise ParameterError(
            f"parameter file {path} has none of the sections {', '.join(map(repr, sections))}"
        )
    return validate(merged, allow_unknown=True)
