# SPDX-License-Identifier: Apache-2.0
"""The closed loop without ROS: the tracker drives a simulated plant.

:class:`Plant` integrates the controller's own kinematic antenna model with RK4 substeps;
:mod:`mpc_tracker.sim.plants` has independent vehicle models with the same interface
(:class:`SimulatedPlant`). Disturbances for robustness studies, shared by every plant: GPS
position and heading noise (seeded), a pure actuation delay, a first-order steering servo
with rate and angle limits, a first-order speed loop with an acceleration limit, a speed
scale error and a measured twist (wheel speed, yaw rate) with noise and bias.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from mpc_tracker.analysis.metrics import plan_violates_limits
from mpc_tracker.control.model import VehicleGeometry, rk4_step
from mpc_tracker.control.mpc import MpcSettings
from mpc_tracker.control.tracking_step import TrackingStep


@dataclass(frozen=True)
class PlantOptions:
    """How the simulated vehicle differs from the controller's ideal model."""

    substeps: int = 10  # RK4 substeps per control period (kinematic plant)
    gps_noise_std: float = 0.0  # m, on each antenna coordinate
    heading_noise_std: float = 0.0  # rad
    actuation_delay: float = 0.0  # s from command to wheels
    steering_time_constant: float = 0.0  # s, first-order lag of the steering angle
    speed_scale: float = 1.0  # actual speed = speed_scale * commanded speed
    steering_rate_limit: float = math.inf  # rad/s the steering actuator can turn at most
    seed: int = 0
    speed_time_constant: float = 0.0  # s, first-order lag of the speed loop (0: none)
    acceleration_limit: float = math.inf  # m/s^2 the speed loop can reach at most
    steering_limit: float = math.inf  # rad, largest wheel angle of the servo
    integration_step: float = 0.001  # s, RK4 step of the library vehicle models
    speed_noise_std: float = 0.0  # m/s, on the measured wheel speed
    speed_bias: float = 0.0  # m/s, added to the measured wheel speed
    yaw_rate_noise_std: float = 0.0  # rad/s, on the measured (IMU) yaw rate
    yaw_rate_bias: float = 0.0  # rad/s, added to the measured yaw rate


class SimulatedPlant(Protocol):
    """What the closed loop drives: true antenna pose, sensors, delayed actuators."""

    state: np.ndarray  # (3,) true antenna pose [x (m), y (m), heading (rad)]
    time: float  # s

    def measure(self) -> np.ndarray:
        """Antenna pose (3,) as the GPS reports it."""
        ...

    def measure_twist(self) -> np.ndarray:
        """[wheel speed (m/s, rear axle), yaw rate (rad/s)] as the sensors report them."""
        ...

    def command(self, command: np.ndarray) -> None:
        """Queue ``[v (m/s), alpha (rad)]``; it reaches the actuators after the delay."""
        ...

    def advance(self, duration: float) -> np.ndarray:
        """Integrate ``duration`` s; returns [rear-axle speed, wheel angle] at the end."""
        ...


class Sensors:
    """Seeded noise and bias of the GPS and twist sensors, in one random stream."""

    def __init__(self, options: PlantOptions) -> None:
        self.options = options
        self._rng = np.random.default_rng(options.seed)

    def pose(self, true_pose: np.ndarray) -> np.ndarray:
        """GPS antenna position and heading with noise (the stream of the old plant)."""
        noise = np.zeros(3)
        if self.options.gps_noise_std > 0.0:
            noise[:2] = self._rng.normal(0.0, self.options.gps_noise_std, 2)
        if self.options.heading_noise_std > 0.0:
            noise[2] = self._rng.normal(0.0, self.options.heading_noise_std)
        return true_pose + noise

    def twist(self, speed: float, yaw_rate: float) -> np.ndarray:
        """Wheel speed and yaw rate with bias and noise."""
        options = self.options
        measured = np.array([speed + options.speed_bias, yaw_rate + options.yaw_rate_bias])
        if options.speed_noise_std > 0.0:
            measured[0] += self._rng.normal(0.0, options.speed_noise_std)
        if options.yaw_rate_noise_std > 0.0:
            measured[1] += self._rng.normal(0.0, options.yaw_rate_noise_std)
        return measured


