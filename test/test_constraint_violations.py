# SPDX-License-Identifier: Apache-2.0
"""Constraint violations are counted on the QP's own solutions, rate limits included."""

from __future__ import annotations

import numpy as np
import pytest

from mpc_tracker.analysis.metrics import count_violations, plan_violates_limits, tracking_metrics
from mpc_tracker.control.mpc import LtvMpc, MpcResult, MpcSettings, MpcStatus
from mpc_tracker.control.tracking_step import MpcTracker, TrackingStep
from mpc_tracker.sim.scenarios import STUDY_RUNS
from mpc_tracker.sim.simulation import Plant, run_closed_loop

# Rate limits per step: 0.2 m/s, 0.1 rad.
SETTINGS = MpcSettings.from_parameters(dict(horizon_steps=5))
PREVIOUS = np.array([1.2, 0.1])
# Within every limit: speed and steering ramps no faster than one step allows.
INSIDE = ((1.4, 0.15), (1.6, 0.25), (1.8, 0.35), (1.95, 0.45), (2.0, 0.5))


def plan(*rows: tuple[float, float] | list[float]) -> np.ndarray:
    return np.array(rows, dtype=float)


def test_a_plan_within_bounds_and_rates_is_no_violation():
    assert not plan_violates_limits(plan(*INSIDE), SETTINGS, PREVIOUS)


@pytest.mark.parametrize(
    ("row", "column", "value"),
    [(4, 1, 0.53), (4, 0, 2.01), (3, 1, 0.1), (0, 0, 1.45)],
    ids=["steering_bound", "speed_bound", "later_steering_rate", "first_speed_rate"],
)
def test_a_plan_past_a_bound_or_a_rate_limit_is_a_violation(row, column, value):
    broken = plan(*INSIDE)
    broken[row, column] = value
    assert plan_violates_limits(broken, SETTINGS, PREVIOUS)


def test_reversing_is_a_violation_even_without_a_previous_command():
    assert plan_violates_limits(plan([-0.01, 0.0], [0.0, 0.0]), SETTINGS, None)


def test_the_first_rate_limit_counts_from_the_previous_command_over_the_elapsed_time():
    first = plan([1.3, 0.1], [1.3, 0.1])  # 0.1 m/s from the previous command
    assert not plan_violates_limits(first, SETTINGS, PREVIOUS, elapsed=0.05)
    assert plan_violates_limits(first, SETTINGS, PREVIOUS, elapsed=0.04)
    assert not plan_violates_limits(plan([0.0, -0.5], [0.0, -0.45]), SETTINGS, None)


def test_steps_count_once_whether_their_command_or_their_plan_broke_a_limit():
    commands = np.array([[1.0, 0.0], [2.5, 0.0], [1.0, 0.0], [2.5, 0.0]])
    violations = count_violations(commands, SETTINGS.input_lower, SETTINGS.input_upper,
                                  [False, True, True, False])
    assert violations == 3


def result_with_plan(raw: np.ndarray) -> MpcResult:
    clipped = np.clip(raw, SETTINGS.input_lower, SETTINGS.input_upper)
    return MpcResult(command=clipped[0], predicted_states=np.zeros((len(raw) + 1, 3)),
                     predicted_inputs=clipped, status=MpcStatus.SOLVED, solver_status="solved",
                     iterations=1, solve_time_s=0.0, compute_time_s=0.0, raw_inputs=raw)


class ScriptedController:
    """Replays given QP results; what a broken MPC would have produced."""

    settings = SETTINGS

    def __init__(self, results: list[MpcResult]) -> None:
        self.results = results
        self.previous_command: np.ndarray | None = PREVIOUS

    def step(self, time: float, state: np.ndarray) -> TrackingStep:
        result = self.results.pop(0)
        self.previous_command = result.command
        return TrackingStep(time, result.command, result, None, result.status.value)


def test_the_offline_loop_records_plans_that_broke_a_limit_even_when_the_command_did_not():
    good = plan([1.1, 0.1], [1.2, 0.1])
    jump = plan([1.1, 0.1], [1.6, 0.1])  # 0.5 m/s in one step: only the plan shows it
    controller = ScriptedController([result_with_plan(good), result_with_plan(jump),
                                     result_with_plan(good)])
    log = run_closed_loop(controller, Plant(SETTINGS.geometry, np.zeros(3)), 0.3)
    assert log.plan_violations == [False, True, False]
    metrics = tracking_metrics(log.array("times"), log.array("states"), log.array("states"),
                               log.array("commands"), SETTINGS.input_lower,
                               SETTINGS.input_upper, 0, np.zeros(3), log.plan_violations)
    assert metrics["constraint_violations"] == 1


def run_study3(mpc_change=None, duration: float = 4.0):
    run = STUDY_RUNS["study3"]
    settings = MpcSettings.from_parameters({})
    tracker = MpcTracker(settings, run.reference(settings.geometry))
    if mpc_change is not None:
        mpc_change(tracker.mpc)
    tracker.start_from(np.array(run.reference_input))
    plant = Plant(settings.geometry, np.array(run.initial_state),
                  initial_steering=run.reference_input[1])
    return run_closed_loop(tracker, plant, duration)


def bound_the_deviation_as_the_study_did(mpc: LtvMpc) -> None:
    """Drop u_r from the input-bound rows: then the bounds are on w = u - u_r."""
    n = mpc.settings.horizon_steps
    inputs = 2 * n
    mpc._input_map[:inputs, :inputs] = 0.0
    mpc._input_map[2 * inputs:3 * inputs, :inputs] = 0.0


def test_study_run_3_keeps_every_limit_in_its_qp_solutions():
    log = run_study3()
    assert not any(log.plan_violations)
    assert all(step.mpc.raw_inputs is not None for step in log.steps)


def test_bounds_on_the_deviation_show_up_as_violations_in_the_offline_loop():
    log = run_study3(bound_the_deviation_as_the_study_did)
    assert sum(log.plan_violations) > 0
    # The clipped commands alone would not have shown it.
    commands = log.array("commands")
    assert count_violations(commands, SETTINGS.input_lower, SETTINGS.input_upper) == 0
