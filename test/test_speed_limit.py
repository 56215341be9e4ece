# SPDX-License-Identifier: Apache-2.0
"""The stack's speed limit (Nav2's SpeedLimit) in the control core, without ROS.

Percent of ``speed_limit`` or m/s, 0 for none (Nav2's NO_SPEED_LIMIT, as its controller_server
and Regulated Pure Pursuit read it). From the next step the reference's speed and the MPC's
speed bound follow it: down from the commanded speed at the path's deceleration, up at its
acceleration, never above the limit once there. A value that is no limit is refused with one
line and the previous limit holds. A step record carries it into replay-check.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from mpc_tracker.control.control_loop import ControlLoop, Fix
from mpc_tracker.control.model import rk4_step
from mpc_tracker.control.mpc import LtvMpc, MpcSettings
from mpc_tracker.control.speed_limit import (
    NO_CAP,
    SpeedCap,
    SpeedLimitError,
    limit_speed,
)
from mpc_tracker.control.step_record import SPEED_LIMIT, StepRecord
from mpc_tracker.control.vehicle_frame import antenna_twist
from mpc_tracker.params import resolve
from mpc_tracker.sim.scenarios import STUDY_RUNS

STEP = 0.02  # s: the controller's 50 Hz
EPS = 1e-9


# -- what a message means ---------------------------------------------------------------------
def test_a_percentage_is_of_the_configured_speed_limit_and_zero_is_no_limit():
    assert limit_speed(50.0, True, 2.0) == pytest.approx(1.0)
    assert limit_speed(100.0, True, 2.0) == pytest.approx(2.0)
    assert limit_speed(0.8, False, 2.0) == pytest.approx(0.8)
    assert limit_speed(0.0, True, 2.0) == math.inf  # NO_SPEED_LIMIT in either mode
    assert limit_speed(0.0, False, 2.0) == math.inf


@pytest.mark.parametrize(("value", "percentage", "words"), [
    (-5.0, True, "is not a speed"), (-0.1, False, "is not a speed"),
    (math.nan, True, "is not a speed"), (math.inf, False, "is not a speed"),
    (150.0, True, "above 100 %"), (1e9, False, "above 50 m/s"),
])
def test_a_value_that_is_no_limit_is_refused(value, percentage, words):
    with pytest.raises(SpeedLimitError, match=words):
        limit_speed(value, percentage, 2.0)


def test_the_cap_ramps_toward_its_target_and_stays():
    down = NO_CAP.toward(1.0, 10.0, 2.0, 0.5, 1.0)  # commanding 2 m/s at t = 10 s
    assert [down.at(t) for t in (9.0, 10.0, 11.0, 12.0, 20.0)] == pytest.approx(
        [2.0, 2.0, 1.5, 1.0, 1.0])
    up = down.toward(math.inf, 20.0, 1.0, 0.5, 1.0)  # lifted
    assert [up.at(t) for t in (20.0, 20.5, 21.0)] == pytest.approx([1.0, 1.5, 2.0])
    assert up.at(1e6) > 1e5
    # The robot already slower than the new limit: the limit holds at once.
    assert NO_CAP.toward(1.0, 10.0, 0.3, 0.5, 1.0) == SpeedCap(1.0)
    # Before any step (no time): at once.
    assert NO_CAP.toward(1.0, -math.inf, 2.0, 0.5, 1.0) == SpeedCap(1.0)
    times = np.linspace(8.0, 24.0, 33)
    for cap in (down, up, SpeedCap(1.0), NO_CAP):
        assert cap.at_times(times).tolist() == [cap.at(t) for t in times]
    assert down.bounds(20.0, 5, 0.1, 2.0) == pytest.approx([1.0] * 5)
    assert NO_CAP.bounds(0.0, 5, 0.1, 2.0) is None
    assert SpeedCap(3.0).bounds(0.0, 5, 0.1, 2.0) is None  # speed_limit binds anyway


# -- through the control loop -----------------------------------------------------------------
def straight(length: float = 200.0) -> np.ndarray:
    x = np.arange(0.0, length + 1e-9, 0.5)
    return np.column_stack([x, np.zeros_like(x), np.full_like(x, math.nan)])


def drive(loop: ControlLoop, duration: float, limits: dict[float, tuple[float, bool]],
          start: float = 0.0, state: np.ndarray | None = None) -> dict[str, np.ndarray]:
    """A perfect plant (the model itself) at 50 Hz; ``limits`` {time: (value, percentage)}."""
    state = np.zeros(3) if state is None else state
    command = loop.command.copy()
    times, speeds, messages = [], [], []
    pending = sorted(limits.items())
    t = start
    while t < start + duration - EPS:
        while pending and pending[0][0] <= t + EPS:
            _, (value, percentage) = pending.pop(0)
            messages.append(loop.receive_speed_limit(value, percentage, int(round(t * 1e9))))
        twist = antenna_twist(command, loop.settings.geometry)
        fix = Fix(int(round(t * 1e9)), "map", "gps_link", state.copy(), tuple(twist))
        command = loop.receive_odometry(fix, t).command
        times.append(t)
        speeds.append(command[0])
        state = rk4_step(state, command, loop.settings.geometry, STEP)
        t = round(t + STEP, 9)
    return {"time": np.array(times), "speed": np.array(speeds), "messages": messages,
            "state": state}


def cruising(values: dict | None = None) -> ControlLoop:
    loop = ControlLoop(resolve(values or {}))
    assert loop.receive_path(straight(), None, "map").accepted
    return loop


def ramp_time(run: dict, since: float, target: float) -> float:
    """Seconds from ``since`` until the commanded speed is within 1e-6 of ``target``."""
    after = run["time"] >= since
    reached = np.flatnonzero(after & (np.abs(run["speed"] - target) < 1e-6))
    assert reached.size, f"never reached {target} m/s"
    return float(run["time"][reached[0]] - since)


def test_half_the_speed_limit_brakes_at_the_path_deceleration_and_stays_under_it():
    loop = cruising({"path_deceleration_limit": 0.5, "path_acceleration_limit": 1.0})
    run = drive(loop, 16.0, {6.0: (50.0, True)})
    [taken] = run["messages"]
    assert taken.accepted and "1 m/s (50 %): braking from 2 m/s at 0.5 m/s^2" in taken.message
    time, speed = run["time"], run["speed"]
    assert speed[(time > 4.0) & (time < 6.0)] == pytest.approx(2.0)  # cruising before
    # From 2 to 1 m/s at 0.5 m/s^2: 2 s (the command leads by half an MPC step, 0.05 s).
    assert ramp_time(run, 6.0, 1.0) == pytest.approx(2.0, abs=0.1)
    ramp = (time >= 6.0) & (time <= 8.2)
    rates = np.diff(speed[ramp]) / STEP
    assert rates.max() <= 1e-4  # only down (the ramp ends within 1e-6 m/s of the limit)
    assert np.median(rates) == pytest.approx(-0.5, abs=0.02)  # the path's deceleration
    assert rates.min() >= -loop.settings.acceleration_limit - EPS  # never a jump
    assert speed[time >= 8.2].max() <= 1.0 + EPS  # under the limit once there
    assert speed[time >= 8.2].min() >= 1.0 - 1e-6  # and at it (a straight: nothing slower)


def test_lifting_the_limit_speeds_up_at_the_path_acceleration():
    loop = cruising({"path_acceleration_limit": 0.5})
    run = drive(loop, 20.0, {0.0: (1.0, False), 10.0: (0.0, False)})
    assert run["messages"][1].message.startswith(
        "speed limit lifted (0: no limit): speeding up from 1 m/s at 0.5 m/s^2")
    time, speed = run["time"], run["speed"]
    assert speed[(time > 6.0) & (time < 10.0)] == pytest.approx(1.0)
    assert ramp_time(run, 10.0, 2.0) == pytest.approx(2.0, abs=0.1)  # 1 -> 2 m/s at 0.5
    rates = np.diff(speed[(time >= 10.0) & (time <= 12.0)]) / STEP
    assert rates.min() >= -EPS and np.median(rates) == pytest.approx(0.5, abs=0.02)


def test_an_absolute_limit_and_100_percent():
    loop = cruising()
    run = drive(loop, 12.0, {0.0: (0.7, False), 6.0: (100.0, True)})
    time, speed = run["time"], run["speed"]
    assert speed[time < 6.0].max() <= 0.7 + EPS
    assert speed[(time > 4.0) & (time < 6.0)] == pytest.approx(0.7)
    assert "not below speed_limit 2 m/s" in run["messages"][1].message
    assert speed[time > 9.0] == pytest.approx(2.0)  # 100 %: the configured speed_limit


def test_a_bad_limit_is_refused_in_one_line_and_the_previous_limit_holds():
    loop = cruising()
    first = drive(loop, 6.0, {0.0: (40.0, True)})
    assert first["speed"][first["time"] > 3.0] == pytest.approx(0.8)
    for value, percentage in ((-5.0, True), (1e9, False), (math.nan, False), (120.0, True)):
        outcome = loop.receive_speed_limit(value, percentage, 6_000_000_000)
        assert not outcome.accepted
        assert "ignored, the previous limit holds (0.8 m/s, 40 %)" in outcome.message
        assert "\n" not in outcome.message
    after = drive(loop, 4.0, {}, start=6.0, state=first["state"])
    assert after["speed"] == pytest.approx(0.8)


def test_a_percentage_follows_a_new_speed_limit_parameter():
    loop = cruising()
    run = drive(loop, 6.0, {0.0: (50.0, True)})
    assert run["speed"][run["time"] > 3.0] == pytest.approx(1.0)
    loop.set_parameters({**loop.values, "speed_limit": 1.6})
    after = drive(loop, 4.0, {}, start=6.0, state=run["state"])
    assert after["speed"][after["time"] > 8.0] == pytest.approx(0.8)  # 50 % of 1.6
    assert after["speed"].max() <= 1.0 + EPS


def test_a_limit_at_rest_holds_from_the_start():
    loop = cruising()
    run = drive(loop, 6.0, {0.0: (0.5, False)})
    assert run["speed"].max() <= 0.5 + EPS
    assert run["speed"][-1] == pytest.approx(0.5)


def test_the_reference_robot_is_held_back_by_the_mpc_bound():
    """A timed reference is not slowed (its time says where it is): the bound holds the robot."""
    loop = ControlLoop(resolve())
    loop.track(STUDY_RUNS["study1"].reference(loop.settings.geometry), "map")
    run = drive(loop, 4.0, {0.0: (0.3, False)})
    assert run["speed"].max() <= 0.3 + EPS
    assert run["speed"][-1] == pytest.approx(0.3, abs=1e-6)


def test_the_mpc_plans_within_the_bounds():
    settings = MpcSettings.from_parameters({})
    mpc = LtvMpc(settings)
    n = settings.horizon_steps
    speeds = np.full(n, 2.0)
    states = np.column_stack([np.cumsum(np.r_[0.0, speeds]) * settings.step_time,
                              np.zeros(n + 1), np.zeros(n + 1)])
    inputs = np.column_stack([speeds, np.zeros(n)])
    bounds = np.linspace(1.9, 1.0, n)
    free = mpc.solve(states[0], states, inputs, np.array([2.0, 0.0]))
    mpc.reset()
    bounded = mpc.solve(states[0], states, inputs, np.array([2.0, 0.0]), speed_bounds=bounds)
    assert free.predicted_inputs[:, 0].min() > 1.95
    assert np.all(bounded.predicted_inputs[:, 0] <= bounds + EPS)
    assert np.all(bounded.raw_inputs[:, 0] <= bounds + 1e-4)  # the QP's own bound, not a clip


def test_a_speed_limit_step_record_reads_back():
    record = StepRecord(12_000_000_000, None, 5, SPEED_LIMIT, speed_limit=37.5, percentage=True)
    again = StepRecord.from_values(record.values())
    assert again == record
    assert again.speed_limit == 37.5 and again.percentage


def test_a_limit_taken_comes_with_the_step_record_the_node_publishes():
    """The loop makes the speed_limit record (the node publishes it, replay-check reads it)."""
    loop = cruising()
    taken = loop.receive_speed_limit(37.5, True, 12_000_000_001)
    assert taken.record == StepRecord(12_000_000_001, None, loop.path_stamp_ns, SPEED_LIMIT,
                                      speed_limit=37.5, percentage=True)
    assert loop.path_stamp_ns is not None
    assert taken.record.values() == {
        "event": "speed_limit", "now_ns": "12000000001",
        "path_stamp_ns": str(loop.path_stamp_ns), "speed_limit": "37.5", "percentage": "true"}
    lifted = loop.receive_speed_limit(0, False, 13_000_000_000)
    assert lifted.record is not None and lifted.record.values()["speed_limit"] == "0.0"
    assert loop.receive_speed_limit(-5.0, True, 14_000_000_000).record is None  # refused