def clamp_command(command: np.ndarray, speed_limit: float, steering_limit: float,
                  reverse_speed_limit: float = 0.0) -> tuple[np.ndarray, str]:
    """``command`` [v, alpha] within the vehicle's limits, and what was wrong ("" if nothing).

    The vehicle drives at most ``speed_limit`` (m/s) forward and ``reverse_speed_limit``
    backwards (0: forward only), with |alpha| at most ``steering_limit`` (rad): a real drive
    would refuse or saturate anything else.
    """
    speed, steering = float(command[0]), float(command[1])
    clamped = np.array([min(max(speed, -reverse_speed_limit), speed_limit),
                        min(max(steering, -steering_limit), steering_limit)])
    problems = []
    if speed < 0.0 and reverse_speed_limit <= 0.0:
        problems.append(f"speed {speed:.4g} m/s is backwards (the vehicle drives forward only)")
    elif speed < -reverse_speed_limit:
        problems.append(f"speed {speed:.4g} m/s is backwards beyond reverse_speed_limit "
                        f"{reverse_speed_limit:.4g} m/s")
    elif speed > speed_limit:
        problems.append(f"speed {speed:.4g} m/s is above speed_limit {speed_limit:.4g} m/s")
    if abs(steering) > steering_limit:
        problems.append(f"steering {steering:.4g} rad is beyond steering_limit "
                        f"{steering_limit:.4g} rad")
    return clamped, "; ".join(problems)


class CommandQueue:
    """Commands in flight: each reaches the actuators ``delay`` seconds after it was sent."""

    def __init__(self, delay: float, initial: np.ndarray) -> None:
        self.delay = delay
        self._pending: deque[tuple[float, np.ndarray]] = deque()
        self.active = np.asarray(initial, dtype=float).copy()

    def push(self, time: float, command: np.ndarray) -> None:
        """Queue ``command`` sent at ``time`` (s)."""
        self._pending.append((time + self.delay, np.array(command, dtype=float)))

    def at(self, time: float) -> np.ndarray:
        """The command acting at ``time`` (s)."""
        while self._pending and self._pending[0][0] <= time + 1e-9:
            self.active = self._pending.popleft()[1]
        return self.active


def first_order(value: float, target: float, time_constant: float, rate_limit: float,
                dt: float) -> float:
    """``value`` after ``dt`` s of an exact first-order lag towards ``target``, rate-limited."""
    lag = 0.0 if time_constant <= 0.0 else math.exp(-dt / time_constant)
    moved = target + (value - target) * lag
    turn = rate_limit * dt
    return min(max(moved, value - turn), value + turn)


class Plant:
    """The controller's own kinematic antenna model with actuators and sensors.

    ``plant_model: kinematic``. With the default options the speed follows the command at
    once and the steering moves by an exact first-order lag; a speed time constant and an
    acceleration limit make the speed loop first order too.
    """

    def __init__(
        self,
        geometry: VehicleGeometry,
        initial_state: np.ndarray,
        options: PlantOptions = PlantOptions(),
        initial_steering: float = 0.0,
        initial_speed: float = 0.0,
    ) -> None:
        self.geometry = geometry
        self.options = options
        self.state = np.asarray(initial_state, dtype=float).copy()
        self.steering = float(initial_steering)  # actual wheel angle (rad)
        self.speed = float(initial_speed)  # actual rear-axle speed (m/s)
        self.time = 0.0
        self._sensors = Sensors(options)
        self._commands = CommandQueue(options.actuation_delay,
                                      np.array([initial_speed, self.steering]))

    @property
    def _speed_is_ideal(self) -> bool:
        return (self.options.speed_time_constant <= 0.0
                and math.isinf(self.options.acceleration_limit))

    def measure(self) -> np.ndarray:
        """GPS antenna position and heading as a sensor reports them."""
        return self._sensors.pose(self.state)

    def measure_twist(self) -> np.ndarray:
        """Wheel speed (rear axle) and yaw rate ``v tan(alpha) / L`` as sensors report them."""
        yaw_rate = self.geometry.yaw_rate(self.speed, self.steering)
        return self._sensors.twist(self.speed, yaw_rate)

    def command(self, command: np.ndarray) -> None:
        """Queue a command; it reaches the wheels after the actuation delay."""
        self._commands.push(self.time, command)

    def advance(self, duration: float) -> np.ndarray:
        """Integrate ``duration`` seconds; returns the input actually applied at the end."""
        options = self.options
        substeps = max(1, options.substeps)
        dt = duration / substeps
        for _ in range(substeps):
            active = self._commands.at(self.time)
            target_speed = float(active[0]) * options.speed_scale
            target = min(max(float(active[1]), -options.steering_limit), options.steering_limit)
            # Hold each input over the substep at its value mid-way through the lag.
            start = self.steering
            self.steering = first_order(start, target, options.steering_time_constant,
                                        options.steering_rate_limit, dt)
            if self._speed_is_ideal:
                speed = target_speed
                self.speed = speed
            else:
                before = self.speed
                self.speed = first_order(before, target_speed, options.speed_time_constant,
                                         options.acceleration_limit, dt)
                speed = 0.5 * (before + self.speed)
            applied = np.array([speed, 0.5 * (start + self.steering)])
            self.state = rk4_step(self.state, applied, self.geometry, dt)
            self.time += dt
        return np.array([self.speed, self.steering])


