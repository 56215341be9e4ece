# SPDX-License-Identifier: Apache-2.0
"""benchmarks/speed.py: its JSON has the documented shape, and its ratios and targets are the
ones its medians give (no wall-time threshold: the machine is shared)."""

import importlib.util
import json
import math
import sys
from pathlib import Path

import numpy as np
import pytest

from mpc_tracker.params import resolve

_SPEED = Path(__file__).resolve().parent.parent / "benchmarks" / "speed.py"
_spec = importlib.util.spec_from_file_location("speed_benchmark", _SPEED)
benchmark = importlib.util.module_from_spec(_spec)
sys.modules[_spec.name] = benchmark  # dataclasses look their module up there
_spec.loader.exec_module(benchmark)
main = benchmark.main

try:
    import cvxpy  # noqa: F401  (benchmark-only dependency: requirements-bench.txt)

    HAVE_CVXPY = True
except ImportError:
    HAVE_CVXPY = False


def positive(value) -> bool:
    return isinstance(value, float) and math.isfinite(value) and value > 0.0


@pytest.fixture(scope="module")
def quick_results(tmp_path_factory):
    path = tmp_path_factory.mktemp("bench") / "out" / "bench.json"
    assert main(["--quick", "--json", str(path)]) == 0
    return json.loads(path.read_text())


def test_quick_bench_writes_the_documented_json(quick_results):
    results = quick_results
    horizons = {"10", "20", "50", "100"}
    assert set(results["step_ms"]) == set(results["horizons"]) == horizons
    for horizon, stats in results["step_ms"].items():
        measured = results["horizons"][horizon]
        assert positive(stats["median"]), horizon
        assert stats["median"] <= stats["p90"] <= stats["p99"] <= stats["max"], horizon
        assert stats == {k: measured["step"][k] for k in ("median", "p90", "p99", "max")}
        for name in ("osqp_solve", "osqp_update", "osqp_round_trip"):
            assert positive(results[f"{name}_ms"][horizon]), (name, horizon)
            assert results[f"{name}_ms"][horizon] == measured[name]["median"], (name, horizon)
    assert set(results["targets"]) == set(benchmark.TARGETS)


def test_the_ratios_are_the_ratios_of_the_medians(quick_results):
    """Each ratio the report and the targets quote is computed from the medians it names."""
    results = quick_results
    step_10 = results["step_ms"]["10"]["median"]
    solve_10, update_10 = results["osqp_solve_ms"]["10"], results["osqp_update_ms"]["10"]
    assert results["ratio_vs_osqp_solve"] == pytest.approx(step_10 / solve_10)
    assert results["ratio_vs_osqp_update_and_solve"] == pytest.approx(
        step_10 / (solve_10 + update_10))
    assert results["ratio_horizon_100_vs_10"] == pytest.approx(
        results["step_ms"]["100"]["median"] / step_10)
    offline = results["offline"]
    assert offline["simulated_s"] == pytest.approx(60.0)  # the 60 s study run
    assert len(offline["wall_s_all"]) == results["options"]["offline_runs"] == 1
    assert all(positive(wall) for wall in offline["wall_s_all"])
    assert offline["wall_s"] == pytest.approx(float(np.median(offline["wall_s_all"])))
    assert results["offline_realtime_factor"] == pytest.approx(
        offline["simulated_s"] / offline["wall_s"])
    pursuit = results["pure_pursuit"]
    assert pursuit["measured"]
    assert results["pure_pursuit_step_ms"] == pursuit["step"]["median"]
    assert results["mpc_tracker_path_step_ms"] == pursuit["mpc_tracker_step"]["median"]
    assert positive(results["pure_pursuit_step_ms"])
    assert positive(results["mpc_tracker_path_step_ms"])


def test_each_target_holds_its_measured_value_and_says_whether_it_is_met(quick_results):
    results = quick_results
    measured = {name: results[name] for name in benchmark.TARGETS if name in results}
    measured["step_ms_horizon_10"] = results["step_ms"]["10"]["median"]
    for name, (relation, bound) in benchmark.TARGETS.items():
        target = results["targets"][name]
        assert target["value"] == measured[name], name
        assert target["target"] == f"{relation} {bound:g}", name
        if target["value"] is None:  # ratio_vs_cvxpy without cvxpy
            assert target["met"] is None, name
        else:
            value = target["value"]
            assert target["met"] is (value <= bound if relation == "<=" else value >= bound)


def test_replayed_steps_are_the_closed_loop_and_bare_osqp_repeats_its_iterations(quick_results):
    for horizon, measured in quick_results["horizons"].items():
        assert measured["replay_matches_closed_loop"], horizon
        assert measured["bare_osqp_iterations_match"], horizon


