# SPDX-License-Identifier: Apache-2.0
"""The closed loop without ROS: the tracker drives a simulated plant.

The plant integrates the nonlinear model with RK4 substeps. Disturbances for robustness
studies: GPS position and heading noise (seeded), a pure actuation delay, a first-order
steering lag, a steering-rate limit of the actuator and a speed scale error.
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
from mpc_tracker.control.tracker import TrackingStep


@dataclass(frozen=True)
class PlantOptions:
    """How the simulated vehicle differs from the controller's ideal model."""

    substeps: int = 10  # RK4 substeps per control period
    gps_noise_std: float = 0.0  # m, on each antenna coordinate
    heading_noise_std: float = 0.0  # rad
    actuation_delay: float = 0.0  # s from command to wheels
    steering_time_constant: float = 0.0  # s, first-order lag of the steering angle
    speed_scale: float = 1.0  # actual speed = speed_scale * commanded speed
    steering_rate_limit: float = math.inf  # rad/s the steering actuator can turn at most
    seed: int = 0


class Plant:
    """The simulated vehicle: true antenna state, actuator state and sensor model."""

    def __init__(
        self,
        geometry: VehicleGeometry,
        initial_state: np.ndarray,
        options: PlantOptions = PlantOptions(),
        initial_steering: float = 0.0,
    ) -> None:
        self.geometry = geometry
        self.options = options
        self.state = np.asarray(initial_state, dtype=float).copy()
        self.steering = float(initial_steering)  # actual wheel angle (rad)
        self.time = 0.0
        self._rng = np.random.default_rng(options.seed)
        self._pending: deque[tuple[float, np.ndarray]] = deque()
        self._active = np.array([0.0, self.steering])

    def measure(self) -> np.ndarray:
        """GPS antenna position and heading as a sensor reports them."""
        noise = np.zeros(3)
        if self.options.gps_noise_std > 0.0:
            noise[:2] = self._rng.normal(0.0, self.options.gps_noise_std, 2)
        if self.options.heading_noise_std > 0.0:
            noise[2] = self._rng.normal(0.0, self.options.heading_noise_std)
        return self.state + noise

    def command(self, command: np.ndarray) -> None:
        """Queue a command; it reaches the wheels after the actuation delay."""
        self._pending.append((self.time + self.options.actuation_delay, np.array(command)))

    def advance(self, duration: float) -> np.ndarray:
        """Integrate ``duration`` seconds; returns the input actually applied at the end."""
        substeps = max(1, self.options.substeps)
        dt = duration / substeps
        tau = self.options.steering_time_constant
        lag = 0.0 if tau <= 0.0 else math.exp(-dt / tau)
        for _ in range(substeps):
            while self._pending and self._pending[0][0] <= self.time + 1e-9:
                self._active = self._pending.popleft()[1]
            speed = self._active[0] * self.options.speed_scale
            target = float(self._active[1])
            # Hold the steering over the substep at its value mid-way through the lag.
            start = self.steering
            self.steering = target + (start - target) * lag
            turn = self.options.steering_rate_limit * dt
            self.steering = min(max(self.steering, start - turn), start + turn)
            applied = np.array([speed, 0.5 * (start + self.steering)])
            self.state = rk4_step(self.state, applied, self.geometry, dt)
            self.time += dt
        return np.array([speed, self.steering])


@dataclass
class SimulationLog:
    """Everything a run produced, one row per control step; arrays of equal length."""

    times: list[float] = field(default_factory=list)  # s
    states: list[np.ndarray] = field(default_factory=list)  # true antenna states
    measured: list[np.ndarray] = field(default_factory=list)
    commands: list[np.ndarray] = field(default_factory=list)  # [v, alpha] sent
    applied: list[np.ndarray] = field(default_factory=list)  # [v, alpha] at the wheels
    steps: list[TrackingStep] = field(default_factory=list)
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
    return raw is not None and plan_violates_limits(raw, settings, previous, elapsed)


def run_closed_loop(
    tracker: Controller,
    plant: Plant,
    duration: float,
    control_period: float | None = None,
    until: Callable[[TrackingStep], bool] | None = None,
) -> SimulationLog:
    """Run ``duration`` seconds; the tracker decides every ``control_period`` (default dt).

    ``until(step)`` true ends the run early, after that step's period has been simulated.
    """
    period = tracker.settings.step_time if control_period is None else control_period
    log = SimulationLog()
    step_count = int(round(duration / period))
    for k in range(step_count):
        time = k * period
        measured = plant.measure()
        # The rate limits of this step's QP start from the command in force before it.
        previous = getattr(tracker, "previous_command", None)
        step = tracker.step(time, measured)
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
