# SPDX-License-Identifier: Apache-2.0
"""Plants the controller was not derived from: commonroad-vehicle-models' KS, ST and MB.

The controller is judged on vehicle models from an independent library, wrapped in the same
actuators and sensors as our own kinematic :class:`~mpc_tracker.sim.simulation.Plant`
(``plant_model: kinematic``). The library's right-hand sides are integrated here by RK4 at
``integration_step`` (1 ms) with the inputs held over each step.

Conventions of ``vehiclemodels`` 3.0.2, checked in its installed source:

- Parameters: ``parameters_vehicle1..3()`` (Ford Escort, BMW 320i, VW Vanagon) return an
  OmegaConf-backed object; ``p.a`` / ``p.b`` are the distances (m) from the centre of gravity
  to the front / rear axle, so the wheelbase is ``p.a + p.b`` (vehicle 2: 2.579 m; the KS
  model itself uses ``l = p.a + p.b``). ``p.steering.min/max`` (rad), ``v_min/v_max``
  (rad/s, 0.4 for all three), ``p.longitudinal.a_max`` (m/s^2), ``v_max``, ``v_switch``
  (m/s; above it the positive acceleration is limited to ``a_max v_switch / v``).
- Inputs of every model: ``u = [steering velocity (rad/s), longitudinal acceleration
  (m/s^2)]``; the dynamics clip them themselves (``steering_constraints``,
  ``acceleration_constraints``), so the steering angle never leaves its limits.
- KS (``vehicle_dynamics_ks``): state ``[x, y, delta, v, psi]``, reference point the rear
  axle centre, ``v`` its speed along the heading ``psi``.
- ST (``vehicle_dynamics_st``): state ``[x, y, delta, v, psi, psi_dot, beta]`` at the centre
  of gravity, ``p.b`` ahead of the rear axle; ``v`` is the speed of the centre of gravity and
  ``beta`` its slip angle (velocity direction ``psi + beta``); linear tyres with ``mu`` and
  cornering stiffness from ``p.tire``; below |v| = 0.1 m/s it switches to the kinematic model
  at the centre of gravity. ``init_st`` returns the state as given.
- MB (``vehicle_dynamics_mb``): 29 states from ``init_mb([x, y, delta, v, psi, psi_dot,
  beta], p)``; ``x[0:2]`` the centre of gravity (sprung mass), ``x[2]`` steering, ``x[3]``
  the longitudinal and ``x[10]`` the lateral velocity in the body frame, ``x[4]`` yaw,
  ``x[5]`` yaw rate, ``x[23:27]`` wheel speeds (rad/s); Pacejka tyres. It forbids negative
  wheel spin by editing its argument in place, which an integrator's copy loses: this plant
  clamps the wheel speeds after every step.

The GPS antenna sits on the body at ``(a, b) = (gps_offset_forward, gps_offset_left)`` from
the rear axle centre, whatever the model's reference point; the plant reports the antenna
pose, the rear-axle longitudinal speed (wheel speed) and the yaw rate.

A plant may be another copy of its car: ``yaw_inertia_scale`` multiplies ``p.I_z`` and
``cornering_stiffness_scale`` multiplies ``p.tire.p_ky1``, the tyre's lateral stiffness (ST's
cornering stiffness is ``C_S = -p_ky1 / p_dy1`` times ``mu = p_dy1``; MB's ``K_y = F_z p_ky1``).
Scaling ``p.m`` or ``p.tire.p_dy1`` instead changes nothing in ST (its lateral dynamics see the
mass only through ``m / I_z``, and ``mu`` cancels).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np

from mpc_tracker.control.model import VehicleGeometry
from mpc_tracker.sim.simulation import CommandQueue, Plant, PlantOptions, Sensors, SimulatedPlant

PLANT_MODELS = ("kinematic", "ks", "st", "mb")
VEHICLES = (1, 2, 3)
DEFAULT_OPTIONS = PlantOptions()
WHEELBASE_TOLERANCE = 1e-3  # m a controller's wheelbase may differ from the vehicle's


def vehicle_parameters(vehicle: int) -> Any:
    """The library's parameter set ``parameters_vehicle<vehicle>()``.

    Raises:
        ValueError: not one of vehicles 1, 2, 3.
    """
    if vehicle not in VEHICLES:
        raise ValueError(f"vehicle {vehicle!r} is not one of {', '.join(map(str, VEHICLES))}")
    from vehiclemodels import parameters_vehicle1, parameters_vehicle2, parameters_vehicle3

    module = (parameters_vehicle1, parameters_vehicle2, parameters_vehicle3)[vehicle - 1]
    return getattr(module, f"parameters_vehicle{vehicle}")()


def vehicle_wheelbase(vehicle: int) -> float:
    """Wheelbase ``lf + lr`` (m) of a CommonRoad vehicle."""
    p = vehicle_parameters(vehicle)
    return float(p.a + p.b)


def dynamics_function(model: str) -> Callable[[list[float], list[float], Any], list[float]]:
    """The library's right-hand side ``f(x, u, p)`` of ``ks``, ``st`` or ``mb``."""
    if model == "ks":
        from vehiclemodels.vehicle_dynamics_ks import vehicle_dynamics_ks

        return vehicle_dynamics_ks
    if model == "st":
        from vehiclemodels.vehicle_dynamics_st import vehicle_dynamics_st

        return vehicle_dynamics_st
    if model == "mb":
        from vehiclemodels.vehicle_dynamics_mb import vehicle_dynamics_mb

        return vehicle_dynamics_mb
    raise ValueError(f"plant model {model!r} is not one of ks, st, mb")