def test_actuated_rows_time_the_five_mpcs_at_horizon_20_on_the_same_problems(quick_results):
    actuated = quick_results["actuated"]
    assert actuated["measured"] and actuated["horizon"] == 20 and actuated["steps"] > 0
    variants = actuated["variants"]
    assert set(variants) == {"kinematic", "servo", "speed_servo", "vehicle",
                             "vehicle_without_lateral_jerk"}
    for name, variant in variants.items():
        assert positive(variant["step"]["median"]), name
        assert variant["step"]["count"] == 2 * actuated["steps"], name  # two quick passes
        assert positive(variant["osqp_run"]["median"]), name
    # The kinematic MPC plans from the antenna state; the others also carry the wheels.
    assert variants["kinematic"]["state_size"] == 3
    assert variants["kinematic"]["steering_time_constant"] == 0.0
    assert variants["servo"]["state_size"] == variants["vehicle"]["state_size"] == 4
    assert variants["servo"]["steering_time_constant"] > 0.0
    assert variants["servo"]["prediction_model"] == "kinematic"
    assert variants["servo"]["disturbance_time_constant"] == 0.0
    assert variants["speed_servo"]["state_size"] == 5  # and the speed
    assert variants["speed_servo"]["speed_time_constant"] > 0.0 == variants["servo"][
        "speed_time_constant"]
    assert variants["vehicle"]["prediction_model"] == "dynamic"
    assert variants["vehicle"]["disturbance_time_constant"] > 0.0
    # The vehicle's MPC replayed on its own recorded steps gives the closed loop's commands.
    assert actuated["replay_matches_closed_loop"]
    kinematic = variants["kinematic"]["step"]["median"]
    for name in ("servo", "speed_servo", "vehicle"):
        variant = name
        ratio = quick_results[f"ratio_{name}_vs_kinematic"]
        assert ratio == pytest.approx(variants[variant]["step"]["median"] / kinematic)
    # The car file's lateral-jerk weight, and the same MPC without it.
    assert variants["vehicle"]["lateral_jerk_weight"] > 0.0
    for name in ("kinematic", "servo", "speed_servo", "vehicle_without_lateral_jerk"):
        assert variants[name]["lateral_jerk_weight"] == 0.0, name
    assert quick_results["actuated"]["ratio_lateral_jerk_vs_without"] == pytest.approx(
        variants["vehicle"]["step"]["median"]
        / variants["vehicle_without_lateral_jerk"]["step"]["median"])
    target = quick_results["targets"]["ratio_servo_vs_kinematic"]
    assert target["target"] == "<= 1.5"
    assert target["value"] == quick_results["ratio_servo_vs_kinematic"]
    assert target["met"] is (target["value"] <= 1.5)


def test_recorded_vehicle_problems_carry_the_wheels_and_the_learnt_disturbance():
    values, problems, commands = benchmark.record_vehicle_problems(resolve({}), 1.0)
    assert values["plant_model"] == "st" and values["vehicle"] == 2
    assert len(problems) == len(commands) > 0
    assert all(p.state.shape == (4,) and p.disturbance.shape == (2,) for p in problems)
    assert all(p.reference_states.shape == (21, 3) for p in problems)
    kinematic = benchmark.MpcSettings.from_parameters(
        dict(values, **benchmark.ACTUATED_VARIANTS["kinematic"]))
    servo = benchmark.MpcSettings.from_parameters(
        dict(values, **benchmark.ACTUATED_VARIANTS["servo"]))
    assert kinematic.actuated is None and servo.actuated is not None
    assert all(p.state.shape == (3,) and p.disturbance is None
               for p in benchmark.variant_problems(kinematic, problems))
    assert all(p.state.shape == (4,) and p.disturbance is None
               for p in benchmark.variant_problems(servo, problems))
    # The recording stops with the run: trackers built afterwards use the plain MPC.
    from mpc_tracker.control import tracking_step

    assert tracking_step.LtvMpc is benchmark.LtvMpc


def test_cvxpy_rows_are_measured_when_cvxpy_is_installed_else_skipped_with_a_note(quick_results):
    cvxpy = quick_results["cvxpy"]
    if HAVE_CVXPY:
        assert cvxpy["measured"]
        assert positive(quick_results["cvxpy_step_ms"])
        assert positive(quick_results["ratio_vs_cvxpy"])
        # The same MPC: the commands agree to about the solver tolerance.
        assert cvxpy["max_command_difference"] < 1e-2
    else:
        assert not cvxpy["measured"] and "cvxpy is not installed" in cvxpy["note"]
        assert quick_results["cvxpy_step_ms"] is None
        assert quick_results["ratio_vs_cvxpy"] is None


def test_a_missing_cvxpy_baseline_skips_its_rows_with_a_note(monkeypatch, tmp_path):
    monkeypatch.setattr(benchmark, "CVXPY_BASELINE", tmp_path / "missing.py")
    if HAVE_CVXPY:
        settings, problems, commands = benchmark.record_problems(resolve({}), 10, 1.0)
        result = benchmark.measure_cvxpy(settings, problems, commands, 3)
        assert not result["measured"]
        assert "missing.py not found" in result["note"]
    else:
        function, note = benchmark.load_cvxpy_baseline()
        assert function is None and "not installed" in note


def test_timing_stats_are_percentiles_in_milliseconds():
    stats = benchmark.timing_stats(np.arange(1, 101) * 1e-3)
    assert stats["median"] == pytest.approx(50.5)
    assert stats["p90"] == pytest.approx(90.1)
    assert stats["max"] == pytest.approx(100.0)
    assert stats["count"] == 100
    assert math.isnan(benchmark.timing_stats([])["median"])


def test_json_path_that_is_a_directory_is_a_one_line_error(tmp_path, capsys):
    assert main(["--quick", "--json", str(tmp_path)]) == 2
    error = capsys.readouterr().err.strip()
    assert error.startswith("benchmarks/speed.py: error:") and "is a directory" in error
    assert "\n" not in error