@dataclass
class SimulationLog:
    """Everything a run produced, one row per control step; arrays of equal length."""

    times: list[float] = field(default_factory=list)  # s
    states: list[np.ndarray] = field(default_factory=list)  # true antenna states
    measured: list[np.ndarray] = field(default_factory=list)
    commands: list[np.ndarray] = field(default_factory=list)  # [v, alpha] sent
    applied: list[np.ndarray] = field(default_factory=list)  # [v, alpha] at the wheels
    steps: list[TrackingStep] = field(default_factory=list)
    # [wheel speed (m/s, rear axle), yaw rate (rad/s)] the sensors measured at each step: every
    # step of a run that measured the twist (the tracker wanted it, or record_twist), else none.
    twists: list[np.ndarray] = field(default_factory=list)
    # True where the step's QP solution (before clipping) broke a bound or rate limit.
    plan_violations: list[bool] = field(default_factory=list)

    def array(self, name: str) -> np.ndarray:
        """One column as an array."""
        return np.asarray(getattr(self, name), dtype=float)


class Controller(Protocol):
    """What the loop drives: the MPC tracker, or a baseline with the same interface."""

    settings: MpcSettings

    def step(self, time: float, state: np.ndarray) -> TrackingStep:
        """Command for the measured state at ``time``."""
        ...


def _plan_violated(
    step: TrackingStep, settings: MpcSettings, previous: np.ndarray | None,
    elapsed: float | None,
) -> bool:
    """Whether the QP solution behind ``step`` broke a limit; False when there was none."""
    raw = None if step.mpc is None else step.mpc.raw_inputs
    direction = 1 if step.reference is None else step.reference.direction
    return raw is not None and plan_violates_limits(raw, settings, previous, elapsed,
                                                    direction=direction)


def run_closed_loop(
    tracker: Controller,
    plant: SimulatedPlant,
    duration: float,
    control_period: float | None = None,
    until: Callable[[TrackingStep], bool] | None = None,
    record_twist: bool = False,
) -> SimulationLog:
    """Run ``duration`` seconds; the tracker decides every ``control_period`` (default dt).

    ``until(step)`` true ends the run early, after that step's period has been simulated.
    The sensors' twist is measured (and logged, ``log.twists``) when the tracker takes it, or
    with ``record_twist`` also when it does not (as a car's odometry has it anyway).
    """
    period = tracker.settings.step_time if control_period is None else control_period
    log = SimulationLog()
    step_count = int(round(duration / period))
    for k in range(step_count):
        time = k * period
        measured = plant.measure()
        # The rate limits of this step's QP start from the command in force before it.
        previous = getattr(tracker, "previous_command", None)
        uses_twist = bool(getattr(tracker, "use_measured_twist", False))
        twist = plant.measure_twist() if uses_twist or record_twist else None
        if uses_twist:  # odometry with a twist
            step = tracker.step(time, measured, twist)
        else:  # the baselines' laws and the MPC by default: the pose only
            step = tracker.step(time, measured)
        if twist is not None:
            log.twists.append(twist)
        log.times.append(time)
        log.states.append(plant.state.copy())
        log.measured.append(measured)
        log.commands.append(step.command.copy())
        log.steps.append(step)
        log.plan_violations.append(_plan_violated(step, tracker.settings, previous,
                                                  None if k == 0 else period))
        plant.command(step.command)
        log.applied.append(plant.advance(period))
        if until is not None and until(step):
            break
    return log
