# SPDX-License-Identifier: Apache-2.0
"""The state to plan from: GPS filtered with the model, carried over the actuation delay."""

from __future__ import annotations

import math
from collections import deque

import numpy as np

from mpc_tracker.control.actuated_model import (
    ActuatedModel,
    servo_pieces,
    speed_piece,
    stage_step,
)
from mpc_tracker.control.arrays import FloatArray
from mpc_tracker.control.model import VehicleGeometry, rk4_step, wrap_angle


class StateEstimator:
    """What the vehicle will be doing when the next command acts, from GPS and commands sent.

    Keeps the commands sent with their times. A command sent at ``t_i`` acts from
    ``t_i + delay`` until the next one does (before any, the ``reset`` input or standstill).
    :meth:`propagate` integrates the model (RK4, steps of at most ``step_time``) through
    them. With ``filter_time`` > 0 each measurement is blended with the state predicted
    from the previous estimate, ``x = x_pred + (1 - exp(-dt / filter_time)) (z - x_pred)``:
    GPS noise is averaged over about ``filter_time`` seconds while the model carries the
    motion, so the estimate does not lag. With ``filter_distance`` the position is averaged
    across the heading over at least that distance travelled, up to ``filter_time_limit``
    (:meth:`filter_time_at`, :meth:`_gains`). A measurement more than ``RESET_DISTANCE_M`` or
    ``RESET_HEADING`` from the prediction (a jump, a new start), or more than ``RESET_GAP_S``
    after the previous one, replaces the estimate.

    With ``filter_noise`` (m) the filter's times follow the GPS noise measured from the
    fixes: ``filter_time`` is the time at that noise, and at less noise the times shrink in
    proportion (:attr:`filter_scale`); with ``heading_noise`` (rad) the heading's follows
    the heading's own noise (:attr:`heading_filter_scale`). A filter averages noise away
    but also a model error into the estimate; a fix good to a few millimetres needs no
    filter (vehicle 2 at 2 m/s on the circle, GPS noise 0: 2.9 mm RMS unfiltered, 7.9 mm
    with 0.6 s). The noise is measured across the heading, from what each fix moved beyond
    what the estimate predicted since the previous one (:meth:`_measure_noise`): white
    noise shows there at twice its variance, a model error hardly at all over one fix.

    With an :class:`ActuatedModel` the state carries the wheels' actual steering angle as a
    fourth entry, predicted through the servo (lag and rate limit) from the commands: the
    prediction then moves as the vehicle does, so blending does not bias the pose while the
    wheels lag. With ``disturbance_time_constant`` > 0 it also learns a slow disturbance
    [lateral velocity (m/s), yaw rate (rad/s)] from the innovations: what the model keeps
    missing, in steady state, is what it then predicts. ``disturbance_scaling`` says what the
    disturbance grows with, ``d = phi k`` with the regressor ``phi``: ``constant`` (1, the
    integrator ``d += (g / T_d) nu``, ``g`` the blend gain, ``nu`` the lateral and heading
    innovation), ``speed`` (|v|: a slip angle and a curvature offset, nothing at a stop) or
    ``lateral_acceleration`` (``v w``: what a linear-tyre model misses in a turn, nothing on
    a straight or at a stop; the lateral one ``sign(v) (|v| + v0) w`` with ``turn_speed``
    v0, so that a car turning about a point off its rear axle, a lateral velocity that
    grows with the yaw rate alone, is learnt in a slow turn too: MB at 1 m/s on the 10 m
    circle, docs/plant_family.md). The gains ``k`` learn by normalised steps,
    ``k += (g / T_d) nu phi / (phi^2 + phi_0^2)``: no learning where ``phi`` is near 0, so a
    transient at low speed or a straight after a turn leaves no phantom drift behind.

    Longitudinal errors stay longitudinal. With a speed loop (``speed_time_constant``) the
    state carries the actual speed as a fifth entry, predicted through the lag and, with a
    measured twist, blended with the wheel speed. Without a measured twist, the innovation
    along the heading (the car is behind or ahead of where the commands put it) teaches a
    :attr:`speed_scale` (actual / modelled speed, over :attr:`SPEED_SCALE_TIME`), which the
    prediction then drives with: a speed loop the model has wrong, a speed scale or wheel slip
    is not left to show up as a heading miss in a turn, which the lateral disturbance would
    learn as a yaw-rate offset.
    """

    DISTURBANCE_LIMITS = np.array([1.0, 0.3])  # m/s, rad/s: beyond this it is no offset
    # s over which the wheel-speed and yaw-rate biases are learnt: at 5 s a 0.02 rad/s gyro
    # bias cost 1-2 cm RMS on 8 m/s tracks before it was learnt (ST, vehicle 3); 1 s keeps the
    # filter and the bias loop near critical damping for filter times of 0.3-0.6 s.
    TWIST_BIAS_TIME = 1.0
    TWIST_BIAS_LIMITS = np.array([1.0, 0.2])  # m/s, rad/s: beyond this it is a fault
    # phi_0 of each scaling: below it the regressor learns little (m/s, m/s^2).
    REGRESSOR_FLOORS = {"constant": 0.0, "speed": 0.5, "lateral_acceleration": 0.5}
    # s over which the wheel speed is blended into the speed state (at most filter_time): at
    # 50 Hz 0.1 s leaves a third of a wheel speed's noise (0.05 -> 0.016 m/s); through a ramp
    # at 1 m/s^2 on a loop modelled 25 times too slow the state stays within 0.074 m/s of the
    # car (test_speed_loop; :meth:`_speed_gain`).
    SPEED_FILTER_TIME = 0.1
    SPEED_SCALE_TIME = 3.0  # s over which the speed scale is learnt from GPS alone
    SPEED_SCALE_LIMITS = (0.5, 1.5)  # beyond this it is a fault, not a scale
    SPEED_SCALE_FLOOR = 0.5  # m/s: below it the along-track innovation is noise

    # s over which the GPS noise is measured (filter_noise): a start with a fix good to
    # millimetres is unfiltered within a second or two.
    NOISE_TIME = 2.0

    RESET_DISTANCE_M = 1.0
    RESET_HEADING = 0.5  # rad
    RESET_GAP_S = 1.0  # a longer gap between measurements starts over (bounded work)
    BEFORE_S = 1e-6  # s: "just before" a stamp, beyond the 1e-9 s that counts as at it

    def __init__(
        self, geometry: VehicleGeometry, step_time: float, delay: float = 0.0,
        filter_time: float = 0.0, model: ActuatedModel | None = None,
        disturbance_time_constant: float = 0.0,
        disturbance_scaling: str = "lateral_acceleration",
        filter_distance: float = 0.0, filter_time_limit: float = 0.0,
        filter_noise: float = 0.0, turn_speed: float = 0.0, heading_noise: float = 0.0,
    ) -> None:
        self.geometry = geometry
        self.step_time = step_time
        self.delay = max(float(delay), 0.0)  # s
        self.filter_time = max(float(filter_time), 0.0)  # s
        self.filter_distance = max(float(filter_distance), 0.0)  # m
        self.filter_time_limit = max(float(filter_time_limit), self.filter_time)  # s
        self.filter_noise = max(float(filter_noise), 0.0)  # m: the GPS sigma of filter_time
        # m^2: the GPS noise measured across the heading; until measured, filter_noise's
        self.noise_variance = self.filter_noise ** 2
        # rad: the heading sigma of filter_time (0: the heading takes filter_scale)
        self.heading_noise = max(float(heading_noise), 0.0)
        # rad^2: the heading noise measured; until measured, heading_noise's
        self.heading_noise_variance = self.heading_noise ** 2
        self._noise_fixes = 0  # fixes measured: their mean until NOISE_TIME weighs more
        # (3,) the last fix less its estimate (m, m, rad)
        self._residual: FloatArray | None = None
        self._sent: deque[tuple[float, FloatArray]] = deque()  # (time sent, command)
        self._estimate: FloatArray | None = None
        self._estimate_time = 0.0
        self.model = model
        self.disturbance_time_constant = max(float(disturbance_time_constant), 0.0)
        if disturbance_scaling not in self.REGRESSOR_FLOORS:
            raise ValueError(f"disturbance_scaling {disturbance_scaling!r} is not one of "
                             f"{', '.join(self.REGRESSOR_FLOORS)}")
        self.disturbance_scaling = disturbance_scaling
        # m/s: v0 of the lateral regressor sign(v) (|v| + v0) w (disturbance_turn_speed)
        self.turn_speed = max(float(turn_speed), 0.0)
        self.disturbance_gains = np.zeros(2)  # k: d = phi k
        self.disturbance = np.zeros(2)  # [d_y (m/s), d_w (rad/s)] at the last plan state
        self._steering = 0.0  # rad, the wheels' angle at the start of the commands kept
        self._speed = 0.0  # m/s, the actual speed there (with a speed loop)
        self.speed_scale = 1.0  # learnt actual / modelled speed (GPS alone)
        self.twist_bias = np.zeros(2)  # learnt [wheel speed (m/s), yaw rate (rad/s)] bias
        self._twist: FloatArray | None = None  # the previous odometry's measured twist
        self._dead_reckoned = False  # whether the last prediction used the measured twist
        # (time, the model's twist just before it) of the last prediction: the next one's start
        self._model_twist_kept: tuple[float, FloatArray] | None = None

    def reset(self, command: FloatArray | None = None) -> None:
        """Forget commands and estimate; ``command`` is the input acting now, if known."""
        self._sent.clear()
        if command is not None:
            self._sent.append((-math.inf, np.asarray(command, dtype=float)))
        self._estimate = None
        self.disturbance_gains = np.zeros(2)
        self.disturbance = np.zeros(2)
        self._steering = 0.0 if command is None else float(command[1])
        self._speed = 0.0 if command is None else float(command[0])
        self.speed_scale = 1.0
        self.twist_bias = np.zeros(2)
        self._twist = None
        self._model_twist_kept = None
        self.noise_variance = self.filter_noise ** 2
        self.heading_noise_variance = self.heading_noise ** 2
        self._noise_fixes = 0
        self._residual = None

    def record(self, time: float, command: FloatArray) -> None:
        """A command sent at ``time`` (s)."""
        self._sent.append((time, np.array(command, dtype=float)))

    def _acting(self, at: float) -> FloatArray:
        acting = np.zeros(2)
        for sent_at, command in self._sent:
            if sent_at + self.delay > at + 1e-9:
                break
            acting = command
        return acting

    def regressors(self, speed: float, steering: float) -> tuple[float, float]:
        """(``phi_y``, ``phi_w``) of the disturbance at rear-axle ``speed`` (m/s), wheel angle.

        With ``lateral_acceleration``, ``sign(v) (|v| + v0) w`` and ``v w`` (rad for the angle).
        """
        if self.disturbance_scaling == "speed":
            return abs(speed), abs(speed)
        model = self.model
        if self.disturbance_scaling == "lateral_acceleration" and model is not None:
            # model.yaw_rate in scalars: called for every servo piece of every propagation
            shape = steering if model.linear_steering else math.tan(steering)
            rate = speed * shape / (model.geometry.wheelbase
                                    + model.understeer_gradient * speed * abs(speed))
            return (speed + math.copysign(self.turn_speed, speed)) * rate, speed * rate
        return 1.0, 1.0

    def disturbance_at(self, speed: float, steering: float) -> FloatArray:
        """The disturbance [d_y, d_w] the model predicts at ``speed`` and ``steering``."""
        phi_y, phi_w = self.regressors(speed, steering)
        (gain_y, gain_w), (limit_y, limit_w) = self.disturbance_gains, self.DISTURBANCE_LIMITS
        return np.array([min(max(phi_y * gain_y, -limit_y), limit_y),
                         min(max(phi_w * gain_w, -limit_w), limit_w)])

    def disturbance_along(self, speeds: FloatArray, steerings: FloatArray) -> FloatArray:
        """:meth:`disturbance_at` (N, 2) of each step's speed and wheel angle (N,) (m/s, rad).

        The MPC's horizon on a reverse segment: the disturbance fades where the speed does.
        """
        speeds = np.asarray(speeds, dtype=float)
        phi = np.ones((len(speeds), 2))
        if self.disturbance_scaling == "speed":
            phi *= np.abs(speeds)[:, None]
        elif self.disturbance_scaling == "lateral_acceleration" and self.model is not None:
            rates = self.model.yaw_rate(speeds, np.asarray(steerings, dtype=float))
            phi[:, 0] = (speeds + np.copysign(self.turn_speed, speeds)) * rates
            phi[:, 1] = speeds * rates
        along: FloatArray = np.clip(phi * self.disturbance_gains,
                                    -self.DISTURBANCE_LIMITS, self.DISTURBANCE_LIMITS)
        return along

    def propagate(self, state: FloatArray, start: float, end: float) -> FloatArray:
        """The antenna ``state`` at ``start`` carried to ``end`` (s) by the commands acting."""
        changes = sorted(t_i + self.delay for t_i, _ in self._sent
                         if start + 1e-9 < t_i + self.delay < end - 1e-9)
        if self.model is not None:
            return self._propagate_actuated(state, start, [*changes, end])
        predicted = np.asarray(state, dtype=float).copy()
        clock = start
        for until in [*changes, end]:
            span = until - clock
            if span > 1e-12:
                control = self._acting(clock)
                pieces = max(int(math.ceil(span / self.step_time - 1e-9)), 1)
                for _ in range(pieces):
                    predicted = rk4_step(predicted, control, self.geometry, span / pieces)
            clock = until
        return predicted

    def _propagate_actuated(self, state: FloatArray, start: float, until: list[float]
                            ) -> FloatArray:
        """:meth:`propagate` with the lags: pose, actual steering (and speed), disturbance on."""
        model = self.model
        assert model is not None
        predicted = np.asarray(state, dtype=float).copy()
        pose, steering = predicted[:3], float(predicted[3])
        speed = float(predicted[4]) if model.has_speed_state else 0.0
        clock = start
        for change in until:
            control = self._acting(clock)
            target = self.speed_scale * float(control[0])
            if not model.has_speed_state:
                speed = target
            while change - clock > 1e-12:
                span = min(self.step_time, change - clock)
                for duration, stages, end in servo_pieces(model, steering, float(control[1]),
                                                          span):
                    stage_speeds, end_speed = speed_piece(model, speed, target, duration)
                    pose = stage_step(model, pose, stage_speeds, stages, duration,
                                      self.disturbance_at(speed, steering))
                    steering, speed = end, end_speed
                clock += span
            clock = change
        return np.array([*pose, steering, speed][: model.state_size])

    def _prune(self, time: float) -> None:
        """Drop commands that stopped acting before ``time``."""
        sent = self._sent
        while len(sent) > 1 and sent[1][0] + self.delay <= time + 1e-9:
            sent.popleft()

    def estimate(self, time: float, measured: FloatArray, twist: FloatArray | None = None
                 ) -> FloatArray:
        """Filtered antenna state at ``time`` (the measurement itself without filtering).

        ``twist`` is the odometry's measured [wheel speed (m/s, rear axle), yaw rate (rad/s)]
        when it carries one (ignored unless finite); see :meth:`_predict`.
        """
        measured = np.asarray(measured, dtype=float)
        twist = self._usable_twist(twist)
        if self.model is not None:
            estimate = self._estimate_actuated(time, measured, twist)
        else:
            estimate = self._estimate_kinematic(time, measured, twist)
        self._twist = twist
        return estimate

    def _usable_twist(self, twist: FloatArray | None) -> FloatArray | None:
        if twist is None:
            return None
        twist = np.asarray(twist, dtype=float)
        return twist if twist.shape == (2,) and np.all(np.isfinite(twist)) else None

    def _estimate_kinematic(self, time: float, measured: FloatArray,
                            twist: FloatArray | None) -> FloatArray:
        previous, previous_time = self._estimate, self._estimate_time
        estimate = measured
        if (self.filter_time > 0.0 and previous is not None
                and previous_time <= time <= previous_time + self.RESET_GAP_S):
            predicted = self._predict(previous, previous_time, time, twist)
            innovation = measured - predicted
            innovation[2] = float(wrap_angle(innovation[2]))
            if (math.hypot(innovation[0], innovation[1]) <= self.RESET_DISTANCE_M
                    and abs(innovation[2]) <= self.RESET_HEADING):
                self._measure_noise(float(predicted[2]), innovation, time - previous_time)
                gains = self._gains(time - previous_time, self._modelled_speed(time, predicted))
                estimate = predicted + self._correction(predicted[2], innovation, gains)
                if self._dead_reckoned:
                    self._learn_twist_bias(predicted, innovation, gains)
        self._keep_residual(measured, estimate)
        self._prune(min(time, previous_time) if previous is not None else time)
        self._estimate, self._estimate_time = estimate, time
        return estimate

    def _estimate_actuated(self, time: float, measured: FloatArray,
                           twist: FloatArray | None) -> FloatArray:
        """:meth:`estimate` with the actual steering (and speed) and the disturbance learnt."""
        assert self.model is not None  # estimate() comes here with a model only
        previous, previous_time = self._estimate, self._estimate_time
        estimate = None
        if previous is not None and previous_time <= time <= previous_time + self.RESET_GAP_S:
            predicted = self._predict(previous, previous_time, time, twist)
            innovation = measured - predicted[:3]
            innovation[2] = float(wrap_angle(innovation[2]))
            if (math.hypot(innovation[0], innovation[1]) <= self.RESET_DISTANCE_M
                    and abs(innovation[2]) <= self.RESET_HEADING):
                elapsed = time - previous_time
                self._measure_noise(float(predicted[2]), innovation, elapsed)
                gains = self._gains(elapsed, self._modelled_speed(time, predicted))
                estimate = predicted.copy()
                estimate[:3] += self._correction(predicted[2], innovation, gains)
                if self._dead_reckoned:
                    self._learn_twist_bias(predicted, innovation, gains)
                    # Dead-reckoned: the twist was there (the wheel speed measures the state).
                    if self.model.has_speed_state and twist is not None:
                        estimate[4] += self._speed_gain(elapsed) * (
                            twist[0] - self.twist_bias[0] - predicted[4])
                else:
                    self._learn_speed_scale(time, predicted, innovation, float(gains[0]))
                if self.disturbance_time_constant > 0.0 and elapsed > 0.0:
                    self._learn(time, predicted, innovation, gains, elapsed, twist)
        if estimate is None:  # a start or a jump: the pose measured, the actuators predicted
            actuators = np.array([self._steering, self._speed])
            if previous is not None and previous_time <= time <= previous_time + self.RESET_GAP_S:
                actuators[: len(previous) - 3] = self.propagate(previous, previous_time, time)[3:]
            elif previous is not None:  # long since: the lags have reached the command
                speed, steering = self._acting(time)
                actuators = np.array([steering, self.speed_scale * speed])
            if twist is not None:
                actuators[1] = twist[0] - self.twist_bias[0]
            estimate = np.array([*measured, *actuators[: self.model.state_size - 3]])
        self._keep_residual(measured, estimate)
        self._prune(min(time, previous_time) if previous is not None else time)
        self._estimate, self._estimate_time = estimate, time
        return estimate

    def _predict(self, previous: FloatArray, previous_time: float, time: float,
                 twist: FloatArray | None) -> FloatArray:
        """The state at ``time`` from the estimate at ``previous_time``.

        Without a measured twist: the model through the commands acting (:meth:`propagate`).
        With one (this and the previous odometry's): the pose by dead reckoning on the
        measured motion, the mean of the two twists less the learnt sensor biases, so a
        servo, speed loop or tyre the model has wrong does not move the prediction; the
        wheels' angle is still the servo model's (the MPC plans from it).

        The kinematic model (no actuator model) has the wheels follow each command at once,
        so the motion steps where a command starts acting, and a twist sampled at a stamp
        is the motion before it: the mean of two twists then lags a turn by half a step,
        which a long filter keeps as a heading error (the kinematic lane change at 3 m/s:
        1.0 cm RMS with a 2 s filter, 0.2 cm without that lag). There the prediction is the
        model's motion plus the dead reckoning of the measured twists beyond the model's at
        the same two stamps: exact when the vehicle does what the model says.
        """
        predicted = self.propagate(previous, previous_time, time)
        self._dead_reckoned = False
        model_start, model_end = self._model_twist_kept, None
        if self.model is None:
            model_end = self._acting_twist(time)
            self._model_twist_kept = (time, model_end)
        if twist is None or self._twist is None:
            return predicted
        elapsed = time - previous_time
        speed, yaw_rate = 0.5 * (twist + self._twist) - self.twist_bias
        if self.model is not None and self.model.has_speed_state:
            # The speed state, which the wheel speed corrects with the filter's gain: a noisy
            # wheel speed dead-reckoned raw added 2 mm RMS on an 8 m/s circle (0.05 m/s noise).
            speed = 0.5 * (float(previous[4]) + float(predicted[4]))
        pose = self._dead_reckon(previous[:3], elapsed, speed, yaw_rate)
        if model_end is not None and model_start is not None and model_start[0] == previous_time:
            model_speed, model_rate = 0.5 * (model_start[1] + model_end)
            beyond = predicted - self._dead_reckon(previous, elapsed, model_speed, model_rate)
            beyond[2] = float(wrap_angle(beyond[2]))
            pose += beyond
        predicted[:3] = pose
        self._dead_reckoned = True
        return predicted

    def _acting_twist(self, time: float) -> FloatArray:
        """[rear-axle speed, yaw rate] of the command acting just before ``time`` (kinematic).

        Just before: a twist sampled at a stamp is the motion up to it, not that of a
        command that starts acting there.
        """
        speed, steering = self._acting(time - self.BEFORE_S)
        return np.array([speed, float(self.geometry.yaw_rate(float(speed), float(steering)))])

    def _dead_reckon(self, pose: FloatArray, elapsed: float, speed: float, yaw_rate: float
                     ) -> FloatArray:
        """The antenna pose after ``elapsed`` s at rear-axle ``speed`` and ``yaw_rate``.

        The antenna moves at ``v + w k(v) + i d_y`` in vehicle axes (complex, ``k`` the
        antenna offset with the rear slip of the model); exact for a constant twist.
        """
        geometry = self.geometry
        slip = 0.0 if self.model is None else self.model.rear_slip_coefficient
        offset = complex(-geometry.gps_offset_left,
                         geometry.gps_offset_forward - slip * speed * abs(speed))
        lateral = 0.0
        if self.model is not None:  # d_y = phi k_y with phi of the measured motion
            phi = {"speed": abs(speed), "lateral_acceleration":
                   (speed + math.copysign(self.turn_speed, speed)) * yaw_rate}.get(
                self.disturbance_scaling, 1.0)
            limit = self.DISTURBANCE_LIMITS[0]
            lateral = min(max(phi * float(self.disturbance_gains[0]), -limit), limit)
        velocity = speed + yaw_rate * offset + 1j * lateral
        turn = yaw_rate * elapsed
        # integral of e^(i w t) over [0, elapsed]: elapsed (e^(i turn) - 1) / (i turn)
        arc = elapsed if abs(turn) < 1e-9 else elapsed * (np.exp(1j * turn) - 1.0) / (1j * turn)
        moved = velocity * np.exp(1j * pose[2]) * arc
        return np.array([pose[0] + moved.real, pose[1] + moved.imag, pose[2] + turn])

    def filter_time_at(self, speed: float) -> float:
        """Time constant (s) of the GPS position filter at rear-axle ``speed`` (m/s).

        ``filter_time``, or with a ``filter_distance`` the time the vehicle takes to travel
        it, ``filter_distance / |v|``, when that is longer, up to ``filter_time_limit``: the
        noise is averaged over a distance, so a slow vehicle, whose steering corrects an
        error only over that distance, is not steered by the noise. 0 without a filter.
        The heading keeps ``filter_time`` (:meth:`_gains`). Both x :attr:`filter_scale`.

        With a ``heading_noise`` the distance shrinks as the measured heading noise grows,
        by 1 - :attr:`heading_filter_scale`, to none at that noise: the prediction carries
        the position across the heading on the estimated heading, which a noisy heading
        turns (16 plants at 1 m/s with 5 mrad of heading noise, circle: median ratio to the
        best baseline 1.18 with it, 1.40 with the whole distance, 1.33 with none).
        """
        distance = self.filter_distance
        if self.heading_noise > 0.0:
            distance *= 1.0 - self.heading_filter_scale
        if self.filter_time <= 0.0 or distance <= 0.0:
            return self.filter_time * self.filter_scale
        if abs(speed) * self.filter_time_limit <= distance:
            return self.filter_time_limit * self.filter_scale
        return max(self.filter_time, distance / abs(speed)) * self.filter_scale

    @property
    def filter_scale(self) -> float:
        """What the measured GPS noise makes of the filter's times: noise / ``filter_noise``.

        At most 1 (never more filtering than configured); 1 without a ``filter_noise``.
        """
        if self.filter_noise <= 0.0:
            return 1.0
        return min(math.sqrt(self.noise_variance) / self.filter_noise, 1.0)

    @property
    def heading_filter_scale(self) -> float:
        """What the measured heading noise makes of the heading's filter time.

        Measured heading noise / ``heading_noise``, at most 1; :attr:`filter_scale` without
        a ``heading_noise``. The heading is another sensor than the position (two antennas,
        an INS): an exact heading filtered over 0.6 s only averages the model's yaw errors
        into the estimate.
        """
        if self.heading_noise <= 0.0:
            return self.filter_scale
        return min(math.sqrt(self.heading_noise_variance) / self.heading_noise, 1.0)

    def _measure_noise(self, heading: float, innovation: FloatArray, elapsed: float) -> None:
        """One fix's step of :attr:`noise_variance`, from its ``innovation`` (3,).

        The innovation less the previous fix's residual (fix - estimate) is what this fix
        moved beyond the estimate's prediction since that one: across the heading, white
        noise of variance s^2 gives it a variance 2 s^2, a model error next to nothing over
        one fix (the speed loop's lag shows along the heading). The heading's the same way,
        into :attr:`heading_noise_variance` (with a ``heading_noise``). The mean of the fixes
        measured, then averaged over :attr:`NOISE_TIME`: a start does not wait for it.
        """
        if self._residual is None or elapsed <= 0.0:
            return
        moved = innovation - self._residual
        self._noise_fixes += 1
        weight = max(1.0 / self._noise_fixes, 1.0 - math.exp(-elapsed / self.NOISE_TIME))
        if self.filter_noise > 0.0:
            across = -math.sin(heading) * moved[0] + math.cos(heading) * moved[1]
            self.noise_variance += weight * (0.5 * across * across - self.noise_variance)
        if self.heading_noise > 0.0:
            turned = float(wrap_angle(moved[2]))
            self.heading_noise_variance += weight * (0.5 * turned * turned
                                                     - self.heading_noise_variance)

    def _keep_residual(self, measured: FloatArray, estimate: FloatArray) -> None:
        """The fix less the estimate (m, world; rad), for the next fix's :meth:`_measure_noise`."""
        self._residual = np.asarray(measured[:3], dtype=float) - estimate[:3]
        self._residual[2] = float(wrap_angle(self._residual[2]))

    def _gains(self, elapsed: float, speed: float) -> FloatArray:
        """Blend gains (3,) of a measurement ``elapsed`` s after the estimate, at ``speed``.

        Along the heading, across it, of the heading. Across, over :meth:`filter_time_at`:
        the cross-track noise is what steers a slow vehicle off its path. Along and of the
        heading, over ``filter_time`` at every speed: there a wheel-speed or yaw-rate bias
        not yet learnt leaves an error of the bias x the filter time (a 2 s filter of all
        three held 2.2 cm RMS on an 8 m/s circle started from rest, ST vehicle 3 with a
        0.2 m/s and 0.02 rad/s biased twist, against 0.9), and the bias loops keep their
        tuned damping. The heading's x :attr:`heading_filter_scale`, the position's x
        :attr:`filter_scale`. Without a filter, 1 (the measurement).
        """
        along_time, across_time = self.filter_time * self.filter_scale, self.filter_time_at(speed)
        heading_time = self.filter_time * self.heading_filter_scale
        gains = np.ones(3)
        for axis, time_constant in enumerate((along_time, across_time, heading_time)):
            if time_constant > 0.0:
                gains[axis] = 1.0 - math.exp(-elapsed / time_constant)
        return gains

    def _speed_gain(self, elapsed: float) -> float:
        """Blend gain of the wheel speed into the speed state, over :attr:`SPEED_FILTER_TIME`.

        The wheel speed measures that state; the speed loop's model only carries it between
        fixes. Blended over the pose's ``filter_time`` (0.6 s in the car files), a loop the
        model has too slow (told 0.25 s, the car 0.01 s) left the state behind the car through
        a ramp, the wheel-speed bias learnt the difference, and the state then ran 0.25 m/s
        ahead of the car for seconds after it (vehicle 3 sample 7, circle at 6 m/s: 39 mm RMS,
        15.6 mm with this; docs/plant_family.md).
        """
        filter_time = min(self.filter_time * self.filter_scale, self.SPEED_FILTER_TIME)
        if filter_time <= 0.0:
            return 1.0
        return 1.0 - math.exp(-elapsed / filter_time)

    @staticmethod
    def _correction(heading: float, innovation: FloatArray, gains: FloatArray) -> FloatArray:
        """What the ``gains`` (along, across, heading) take of the ``innovation`` (3,)."""
        cos, sin = math.cos(heading), math.sin(heading)
        along = gains[0] * (cos * innovation[0] + sin * innovation[1])
        across = gains[1] * (-sin * innovation[0] + cos * innovation[1])
        return np.array([cos * along - sin * across, sin * along + cos * across,
                         gains[2] * innovation[2]])

    def _learn_twist_bias(self, predicted: FloatArray, innovation: FloatArray,
                          gains: FloatArray) -> None:
        """Integrate the wheel-speed and yaw-rate sensor biases out of the innovation.

        Dead reckoning on a biased sensor drifts by the bias; the filter alone would leave
        the estimate a bias x filter time behind. The longitudinal and heading innovations,
        integrated over :attr:`TWIST_BIAS_TIME`, take the bias out (no steady error).
        """
        heading = predicted[2]
        along = math.cos(heading) * innovation[0] + math.sin(heading) * innovation[1]
        learnt = self.twist_bias - np.array(
            [gains[0] * along, gains[2] * innovation[2]]) / self.TWIST_BIAS_TIME
        self.twist_bias = np.clip(learnt, -self.TWIST_BIAS_LIMITS, self.TWIST_BIAS_LIMITS)

    def _learn_speed_scale(self, time: float, predicted: FloatArray, innovation: FloatArray,
                           gain: float) -> None:
        """Integrate the speed scale out of the innovation along the heading (GPS alone).

        In steady state the filter leaves an innovation of ``(v - v_model) dt / gain`` per
        fix; ``s += (gain / T_s) nu / v_model s`` takes it to zero over ``T_s`` (no steady
        error), and never at a crawl, where that innovation is the GPS noise.
        """
        speed = self._modelled_speed(time, predicted)
        if abs(speed) < self.SPEED_SCALE_FLOOR:
            return
        heading = predicted[2]
        along = math.cos(heading) * innovation[0] + math.sin(heading) * innovation[1]
        learnt = self.speed_scale * (1.0 + (gain / self.SPEED_SCALE_TIME) * along / speed)
        self.speed_scale = min(max(learnt, self.SPEED_SCALE_LIMITS[0]), self.SPEED_SCALE_LIMITS[1])

    def _modelled_speed(self, time: float, state: FloatArray) -> float:
        """The actual rear-axle speed (m/s) the model has at ``time`` in ``state``."""
        if self.model is not None and self.model.has_speed_state and len(state) == 5:
            return float(state[4])
        return self.speed_scale * float(self._acting(time)[0])

    def _learn(self, time: float, predicted: FloatArray, innovation: FloatArray,
               gains: FloatArray, elapsed: float, twist: FloatArray | None) -> None:
        """One normalised step of the disturbance gains from the innovation at ``time``.

        Dead-reckoned, the heading innovation is the yaw-rate sensor's (its bias); the yaw
        disturbance is then what the measured yaw rate (bias taken out) has beyond the
        model's at the measured speed and the wheels' estimated angle.
        """
        heading = predicted[2]
        lateral = -math.sin(heading) * innovation[0] + math.cos(heading) * innovation[1]
        speed = self._modelled_speed(time, predicted)
        yaw_miss = innovation[2]
        if self._dead_reckoned and twist is not None:
            speed, measured_rate = twist - self.twist_bias
            assert self.model is not None  # the disturbance is learnt with a model only
            if self.model.has_speed_state:  # the speed state: the wheel speed, filtered
                speed = float(predicted[4])
            model_rate = float(self.model.yaw_rate(float(speed), float(predicted[3])))
            yaw_miss = (measured_rate - model_rate
                        - float(self.disturbance_at(speed, float(predicted[3]))[1])
                        ) * elapsed / gains[2]
        phi = np.array(self.regressors(speed, float(predicted[3])))
        floor = self.REGRESSOR_FLOORS[self.disturbance_scaling]
        steps = phi / (phi * phi + floor * floor)
        learnt = self.disturbance_gains + steps / self.disturbance_time_constant * np.array(
            [gains[1] * lateral, gains[2] * yaw_miss])
        self.disturbance_gains = np.clip(learnt, -self.DISTURBANCE_LIMITS,
                                         self.DISTURBANCE_LIMITS)

    def plan_state(self, time: float, measured: FloatArray, twist: FloatArray | None = None
                   ) -> tuple[float, FloatArray]:
        """(time, state) to plan from: the estimate carried over the actuation delay.

        ``twist``: the measured [wheel speed, yaw rate], if the odometry carries one. With
        the actuated model, :attr:`disturbance` becomes the one at the state planned from.
        """
        estimate = self.estimate(time, measured, twist)
        plan_time, state = time, estimate
        if self.delay > 0.0:
            plan_time, state = time + self.delay, self.propagate(estimate, time, time + self.delay)
        if self.model is not None and state.shape == (self.model.state_size,):
            self.disturbance = self.disturbance_at(self._modelled_speed(plan_time, state),
                                                   float(state[3]))
        return plan_time, state
