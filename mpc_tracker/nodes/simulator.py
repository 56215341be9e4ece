# SPDX-License-Identifier: Apache-2.0
"""The simulator node: a simulated plant of the core behind ROS topics.

The plant is ``plant_model`` (our kinematic model, or CommonRoad's ks/st/mb of ``vehicle``,
with the steering servo, speed loop, delay and sensor noise of the ``plant_*`` parameters);
commands beyond the vehicle's limits (backwards, above ``speed_limit``, beyond
``steering_limit``) are clamped with a throttled warning, as a real drive saturates them.
The odometry's twist comes from the plant's wheel-speed and yaw-rate sensors.

Publishes ``odom`` (the measured antenna, with noise) and ``~/ground_truth`` (the true
antenna), takes ``cmd_vel``. Each step publishes the current state, then applies a command
for one period of ``1/rate`` seconds, exactly as the offline loop does:

- ``realtime``: a timer at ``rate``; the newest command is applied unless it is older than
  ``command_timeout``, in which case the vehicle is stopped (speed 0, steering held). A
  period is integrated at the next tick, just before its measurement is taken, so that the
  moments after publishing (when a controller answers) find this node idle.
- ``lockstep``: publishes ``/clock`` (simulated time from 0) and advances only when the
  command stamped with the current step's time has arrived, so a run is deterministic and as
  fast as the controller answers. The odometry of a step is re-sent every 0.2 s while waiting
  (it is best-effort); after ``lockstep_timeout`` wall seconds the step is taken with a stop
  (``lockstep_start_timeout`` for the first command, while the controller starts).

Commands come on ``cmd_vel`` as the controller's ``command_type`` sends them (TwistStamped, or
unstamped Twist for ``twist``: taken when it arrives, so realtime only; lockstep refuses it at
start, exit code 2) and as AckermannDriveStamped on ``ackermann_cmd`` (when ackermann_msgs is
installed); the newest wins. With ``publish_tf`` it publishes /tf
(frame_id -> base_frame, each step) and /tf_static (base_frame -> antenna_frame); with
``odometry_point: base_link`` its ``odom`` describes the rear-axle centre (child base_frame).
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np
from nav_msgs.msg import Odometry
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rosgraph_msgs.msg import Clock as ClockMessage

from mpc_tracker.control.vehicle_frame import antenna_frame_twist, base_of_antenna
from mpc_tracker.messages import (
    ackermann_input,
    command_input,
    rclpy_types,
    stamp_nanoseconds,
    to_nanoseconds,
)
from mpc_tracker.nodes.fastdds_profiles import PUBLISHER_PROFILES
from mpc_tracker.nodes.parameters import NodeParameters
from mpc_tracker.nodes.qos import ROS_MESSAGES, last_messages_delivered, qos_profile
from mpc_tracker.nodes.run_log import GroundTruthWriter
from mpc_tracker.nodes.runner import run_node
from mpc_tracker.params import ParameterError
from mpc_tracker.sim.experiment import geometry_from
from mpc_tracker.sim.plants import plant_from_values
from mpc_tracker.sim.simulation import clamp_command
from mpc_tracker.topics import (
    ACKERMANN_COMMAND,
    CLOCK,
    COMMAND_VELOCITY,
    GROUND_TRUTH,
    ODOMETRY,
    TF,
    TF_STATIC,
    lockstep_refusal,
    velocity_command,
)

try:  # optional interfaces: from apt, or built by `make setup` from interfaces/
    from ackermann_msgs.msg import AckermannDriveStamped
except ImportError as error:
    AckermannDriveStamped, ACKERMANN_MISSING = None, str(error)
try:
    from tf2_msgs.msg import TFMessage
except ImportError as error:
    TFMessage, TF_MISSING = None, str(error)

RESEND_PERIOD = 0.2  # s (wall) between re-sent odometry of a lockstep step


class Simulator(Node):
    """Simulated car-like robot publishing its GPS antenna's odometry."""

    def __init__(self) -> None:
        super().__init__("simulator")
        # Read once at start: declared read-only, so a runtime change is refused, not ignored.
        values = NodeParameters(self, "simulator", read_only=True).values
        refusal = lockstep_refusal(values["mode"], values["command_type"])
        if refusal:
            raise ParameterError(refusal)
        self.geometry = geometry_from(values)
        try:
            self.plant = plant_from_values(
                values, self.geometry,
                np.array([values["initial_x"], values["initial_y"], values["initial_yaw"]]),
                initial_steering=values["initial_steering"],
                initial_speed=values["initial_speed"])
        except ValueError as error:  # a CommonRoad vehicle with another wheelbase
            raise ParameterError(str(error)) from None
        self.speed_limit, self.steering_limit = values["speed_limit"], values["steering_limit"]
        # Reversing: our kinematic model and CommonRoad's ks hold for v < 0; CommonRoad's st and
        # mb do not (the single track's slip angle -u/v diverges: 4e85 rad/s yaw rate after
        # 10 s at -4 m/s), so those vehicles drive forward only.
        self.reverse_speed_limit = (values["reverse_speed_limit"]
                                    if values["plant_model"] in ("kinematic", "ks") else 0.0)
        self.period = 1.0 / values["rate"]
        self.frame_id = values["frame_id"]
        self.command_timeout = values["command_timeout"]
        self.lockstep_timeout = values["lockstep_timeout"]
        self.lockstep_start_timeout = values["lockstep_start_timeout"]
        self.lockstep = values["mode"] == "lockstep"
        stop_after = values["stop_after"]
        self.step_limit = None if stop_after <= 0.0 else int(round(stop_after / self.period))
        self.motion = np.array([values["initial_speed"], values["initial_steering"]])
        self._twist = self._measured_twist()  # of the measurement being published
        self.steering = float(values["initial_steering"])  # last commanded steering
        self.step = 0
        self.done = False
        # Lockstep speed: wall time and step when the first command arrived (the time before,
        # waiting for a controller that has no path yet, says nothing about speed).
        self._first_answer: tuple[float, int] | None = None
        log_path = values["ground_truth_log"]
        self.log = GroundTruthWriter(log_path) if log_path else None

        self.odom_publisher = self.create_publisher(
            Odometry, ODOMETRY.name, qos_profile(ODOMETRY.qos)
        )
        self.truth_publisher = self.create_publisher(
            Odometry, GROUND_TRUTH.name, qos_profile(GROUND_TRUTH.qos)
        )
        velocity = velocity_command(values["command_type"])
        self._stamped_velocity = velocity == COMMAND_VELOCITY
        self.create_subscription(rclpy_types(velocity.message_type), velocity.name,
                                 self._on_command, qos_profile(velocity.qos))
        self._setup_drive_stack(values)
        self._latest: tuple[np.ndarray, int] | None = None  # command, receive time (ns)
        # Realtime: the period begun at the last tick, integrated at the next one.
        self._running_period: tuple[float, np.ndarray, np.ndarray] | None = None
        wall = Clock(clock_type=ClockType.STEADY_TIME)
        self.clock_publisher: Any = None
        if self.lockstep:
            self.clock_publisher = self.create_publisher(
                ClockMessage, CLOCK.name, qos_profile(CLOCK.qos)
            )
            self._measured: np.ndarray | None = None  # published, waiting for its command
            self._waiting_since = 0.0
            self._sent_at = 0.0
            self.create_timer(0.05, self._watch_lockstep, clock=wall)
        else:
            self.create_timer(self.period, self._realtime_step)
        self.get_logger().info(
            f"{values['mode']} at {values['rate']:g} Hz, frame '{self.frame_id}', "
            f"start {self.plant.state.tolist()}"
        )

    # -- one step ------------------------------------------------------------------------
    def _time(self) -> float:
        return self.step * self.period

    def _setup_drive_stack(self, values: dict) -> None:
        """Ackermann commands in; TF out; which point the odometry describes."""
        self.antenna_frame, self.base_frame = values["antenna_frame"], values["base_frame"]
        self.base_odometry = values["odometry_point"] == "base_link"
        if AckermannDriveStamped is None:
            self.get_logger().warning(f"ackermann_msgs is not installed ({ACKERMANN_MISSING}): "
                                      "commands on cmd_vel only")
        else:
            self.create_subscription(AckermannDriveStamped, ACKERMANN_COMMAND.name,
                                     self._on_ackermann, qos_profile(ACKERMANN_COMMAND.qos))
        self.tf_publisher = None
        if values["publish_tf"] and TFMessage is None:
            self.get_logger().warning(f"tf2_msgs is not installed ({TF_MISSING}): no /tf")
        elif values["publish_tf"]:
            self.tf_publisher = self.create_publisher(TFMessage, TF.name, qos_profile(TF.qos))
            static = self.create_publisher(TFMessage, TF_STATIC.name, qos_profile(TF_STATIC.qos))
            static.publish(ROS_MESSAGES.transforms([ROS_MESSAGES.transform(
                self.get_clock().now().nanoseconds, self.base_frame, self.antenna_frame,
                self.geometry.gps_offset_forward, self.geometry.gps_offset_left, 0.0)]))
            self._static_publisher = static  # kept alive: late joiners get it (transient local)

    def _measured_twist(self) -> tuple[float, float, float]:
        """The antenna frame's twist from the plant's wheel speed and yaw rate sensors."""
        speed, yaw_rate = (float(v) for v in self.plant.measure_twist())
        return antenna_frame_twist(speed, yaw_rate, self.geometry)

    def _publish_state(self, measured: np.ndarray, nanoseconds: int) -> None:
        """Measured and true odometry (antenna or base_link), stamped ``nanoseconds``; /tf."""
        twist = self._twist
        child = self.base_frame if self.base_odometry else self.antenna_frame
        for publisher, state in ((self.odom_publisher, measured),
                                 (self.truth_publisher, self.plant.state)):
            pose, velocity = state, twist
            if self.base_odometry:
                pose, velocity = base_of_antenna(state, twist, self.geometry)
            publisher.publish(ROS_MESSAGES.odometry(
                nanoseconds, self.frame_id, child,
                (float(pose[0]), float(pose[1]), float(pose[2])), velocity))
        if self.tf_publisher is not None:
            base, _ = base_of_antenna(self.plant.state, twist, self.geometry)
            self.tf_publisher.publish(ROS_MESSAGES.transforms([ROS_MESSAGES.transform(
                nanoseconds, self.frame_id, self.base_frame, *base)]))

    def _apply(self, stamp_s: float, measured: np.ndarray, command: np.ndarray) -> None:
        """Drive one period with ``command``; log the step under its odometry stamp (s)."""
        state = self.plant.state.copy()
        self.plant.command(command)
        self.motion = self.plant.advance(self.period)
        if self.log is not None:
            self.log.write(stamp_s, state, measured, command, self.motion)
        self.step += 1
        if self.step_limit is not None and self.step >= self.step_limit:
            self.done = True

    def _stop_command(self) -> np.ndarray:
        return np.array([0.0, self.steering])

    def _on_command(self, msg: Any) -> None:
        """A TwistStamped, or an unstamped Twist (command_type twist: realtime only)."""
        twist = msg.twist if self._stamped_velocity else msg
        self._take_command(command_input(twist, self.geometry.wheelbase, self.steering), msg,
                           COMMAND_VELOCITY.name)

    def _on_ackermann(self, msg: AckermannDriveStamped) -> None:
        self._take_command(ackermann_input(msg.drive), msg, ACKERMANN_COMMAND.name)

    def _take_command(self, command: np.ndarray, msg: Any, topic: str) -> None:
        """The newest command of either topic drives."""
        if not np.all(np.isfinite(command)):
            self.get_logger().warning(
                f"{topic} contains NaN or Inf: ignored", throttle_duration_sec=2.0
            )
            return
        command, problem = clamp_command(command, self.speed_limit, self.steering_limit,
                                         self.reverse_speed_limit)
        if problem:
            self.get_logger().warning(f"{topic}: {problem}: clamped to the vehicle's limits",
                                      throttle_duration_sec=2.0)
        self.steering = float(command[1])
        if not self.lockstep:
            self._latest = (command, self.get_clock().now().nanoseconds)
            return
        if self._measured is None or self.done:
            return
        if stamp_nanoseconds(msg.header.stamp) != to_nanoseconds(self._time()):
            return  # an answer to an earlier step (re-sent odometry)
        if self._first_answer is None:
            self._first_answer = (time.monotonic(), self.step)
        self._lockstep_advance(command)

    # -- realtime ------------------------------------------------------------------------
    def _realtime_step(self) -> None:
        self._end_running_period()
        if self.done:
            return
        now = self.get_clock().now()
        measured = self.plant.measure()
        self._twist = self._measured_twist()
        self._publish_state(measured, now.nanoseconds)
        command = self._stop_command()
        if self._latest is not None:
            latest, received = self._latest
            if (now.nanoseconds - received) * 1e-9 <= self.command_timeout:
                command = latest
        self._running_period = (now.nanoseconds * 1e-9, measured, command)

    def _end_running_period(self) -> None:
        """Drive the period begun at the last tick with the command chosen then."""
        period, self._running_period = self._running_period, None
        if period is not None:  # taken first: a period that failed is not driven twice
            self._apply(*period)

    # -- lockstep ------------------------------------------------------------------------
    def _lockstep_publish(self) -> None:
        """Publish the current step: clock, then the measurement the controller answers."""
        stamp = to_nanoseconds(self._time())
        self.clock_publisher.publish(ROS_MESSAGES.clock(stamp))
        if self._measured is None:
            self._measured = self.plant.measure()
            self._twist = self._measured_twist()  # once a step: re-sends repeat it
            self._waiting_since = time.monotonic()
        self._sent_at = time.monotonic()
        self._publish_state(self._measured, stamp)

    def _lockstep_advance(self, command: np.ndarray) -> None:
        measured, self._measured = self._measured, None
        self._apply(self._time(), measured, command)
        if not self.done:
            self._lockstep_publish()

    def _watch_lockstep(self) -> None:
        """Start once a controller listens; re-send odometry; stop for a step on timeout."""
        if self.done:
            return
        if self._measured is None:
            if self.step == 0 and (
                self.odom_publisher.get_subscription_count() == 0
                or self.count_publishers(COMMAND_VELOCITY.name)
                + self.count_publishers(ACKERMANN_COMMAND.name) == 0
            ):
                return  # nobody to answer yet: simulated time does not start
            self._lockstep_publish()
            return
        now = time.monotonic()
        # Before the first command the controller may still be starting (its path worker,
        # its FollowPath process, the path's build): a loaded machine took over 5 s.
        timeout = self.lockstep_start_timeout if self._first_answer is None \
            else self.lockstep_timeout
        if now - self._waiting_since > timeout:
            self.get_logger().warning(
                f"no command for t = {self._time():.3f} s within {timeout:g} s: "
                "stopping for this step"
            )
            self._lockstep_advance(self._stop_command())
        elif now - self._sent_at > RESEND_PERIOD:
            self._lockstep_publish()

    def finish(self) -> None:
        """Log the last period (realtime), close the ground-truth log, let the last go out.

        A run that ended itself (``stop_after``) waits for its subscribers' acknowledgement
        of the last messages; one stopped from outside does not.
        """
        try:
            self._end_running_period()
        finally:
            if self.log is not None:
                self.log.close()
        speed = ""
        if self.lockstep and self._first_answer is not None and self.step > 0:
            started, first_step = self._first_answer
            wall = time.monotonic() - started
            simulated = (self.step - first_step) * self.period
            speed = (f"; {self.step - first_step} steps ({simulated:.3f} s) in {wall:.3f} s "
                     f"wall from the first command: real-time factor {simulated / wall:.1f}")
        delivered = ""
        if self.done:
            waited = last_messages_delivered(self, (self.odom_publisher, self.truth_publisher,
                                                    self.clock_publisher, self.tf_publisher))
            if waited is not None:
                delivered = f"; last messages acknowledged in {waited:.2f} s"
        self.get_logger().info(
            f"stopped after {self.step} steps ({self._time():.3f} s){speed}{delivered}")


def main(args: list[str] | None = None) -> int:
    """Entry point of ``ros2 run mpc_tracker simulator``."""
    return run_node(Simulator, args, PUBLISHER_PROFILES)


if __name__ == "__main__":
    raise SystemExit(main())
