# SPDX-License-Identifier: Apache-2.0
"""Actuator identification from bags: speed loop, steering servo, delay, offset, speed scale.

A bag's commands (``cmd_vel`` TwistStamped or unstamped Twist, or ``ackermann_cmd``
AckermannDriveStamped) drive a
response model that is compared with the bag's odometry twist (wheel speed and yaw rate at the
rear axle, from the antenna's twist; from the poses when the odometry carries no twist):

- speed: ``v = speed_scale * lag(v_c(t - delay); speed_time_constant)``
- steering: ``delta = lag(alpha_c(t - delay); steering_time_constant) + steering_offset``
- yaw rate: ``w = v_measured tan(delta) / L`` (the vehicle's wheelbase)

That yaw rate is the kinematic one: the tyres roll without slip. A tyre turns only by
slipping, and its slip (and the lag it adds to the yaw rate) grows with the lateral
acceleration; the fit would read it as servo lag. So samples where the measured lateral
acceleration ``|v w|`` exceeds :data:`KINEMATIC_LATERAL_ACCELERATION` are left out of the
residuals (the model still runs through them). Measured on 14 bags of CommonRoad's ST and MB
plants whose drive had left the path (docs/identify.md): without it a 0.175 s servo came out
at 1.691 s; with it, at 0.122 s.

``lag(u; tau)`` is a first-order lag of the zero-order-held command, integrated exactly on a
fine grid with the command averaged over each grid step (so the response is continuous in the
delay). ``scipy.optimize.least_squares`` fits the parameters within bounds to the residuals,
each channel weighted by its own RMS residual (a second pass); the standard deviations come
from the Jacobian, ``cov = s^2 (J^T J)^-1``. They assume white residuals: a model that misses
something (tyre slip, an unmodelled speed controller) leaves correlated residuals, and then
the true uncertainty is larger than reported.

A parameter the bags do not excite is refused with the reason and what to record
(:class:`NotIdentifiableError`): a straight line says nothing about the steering servo, a
constant speed nothing about the speed loop. No ROS import here.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from mpc_tracker.bag import BagError, BagReader
from mpc_tracker.control.model import VehicleGeometry
from mpc_tracker.control.vehicle_frame import antenna_motion, steering_of
from mpc_tracker.messages import ackermann_input, planar_twist, pose_state, stamp_nanoseconds

TWIST_COMMAND_TYPE = "geometry_msgs/msg/TwistStamped"
UNSTAMPED_TWIST_COMMAND_TYPE = "geometry_msgs/msg/Twist"  # command_type twist, Jazzy's Nav2
ACKERMANN_COMMAND_TYPE = "ackermann_msgs/msg/AckermannDriveStamped"
ODOMETRY_TYPE = "nav_msgs/msg/Odometry"
COMMAND_TYPES = (ACKERMANN_COMMAND_TYPE, TWIST_COMMAND_TYPE,
                 UNSTAMPED_TWIST_COMMAND_TYPE)  # preferred first

# What is fitted, in the order of the parameter vector. The first three are the controller's
# ROS parameters; the controller has none for the offset and the scale.
PARAMETERS = ("speed_time_constant", "steering_time_constant", "delay_compensation",
              "steering_offset", "speed_scale")
UNITS = {"speed_time_constant": "s", "steering_time_constant": "s", "delay_compensation": "s",
         "steering_offset": "rad", "speed_scale": ""}
LOWER = {"speed_time_constant": 0.0, "steering_time_constant": 0.0, "delay_compensation": 0.0,
         "steering_offset": -0.2, "speed_scale": 0.5}
UPPER = {"speed_time_constant": 5.0, "steering_time_constant": 5.0, "delay_compensation": 2.0,
         "steering_offset": 0.2, "speed_scale": 2.0}
NEUTRAL = {"speed_time_constant": 0.0, "steering_time_constant": 0.0, "delay_compensation": 0.0,
           "steering_offset": 0.0, "speed_scale": 1.0}

GRID_STEP = 0.002  # s, integration grid of the response model
MOVING_SPEED = 0.5  # m/s: above it the yaw rate tells the steering angle
MIN_MOVING_TIME = 2.0  # s of motion above MOVING_SPEED the bags need at all
MIN_STEERING_SPAN = 0.02  # rad the steering command must span while moving (servo constant)
# s the steering command is averaged over before its span is taken: a turn, not the jitter a
# feedback loop steers against GPS noise on a straight (vehicle 2, 7 mm of noise, 4 m/s:
# 0.021 rad raw, which let a straight line's servo be "identified" 50 % off).
STEERING_SPAN_TIME = 0.5
MIN_SPEED_SPAN = 0.5  # m/s the speed command must span (speed-loop constant)
# m/s^2: above it the tyres' slip shows in the yaw rate (about 0.1 g; see the module docstring).
KINEMATIC_LATERAL_ACCELERATION = 1.0
# A fitted value is undetermined when its standard deviation exceeds
# max(UNDETERMINED_RELATIVE * |value|, UNDETERMINED_ABSOLUTE[name]). A delay fitted at
# 0 +- 0.02 s is refused too, although it looks "known to be short": on the plant family's
# lane change (docs/plant_family.md) keeping such delays identified 6 more of 90 samples, and
# one of them (true delay 0.081 s, its lag taken up by a 0.19 s servo for 0.07) then ran at
# 1.42 x the best baseline, 16.8 cm max, where the shipped file ran at 0.39 x.
UNDETERMINED_RELATIVE = 0.5
UNDETERMINED_ABSOLUTE = {"speed_time_constant": 0.02, "steering_time_constant": 0.02,
                         "delay_compensation": 0.02, "steering_offset": 0.01, "speed_scale": 0.05}
# First-pass channel weights (typical residuals): speed (m/s), yaw rate (rad/s).
NOMINAL_SPEED_RESIDUAL = 0.05
NOMINAL_YAW_RATE_RESIDUAL = 0.01
# Floors of the second-pass weights, so a noise-free simulated bag does not divide by zero.
SPEED_RESIDUAL_FLOOR = 1e-4
YAW_RATE_RESIDUAL_FLOOR = 1e-5
DELAY_STARTS = (0.0, 0.1, 0.25)  # s: the fit starts from each and keeps the best


class IdentificationError(Exception):
    """Bags that cannot be identified from; the message says why in one line."""


class NotIdentifiableError(IdentificationError):
    """Parameters the bags do not excite; ``reasons`` maps each to why and what to record."""

    def __init__(self, reasons: Mapping[str, str]) -> None:
        self.reasons = dict(reasons)
        grouped: dict[str, list[str]] = {}
        for name, why in self.reasons.items():
            grouped.setdefault(why, []).append(name)
        super().__init__("; ".join(f"cannot identify {', '.join(names)}: {why}"
                                   for why, names in grouped.items()))


# -- reading a bag ------------------------------------------------------------------------------
@dataclass(frozen=True)
class BagSeries:
    """Commands and measured motion of one bag, times in seconds from the bag's first message.

    ``commands`` ``(K, 2)`` [v (m/s, rear axle), alpha (rad)] sent at ``command_times`` (K,);
    ``speeds`` (m/s, rear axle) and ``yaw_rates`` (rad/s) ``(M,)`` measured at ``times`` (M,),
    with the antenna ``poses`` ``(M, 3)``.
    """

    source: str
    command_topic: str
    command_type: str
    odometry_topic: str
    command_times: np.ndarray
    commands: np.ndarray
    times: np.ndarray
    speeds: np.ndarray
    yaw_rates: np.ndarray
    poses: np.ndarray
    twist_source: str  # "odometry", or "poses" when the odometry carried no twist
    custom_data: dict[str, str] = field(default_factory=dict)

    @property
    def moving(self) -> np.ndarray:
        """Samples (M,) where the rear axle moves faster than MOVING_SPEED."""
        return np.abs(self.speeds) > MOVING_SPEED

    @property
    def kinematic(self) -> np.ndarray:
        """Samples (M,) the kinematic model explains: lateral acceleration within the limit."""
        return np.abs(self.speeds * self.yaw_rates) <= KINEMATIC_LATERAL_ACCELERATION


def _last_name(topic: str) -> str:
    return topic.rstrip("/").rsplit("/", 1)[-1]


def _pick_topic(topics: Mapping[str, str], types: Sequence[str], preferred: Sequence[str],
                given: str | None, what: str, where: Path) -> str:
    """The topic of one of ``types``: ``given``, else one named ``preferred``, else the only one."""
    if given is not None:
        name = given if given.startswith("/") else f"/{given}"
        if name not in topics:
            raise IdentificationError(f"bag {where} has no topic {name}")
        if topics[name] not in types:
            raise IdentificationError(f"bag {where}: {name} is a {topics[name]}, not a "
                                      f"{' or '.join(types)}")
        return name
    for message_type in types:
        candidates = sorted(t for t, kind in topics.items() if kind == message_type)
        named = [t for t in candidates if _last_name(t) in preferred]
        if named:
            return named[0]
        if len(candidates) == 1:
            return candidates[0]
        if candidates:
            raise IdentificationError(
                f"bag {where} has several {message_type} topics ({', '.join(candidates)}): "
                f"name the {what} topic")
    raise IdentificationError(f"bag {where} has no {what} ({' or '.join(types)} topic)")


def _fill_steering(steering: np.ndarray) -> np.ndarray:
    """Steering with standstill gaps (NaN) held from before; leading ones from after."""
    filled = steering.copy()
    known = np.flatnonzero(np.isfinite(filled))
    if known.size == 0:
        return np.zeros_like(filled)
    index = np.maximum.accumulate(np.where(np.isfinite(filled), np.arange(len(filled)), -1))
    index[index < 0] = known[0]
    return filled[index]


def _twist_from_poses(times: np.ndarray, poses: np.ndarray, geometry: VehicleGeometry
                      ) -> tuple[np.ndarray, np.ndarray]:
    """Rear-axle speed and yaw rate differentiated from antenna poses (no twist recorded)."""
    heading = np.unwrap(poses[:, 2])
    yaw_rate = np.gradient(heading, times)
    vx, vy = np.gradient(poses[:, 0], times), np.gradient(poses[:, 1], times)
    forward = vx * np.cos(heading) + vy * np.sin(heading)
    return forward + geometry.gps_offset_left * yaw_rate, yaw_rate


def read_bag_series(path: str | Path, geometry: VehicleGeometry, *,
                    odometry_point: str = "antenna", command_topic: str | None = None,
                    odometry_topic: str | None = None) -> BagSeries:
    """Commands and odometry of a bag (the project's bag reader), converted to the rear axle.

    Commands: AckermannDriveStamped (``ackermann_cmd``) if the bag has them, else TwistStamped,
    else unstamped Twist (``cmd_vel``: alpha = atan(w L / v), held at standstill). Odometry:
    the topic named ``odom``. Its twist is the antenna's (``odometry_point`` antenna) or the
    rear axle's (``base_link``). Times are the header stamps, or the log times if any stamp
    is zero or the commands are unstamped (one clock for both: the recorder's); a repeated
    stamp counts once. Raises IdentificationError (BagError's reasons included).
    """
    try:
        with BagReader(path) as reader:
            directory = reader.directory
            topics = {name: topic.message_type for name, topic in reader.topics.items()}
            commands_name = _pick_topic(topics, COMMAND_TYPES, ("ackermann_cmd", "cmd_vel"),
                                        command_topic, "command", directory)
            odometry_name = _pick_topic(topics, (ODOMETRY_TYPE,), ("odom",), odometry_topic,
                                        "odometry", directory)
            command_type = topics[commands_name]
            command_rows: dict[int, tuple[int, float, float]] = {}
            odometry_rows: dict[int, tuple[int, list[float]]] = {}
            stamped = command_type != UNSTAMPED_TWIST_COMMAND_TYPE
            for message, msg in reader.decoded([commands_name, odometry_name]):
                if message.topic == commands_name and not stamped:
                    stamp = message.log_time_ns  # no header: when it was recorded
                else:
                    stamp = stamp_nanoseconds(msg.header.stamp)
                if message.topic == commands_name:
                    if command_type == ACKERMANN_COMMAND_TYPE:
                        speed, steering = (float(v) for v in ackermann_input(msg.drive))
                    else:
                        speed, _, yaw_rate = planar_twist(msg.twist if stamped else msg)
                        steering = steering_of(speed, yaw_rate, geometry.wheelbase, math.nan)
                    command_rows.setdefault(stamp, (message.log_time_ns, speed, steering))
                else:
                    odometry_rows.setdefault(stamp, (message.log_time_ns, [
                        *pose_state(msg.pose.pose), *planar_twist(msg.twist.twist)]))
            custom = dict(reader.metadata.custom_data or {})
    except BagError as error:
        raise IdentificationError(str(error)) from None
    if not command_rows:
        raise IdentificationError(f"bag {directory} has no messages on {commands_name}")
    if len(odometry_rows) < 10:
        raise IdentificationError(f"bag {directory} has {len(odometry_rows)} odometry messages "
                                  f"on {odometry_name} (at least 10 needed)")
    use_stamps = stamped and 0 not in command_rows and 0 not in odometry_rows

    def ordered(rows: Mapping[int, tuple]) -> tuple[np.ndarray, list[tuple]]:
        items = sorted(rows.items(), key=lambda item: item[0] if use_stamps else item[1][0])
        times = np.array([stamp if use_stamps else row[0] for stamp, row in items], dtype=float)
        return times, [row for _, row in items]

    command_ns, commands = ordered(command_rows)
    odometry_ns, odometry = ordered(odometry_rows)
    start = min(command_ns[0], odometry_ns[0])
    command_times = (command_ns - start) * 1e-9
    times = (odometry_ns - start) * 1e-9
    command_array = np.array([[row[1], row[2]] for row in commands], dtype=float)
    command_array[:, 1] = _fill_steering(command_array[:, 1])
    values = np.array([row[1] for row in odometry], dtype=float)
    poses, twists = values[:, :3], values[:, 3:]
    if not (np.all(np.isfinite(command_array)) and np.all(np.isfinite(values))):
        raise IdentificationError(f"bag {directory}: commands or odometry contain NaN or Inf")
    if np.any(np.diff(times) <= 0.0) or np.any(np.diff(command_times) < 0.0):
        raise IdentificationError(f"bag {directory}: odometry times do not increase")
    if np.any(twists != 0.0):
        source = "odometry"
        yaw_rates = twists[:, 2]
        if odometry_point == "base_link":
            speeds = twists[:, 0]
        else:
            speeds = np.array([antenna_motion(vx, w, geometry)[0] for vx, _, w in twists])
    else:
        source = "poses"
        speeds, yaw_rates = _twist_from_poses(times, poses, geometry)
    return BagSeries(str(directory), commands_name, command_type, odometry_name, command_times,
                     command_array, times, speeds, yaw_rates, poses, source, custom)


# -- the response model -------------------------------------------------------------------------
class _Channel:
    """One zero-order-held command sequence, as its running integral for delayed averages."""

    def __init__(self, times: np.ndarray, values: np.ndarray) -> None:
        self.times = times
        self.values = values
        self.integral = np.concatenate(([0.0], np.cumsum(values[:-1] * np.diff(times))))

    def integral_at(self, query: np.ndarray) -> np.ndarray:
        """Integral of the command from its first time to ``query`` (held beyond both ends)."""
        times, values = self.times, self.values
        result = np.interp(query, times, self.integral)
        before, after = query < times[0], query > times[-1]
        result[before] = values[0] * (query[before] - times[0])
        result[after] = self.integral[-1] + values[-1] * (query[after] - times[-1])
        return result

    def delayed_averages(self, grid: np.ndarray, delay: float, step: float) -> np.ndarray:
        """The command ``delay`` s late, averaged over each grid step ``[g, g + step]``."""
        ends = self.integral_at(np.append(grid, grid[-1] + step) - delay)
        return np.diff(ends) / step


def first_order_lag(inputs: np.ndarray, time_constant: float, step: float, initial: float,
                    rate_limit: float = math.inf) -> np.ndarray:
    """States ``(n + 1,)`` of ``tau y' = u - y`` from ``initial``, ``inputs`` (n,) held per step.

    Each step is the exact lag, its change then limited to ``rate_limit * step`` (as the
    simulated actuators move); where the limit never binds that is the linear filter.
    """
    from scipy.signal import lfilter

    if time_constant <= 1e-9:
        states = np.concatenate(([initial], inputs))
        decay = 0.0
    else:
        decay = math.exp(-step / time_constant)
        following, _ = lfilter([1.0 - decay], [1.0, -decay], inputs, zi=[decay * initial])
        states = np.concatenate(([initial], following))
    if not math.isfinite(rate_limit):
        return states
    turn = rate_limit * step
    fast = np.flatnonzero(np.abs(np.diff(states)) > turn * (1.0 + 1e-9))
    if fast.size == 0:
        return states
    value = float(states[fast[0]])
    tail = inputs[fast[0]:].tolist()
    for k, target in enumerate(tail, start=fast[0] + 1):
        moved = target + (value - target) * decay
        value = min(max(moved, value - turn), value + turn)
        states[k] = value
    return states


@dataclass(frozen=True)
class Response:
    """The model's wheel speed (m/s) and steering angle (rad) at a series' odometry times."""

    speeds: np.ndarray
    steering: np.ndarray


class ResponseModel:
    """The response of one bag's vehicle to its recorded commands, for given parameters."""

    def __init__(self, series: BagSeries, step: float = GRID_STEP,
                 acceleration_limit: float = math.inf,
                 steering_rate_limit: float = math.inf) -> None:
        self.series = series
        self.step = step
        self.acceleration_limit = acceleration_limit  # m/s^2 the speed loop reaches at most
        self.steering_rate_limit = steering_rate_limit  # rad/s the servo turns at most
        count = int(math.ceil((series.times[-1] - series.times[0]) / step))
        self.grid = series.times[0] + step * np.arange(count + 1)
        self.speed_command = _Channel(series.command_times, series.commands[:, 0])
        self.steering_command = _Channel(series.command_times, series.commands[:, 1])

    def grid_response(self, parameters: Mapping[str, float]) -> tuple[np.ndarray, np.ndarray]:
        """Speed (m/s) and steering (rad) on the model's grid for ``parameters``."""
        series, grid, step = self.series, self.grid[:-1], self.step
        delay = float(parameters["delay_compensation"])
        scale = float(parameters["speed_scale"])
        speed_inputs = self.speed_command.delayed_averages(grid, delay, step)
        steering_inputs = self.steering_command.delayed_averages(grid, delay, step)
        speed = scale * first_order_lag(speed_inputs, parameters["speed_time_constant"], step,
                                        series.speeds[0] / scale,
                                        self.acceleration_limit / scale)
        steering = first_order_lag(steering_inputs, parameters["steering_time_constant"], step,
                                   float(steering_inputs[0]), self.steering_rate_limit)
        return speed, steering + float(parameters["steering_offset"])

    def response(self, parameters: Mapping[str, float]) -> Response:
        """Speed and steering at the odometry times for ``parameters`` (names of PARAMETERS)."""
        speed, steering = self.grid_response(parameters)
        times = self.series.times
        return Response(np.interp(times, self.grid, speed), np.interp(times, self.grid, steering))

    def window_means(self, values: np.ndarray) -> np.ndarray:
        """Means of grid ``values`` over the windows of np.gradient at the odometry times.

        A speed or yaw rate differentiated from poses is the mean over such a window, not the
        value at its centre: the model is compared with it averaged the same way.
        """
        times = self.series.times
        integral = np.concatenate(([0.0], np.cumsum(0.5 * (values[1:] + values[:-1])
                                                    * self.step)))
        low = times[np.maximum(np.arange(len(times)) - 1, 0)]
        high = times[np.minimum(np.arange(len(times)) + 1, len(times) - 1)]
        return ((np.interp(high, self.grid, integral) - np.interp(low, self.grid, integral))
                / (high - low))

    def residuals(self, parameters: Mapping[str, float], wheelbase: float
                  ) -> tuple[np.ndarray, np.ndarray]:
        """Speed (m/s) and yaw-rate (rad/s) residuals, model minus measurement.

        Zero where the series is not :attr:`BagSeries.kinematic` (left out of the fit).
        """
        series = self.series
        kept = series.kinematic
        if series.twist_source == "poses":
            speed, steering = self.grid_response(parameters)
            yaw_rate = speed * np.tan(steering) / wheelbase
            return (kept * (self.window_means(speed) - series.speeds),
                    kept * (self.window_means(yaw_rate) - series.yaw_rates))
        model = self.response(parameters)
        yaw_rate = series.speeds * np.tan(model.steering) / wheelbase
        return kept * (model.speeds - series.speeds), kept * (yaw_rate - series.yaw_rates)


# -- excitation and the fit ---------------------------------------------------------------------
def _smoothed(times: np.ndarray, values: np.ndarray, window: float) -> np.ndarray:
    """``values`` at ``times`` (s), each the mean of those within ``window`` / 2 of it."""
    totals = np.concatenate([[0.0], np.cumsum(values)])
    first = np.searchsorted(times, times - 0.5 * window, side="left")
    last = np.searchsorted(times, times + 0.5 * window, side="right")
    means: np.ndarray = (totals[last] - totals[first]) / (last - first)
    return means


def excitation_problems(series: Sequence[BagSeries]) -> dict[str, str]:
    """Why each parameter the bags cannot identify cannot be (parameters they can are absent)."""
    dt = float(np.median(np.concatenate([np.diff(s.times) for s in series])))
    moving_time = sum(int(np.count_nonzero(s.moving)) for s in series) * dt
    if moving_time < MIN_MOVING_TIME:
        why = (f"the vehicle moves faster than {MOVING_SPEED:g} m/s for only {moving_time:.1f} s "
               f"(at least {MIN_MOVING_TIME:g} s needed): record it driving")
        return dict.fromkeys(PARAMETERS, why)
    gentle_time = sum(int(np.count_nonzero(s.moving & s.kinematic)) for s in series) * dt
    if gentle_time < MIN_MOVING_TIME:
        why = (f"the vehicle turns harder than {KINEMATIC_LATERAL_ACCELERATION:g} m/s^2 for all "
               f"but {gentle_time:.1f} s of its {moving_time:.1f} s moving (at least "
               f"{MIN_MOVING_TIME:g} s gentler needed: the tyres slip there, which the model "
               f"lacks): record gentler turns or a lower speed")
        return dict.fromkeys(PARAMETERS, why)
    problems: dict[str, str] = {}
    steering = np.concatenate([_smoothed(s.times, np.interp(s.times, s.command_times,
                                                            s.commands[:, 1]),
                                         STEERING_SPAN_TIME)[s.moving] for s in series])
    steering_span = float(np.percentile(steering, 98) - np.percentile(steering, 2))
    speeds = np.concatenate([s.commands[:, 0] for s in series])
    speed_span = float(np.percentile(speeds, 98) - np.percentile(speeds, 2))
    if steering_span < MIN_STEERING_SPAN:
        problems["steering_time_constant"] = (
            f"the bag is a straight line (the steering command spans {steering_span:.3f} rad "
            f"while moving, at least {MIN_STEERING_SPAN:g} rad needed): record turns, a lane "
            f"change or a slalom")
    if speed_span < MIN_SPEED_SPAN:
        problems["speed_time_constant"] = (
            f"the speed command holds at {float(np.median(speeds)):.2f} m/s (spans "
            f"{speed_span:.2f} m/s, at least {MIN_SPEED_SPAN:g} m/s needed): record a start "
            f"from rest, a stop or speed steps")
    if steering_span < MIN_STEERING_SPAN and speed_span < MIN_SPEED_SPAN:
        problems["delay_compensation"] = ("neither the speed nor the steering command changes: "
                                          "record speed steps or turns")
    return problems


@dataclass(frozen=True)
class Estimate:
    """One parameter: its value and one standard deviation (0 for a held value)."""

    name: str
    value: float
    std: float
    identified: bool  # False: held at the given value, not fitted

    @property
    def unit(self) -> str:
        """Unit of the value ("" for the speed scale)."""
        return UNITS[self.name]

    @property
    def undetermined(self) -> bool:
        """A fitted value whose uncertainty is as large as itself (or than its floor)."""
        limit = max(UNDETERMINED_RELATIVE * abs(self.value), UNDETERMINED_ABSOLUTE[self.name])
        return self.identified and not self.std <= limit


@dataclass(frozen=True)
class Identification:
    """What the fit found, and how well the model then explains the bags."""

    estimates: dict[str, Estimate]
    speed_rms: float  # m/s, RMS of the speed residual
    yaw_rate_rms: float  # rad/s, RMS of the yaw-rate residual
    samples: int  # odometry samples fitted (within KINEMATIC_LATERAL_ACCELERATION)
    cost: float  # final weighted least-squares cost, 0.5 sum r^2
    evaluations: int  # residual evaluations of the optimiser
    sources: list[str]
    turning: int = 0  # odometry samples left out: beyond KINEMATIC_LATERAL_ACCELERATION

    def value(self, name: str) -> float:
        """The fitted or held value of ``name``."""
        return self.estimates[name].value


def identify(
    series: Sequence[BagSeries],
    wheelbase: float,
    fit: Iterable[str] = PARAMETERS,
    held: Mapping[str, float] | None = None,
    acceleration_limit: float = math.inf,
    steering_rate_limit: float = math.inf,
) -> Identification:
    """Fit ``fit`` (names of PARAMETERS) to the bags; the others are held at ``held``.

    The vehicle's ``acceleration_limit`` (m/s^2) and ``steering_rate_limit`` (rad/s) bound the
    modelled speed loop and servo, as a real car's (and the simulated plants') do.

    Raises:
        NotIdentifiableError: the bags do not excite some of ``fit`` (each with its reason),
            or the fit leaves one undetermined.
        IdentificationError: no bags, or nothing to fit.
    """
    from scipy.optimize import least_squares

    series = list(series)
    fit = [name for name in PARAMETERS if name in set(fit)]
    if not series:
        raise IdentificationError("no bags to identify from")
    if not fit:
        raise IdentificationError("nothing to identify")
    problems = {name: why for name, why in excitation_problems(series).items() if name in fit}
    if problems:
        raise NotIdentifiableError(problems)
    fixed = {**NEUTRAL, **dict(held or {})}
    models = [ResponseModel(s, GRID_STEP, acceleration_limit, steering_rate_limit)
              for s in series]

    def parameters_of(x: np.ndarray) -> dict[str, float]:
        return {**fixed, **{name: float(v) for name, v in zip(fit, x, strict=True)}}

    def channels(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        pairs = [model.residuals(parameters_of(x), wheelbase) for model in models]
        return (np.concatenate([p[0] for p in pairs]), np.concatenate([p[1] for p in pairs]))

    lower = np.array([LOWER[name] for name in fit])
    upper = np.array([UPPER[name] for name in fit])
    scales = np.array([max(UNDETERMINED_ABSOLUTE[name], 0.05) for name in fit])

    def solve(weights: tuple[float, float], starts: list[np.ndarray]) -> Any:
        def weighted(x: np.ndarray) -> np.ndarray:
            speed, yaw = channels(x)
            return np.concatenate((speed / weights[0], yaw / weights[1]))

        best = None
        for start in starts:
            result = least_squares(weighted, np.clip(start, lower, upper), bounds=(lower, upper),
                                   x_scale=scales, method="trf", xtol=1e-10, ftol=1e-10)
            evaluations[0] += int(result.nfev)
            if best is None or result.cost < best.cost:
                best = result
        return best

    evaluations = [0]
    initial = {**fixed, "speed_time_constant": 0.3, "steering_time_constant": 0.1,
               "speed_scale": 1.0, "steering_offset": 0.0}
    starts = []
    for delay in DELAY_STARTS if "delay_compensation" in fit else (None,):
        guess = {**initial} if delay is None else {**initial, "delay_compensation": delay}
        starts.append(np.array([guess[name] for name in fit]))
    first = solve((NOMINAL_SPEED_RESIDUAL, NOMINAL_YAW_RATE_RESIDUAL), starts)
    speed, yaw = channels(first.x)
    weights = (max(_rms(speed), SPEED_RESIDUAL_FLOOR), max(_rms(yaw), YAW_RATE_RESIDUAL_FLOOR))
    final = solve(weights, [first.x])
    speed, yaw = channels(final.x)
    kept = sum(int(np.count_nonzero(s.kinematic)) for s in series)
    residual_count, free = 2 * kept, len(fit)
    variance = 2.0 * final.cost / max(residual_count - free, 1)
    stds = standard_deviations(np.asarray(final.jac, dtype=float), variance)
    values = parameters_of(final.x)
    estimates = {name: Estimate(name, values[name], 0.0, False) for name in PARAMETERS}
    for name, std in zip(fit, stds, strict=True):
        estimates[name] = Estimate(name, values[name], float(std), True)
    inside = np.concatenate([s.kinematic for s in series])
    result = Identification(estimates, _rms(speed[inside]), _rms(yaw[inside]), kept,
                            float(final.cost), evaluations[0], [s.source for s in series],
                            sum(len(s.times) for s in series) - kept)
    undetermined = {name: (f"the fit leaves it undetermined ({estimates[name].value:.4g} +- "
                           f"{estimates[name].std:.2g} {UNITS[name]}): record more of what "
                           f"excites it") for name in fit if estimates[name].undetermined}
    if undetermined:
        raise NotIdentifiableError(undetermined)
    return result


def standard_deviations(jacobian: np.ndarray, variance: float) -> np.ndarray:
    """One standard deviation per column of ``jacobian``: cov = variance (JᵀJ)⁻¹.

    A column the residuals do not move at all (a lag at its bound 0 whose ramp the rate
    limit shapes entirely) gets inf, and the others are found without it: one parameter the
    bags cannot see must not hide the values of those they can.
    """
    norms = np.linalg.norm(jacobian, axis=0)
    seen = norms > 1e-9 * max(float(norms.max(initial=0.0)), np.finfo(float).tiny)
    stds = np.full(jacobian.shape[1], np.inf)
    try:
        kept = jacobian[:, seen]
        covariance = variance * np.linalg.inv(kept.T @ kept)
        stds[seen] = np.sqrt(np.clip(np.diag(covariance), 0.0, None))
    except np.linalg.LinAlgError:
        pass
    return stds


def _rms(values: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(values)))) if len(values) else 0.0