def rk4(function: Callable[[np.ndarray], np.ndarray], state: np.ndarray, dt: float
        ) -> np.ndarray:
    """One classical Runge-Kutta step of ``x' = function(x)``."""
    k1 = function(state)
    k2 = function(state + 0.5 * dt * k1)
    k3 = function(state + 0.5 * dt * k2)
    k4 = function(state + dt * k3)
    return state + (dt / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


class CommonRoadPlant:
    """A CommonRoad vehicle model behind a steering servo, a speed loop and sensors.

    ``yaw_inertia_scale`` and ``cornering_stiffness_scale`` multiply the car's ``p.I_z`` and
    ``p.tire.p_ky1`` (1: the library's car). The servo turns the wheels towards the command as
    a first-order lag of
    ``steering_time_constant`` (s), no faster than the vehicle's steering-rate limit (and
    ``steering_rate_limit`` if lower), within its angle limit; the speed loop accelerates the
    rear axle towards the commanded speed with ``speed_time_constant`` within the vehicle's
    acceleration limit. Both give the library its inputs (steering velocity, acceleration).
    """

    def __init__(
        self,
        model: str,
        vehicle: int,
        geometry: VehicleGeometry,
        initial_state: np.ndarray,
        options: PlantOptions = DEFAULT_OPTIONS,
        initial_steering: float = 0.0,
        initial_speed: float = 0.0,
        yaw_inertia_scale: float = 1.0,
        cornering_stiffness_scale: float = 1.0,
    ) -> None:
        self.model = model
        self.vehicle = vehicle
        self.parameters = p = vehicle_parameters(vehicle)  # a fresh copy: ours to change
        if not (yaw_inertia_scale > 0.0 and cornering_stiffness_scale > 0.0):
            raise ValueError(f"yaw inertia and cornering stiffness scales must be positive, got "
                             f"{yaw_inertia_scale} and {cornering_stiffness_scale}")
        p.I_z = float(p.I_z) * yaw_inertia_scale
        p.tire.p_ky1 = float(p.tire.p_ky1) * cornering_stiffness_scale
        self._function = dynamics_function(model)
        self.wheelbase = float(p.a + p.b)  # m
        # Reference point of the library's state, ahead of the rear axle (m).
        self.reference_offset = 0.0 if model == "ks" else float(p.b)
        self.geometry = geometry
        self.options = options
        self.steering_limit = min(float(p.steering.max), -float(p.steering.min),
                                  options.steering_limit)
        self.steering_rate_limit = min(float(p.steering.v_max), -float(p.steering.v_min),
                                       options.steering_rate_limit)
        self.acceleration_limit = min(float(p.longitudinal.a_max), options.acceleration_limit)
        self.time = 0.0
        self._sensors = Sensors(options)
        self._commands = CommandQueue(options.actuation_delay,
                                      np.array([initial_speed, initial_steering]))
        self.x = self._initial_library_state(np.asarray(initial_state, dtype=float),
                                             float(initial_steering), float(initial_speed))

    # -- conversions between the antenna pose and the library's state ----------------------

    def _initial_library_state(self, antenna: np.ndarray, steering: float, speed: float
                               ) -> np.ndarray:
        """Library state at rest or in steady motion with the antenna at ``antenna``."""
        x, y, psi = (float(value) for value in antenna)
        rear = np.array(self.geometry.rear_axle(x, y, psi))
        point = rear + self.reference_offset * np.array([math.cos(psi), math.sin(psi)])
        if self.model == "ks":
            return np.array([point[0], point[1], steering, speed, psi])
        # Steady kinematic motion at the centre of gravity: slip angle and yaw rate.
        beta = math.atan(math.tan(steering) * self.reference_offset / self.wheelbase)
        cog_speed = speed / math.cos(beta)
        yaw_rate = speed * math.tan(steering) / self.wheelbase
        core = [point[0], point[1], steering, cog_speed, psi, yaw_rate, beta]
        if self.model == "st":
            return np.array(core)
        from vehiclemodels.init_mb import init_mb

        return np.array(init_mb(core, self.parameters), dtype=float)

    @property
    def heading(self) -> float:
        """Yaw angle psi (rad) of the body."""
        return float(self.x[4])

    @property
    def rear_axle(self) -> np.ndarray:
        """Rear-axle centre (2,) in the world (m)."""
        psi = self.heading
        return self.x[:2] - self.reference_offset * np.array([math.cos(psi), math.sin(psi)])

    @property
    def state(self) -> np.ndarray:
        """True antenna pose (3,): the body point (a, b) from the rear axle, and the yaw."""
        psi = self.heading
        rear = self.rear_axle
        return np.array([*self.geometry.antenna(float(rear[0]), float(rear[1]), psi), psi])

    @property
    def steering(self) -> float:
        """Wheel angle delta (rad)."""
        return float(self.x[2])

    @property
    def speed(self) -> float:
        """Longitudinal speed (m/s) of the rear axle (the body-frame x velocity)."""
        return self._speed_of(self.x)

    def _speed_of(self, x: np.ndarray) -> float:
        if self.model == "st":
            return float(x[3] * math.cos(x[6]))
        return float(x[3])

    @property
    def yaw_rate(self) -> float:
        """psi_dot (rad/s)."""
        if self.model == "ks":
            return float(self.x[3] * math.tan(self.x[2]) / self.wheelbase)
        return float(self.x[5])

    # -- the plant interface ---------------------------------------------------------------

    def measure(self) -> np.ndarray:
        """GPS antenna position and heading as a sensor reports them."""
        return self._sensors.pose(self.state)

    def measure_twist(self) -> np.ndarray:
        """Wheel speed (rear axle) and IMU yaw rate as sensors report them."""
        return self._sensors.twist(self.speed, self.yaw_rate)

    def command(self, command: np.ndarray) -> None:
        """Queue ``[v, alpha]``; it reaches the actuators after the actuation delay."""
        self._commands.push(self.time, command)

    def actuator_inputs(self, x: np.ndarray, command: np.ndarray, dt: float) -> list[float]:
        """Library inputs [steering velocity, acceleration] the servo and speed loop give.

        A function of the state ``x``: evaluated at every RK4 stage, so the servo loops are
        integrated as part of the dynamics (``dt`` only bounds the time constants from below).
        """
        options = self.options
        limit = self.steering_limit
        target = min(max(float(command[1]), -limit), limit)
        tau = max(options.steering_time_constant, dt)
        rate_limit = self.steering_rate_limit
        rate = min(max((target - float(x[2])) / tau, -rate_limit), rate_limit)
        target_speed = float(command[0]) * options.speed_scale
        tau_v = max(options.speed_time_constant, dt)
        accel_limit = self.acceleration_limit
        acceleration = (target_speed - self._speed_of(x)) / tau_v
        return [rate, min(max(acceleration, -accel_limit), accel_limit)]

    def advance(self, duration: float) -> np.ndarray:
        """Integrate ``duration`` s in RK4 steps of about ``integration_step``."""
        steps = max(1, int(math.ceil(duration / self.options.integration_step - 1e-9)))
        dt = duration / steps
        function, p = self._function, self.parameters

        def derivative(x: np.ndarray, command: np.ndarray) -> np.ndarray:
            return np.asarray(function(x.tolist(), self.actuator_inputs(x, command, dt), p))

        for _ in range(steps):
            command = self._commands.at(self.time)
            self.x = rk4(lambda x, c=command: derivative(x, c), self.x, dt)
            if self.model == "mb":  # the library forbids negative wheel spin by editing x
                np.maximum(self.x[23:27], 0.0, out=self.x[23:27])
            self.time += dt
        return np.array([self.speed, self.steering])


def plant_options_from(values: Mapping[str, Any], **overrides: Any) -> PlantOptions:
    """Plant options from schema values (``plant_*``); 0 limits mean none."""
    def limit(name: str) -> float:
        return float(values[name]) or math.inf

    options = dict(
        substeps=int(values["plant_substeps"]),
        gps_noise_std=float(values["plant_gps_noise_std"]),
        heading_noise_std=float(values["plant_heading_noise_std"]),
        actuation_delay=float(values["plant_actuation_delay"]),
        steering_time_constant=float(values["plant_steering_time_constant"]),
        speed_scale=float(values["plant_speed_scale"]),
        steering_rate_limit=limit("plant_steering_rate_limit"),
        seed=int(values["plant_seed"]),
        speed_time_constant=float(values["plant_speed_time_constant"]),
        acceleration_limit=limit("plant_acceleration_limit"),
        steering_limit=limit("plant_steering_limit"),
        integration_step=float(values["plant_integration_step"]),
        speed_noise_std=float(values["plant_speed_noise_std"]),
        speed_bias=float(values["plant_speed_bias"]),
        yaw_rate_noise_std=float(values["plant_yaw_rate_noise_std"]),
        yaw_rate_bias=float(values["plant_yaw_rate_bias"]),
    )
    options.update(overrides)
    return PlantOptions(**options)


def make_plant(
    model: str,
    vehicle: int,
    geometry: VehicleGeometry,
    initial_state: np.ndarray,
    options: PlantOptions = DEFAULT_OPTIONS,
    initial_steering: float = 0.0,
    initial_speed: float = 0.0,
    yaw_inertia_scale: float = 1.0,
    cornering_stiffness_scale: float = 1.0,
) -> SimulatedPlant:
    """The plant ``model`` (kinematic, ks, st, mb) starting with the antenna at ``initial_state``.

    ``vehicle`` picks the CommonRoad parameter set; the kinematic plant uses ``geometry``.
    The scales multiply the car's yaw inertia and tyre cornering stiffness (ST and MB; KS and
    the kinematic plant have neither and ignore them).

    Raises:
        ValueError: unknown model or vehicle, or a geometry whose wheelbase is not the
            vehicle's (the controller would be built on another car).
    """
    if model == "kinematic":
        return Plant(geometry, initial_state, options, initial_steering, initial_speed)
    if model not in PLANT_MODELS:
        raise ValueError(f"plant model {model!r} is not one of {', '.join(PLANT_MODELS)}")
    wheelbase = vehicle_wheelbase(vehicle)
    if abs(geometry.wheelbase - wheelbase) > WHEELBASE_TOLERANCE:
        raise ValueError(
            f"wheelbase {geometry.wheelbase:g} m is not vehicle {vehicle}'s {wheelbase:.4f} m "
            f"(lf + lr): use config/vehicle_{vehicle}.yaml"
        )
    return CommonRoadPlant(model, vehicle, geometry, initial_state, options, initial_steering,
                           initial_speed, yaw_inertia_scale, cornering_stiffness_scale)


def plant_from_values(values: Mapping[str, Any], geometry: VehicleGeometry,
                      initial_state: np.ndarray, options: PlantOptions | None = None,
                      initial_steering: float = 0.0, initial_speed: float = 0.0
                      ) -> SimulatedPlant:
    """The plant schema values name (``plant_model``, ``vehicle``, ``plant_*``).

    ``options`` replace the values' sensor and actuator options (``plant_options_from``); the
    car's own scales (``plant_yaw_inertia_scale``, ``plant_cornering_stiffness_scale``) are
    always the values'.
    """
    return make_plant(str(values["plant_model"]), int(values["vehicle"]), geometry,
                      initial_state, options or plant_options_from(values), initial_steering,
                      initial_speed,
                      yaw_inertia_scale=float(values["plant_yaw_inertia_scale"]),
                      cornering_stiffness_scale=float(values["plant_cornering_stiffness_scale"]))
