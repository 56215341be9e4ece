# SPDX-License-Identifier: Apache-2.0
"""benchmarks/reversing.py --family: its samples are the plant family's, on KS, drawn
deterministically; its scenarios are the vehicle's; its targets are issue 21's; its
clearance column is a distance to the parked cars (no full runs)."""

import importlib.util
import math
import sys
from pathlib import Path

import pytest

from mpc_tracker.sim.family import load_family, sample_family
from mpc_tracker.sim.plants import vehicle_parameters

_REVERSING = Path(__file__).resolve().parent.parent / "benchmarks" / "reversing.py"
_spec = importlib.util.spec_from_file_location("reversing_benchmark", _REVERSING)
benchmark = importlib.util.module_from_spec(_spec)
sys.modules[_spec.name] = benchmark
_spec.loader.exec_module(benchmark)


def test_the_family_samples_are_the_same_for_the_same_seed_and_all_ks():
    first = benchmark.family_samples(3, seed=4, vehicles=[1, 2, 3])
    again = benchmark.family_samples(3, seed=4, vehicles=[1, 2, 3])
    assert [(s.vehicle, s.index) for s in first] == [(v, i) for v in (1, 2, 3) for i in range(3)]
    assert first == again
    assert {s.model for s in first} == {"ks"}
    # The family's own values (compare --plant-family's sample i), only the model replaced;
    # growing the family keeps the samples it had.
    family = load_family(benchmark.FAMILY_FILE)
    drawn = sample_family(family, [1, 2, 3], 3, 4)
    assert [(s.plant, s.told, s.told_factors) for s in first] == [
        (s.plant, s.told, s.told_factors) for s in drawn]
    assert {s.model for s in drawn} == {"st", "mb"}
    assert benchmark.family_samples(5, seed=4, vehicles=[2])[:3] == first[3:6]
    other = benchmark.family_samples(3, seed=5, vehicles=[1, 2, 3])
    assert all(a.plant != b.plant for a, b in zip(first, other, strict=True))
    for sample in first:
        speed_loop = sample.plant["plant_speed_time_constant"]
        assert 0.7 * speed_loop <= sample.told["speed_time_constant"] <= 1.3 * speed_loop
    # --zero-speed-bias: the wheel-speed bias alone set to 0.
    unbiased = benchmark.family_samples(3, seed=4, vehicles=[1, 2, 3], zero_speed_bias=True)
    for a, b in zip(first, unbiased, strict=True):
        assert b.plant == {**a.plant, "plant_speed_bias": 0.0} and b.told == a.told


@pytest.mark.parametrize("vehicle", [1, 2, 3])
def test_each_vehicle_runs_with_its_own_yaml_body_and_gains(vehicle):
    values = benchmark.family_shipped(vehicle)
    p = vehicle_parameters(vehicle)
    assert values["vehicle"] == vehicle
    assert values["wheelbase"] == pytest.approx(p.a + p.b)
    assert values["vehicle_width"] == pytest.approx(p.w)
    length = values["wheelbase"] + values["vehicle_front_overhang"] + \
        values["vehicle_rear_overhang"]
    assert length == pytest.approx(p.l)
    gains = benchmark.family_gains(benchmark.load_tuned(benchmark.CONFIG / "baselines.yaml"),
                                   "pure_pursuit", vehicle)
    tuned = benchmark.load_tuned(benchmark.CONFIG / "baselines.yaml")["pure_pursuit"]
    assert gains == {k: float(v) for k, v in tuned[f"family_vehicle_{vehicle}"].items()}


def _run(reverse_rms, goal_error=0.05, heading=0.01, cusps_stopped=True, violations=0,
         goal=True):
    """An MPC run's numbers; the goal judged where the car came to rest (``rest_*``)."""
    return {"reverse": (reverse_rms, 2 * reverse_rms), "goal": goal, "goal_error": 0.5,
            "goal_heading": 0.5, "rest_error": goal_error, "rest_heading": heading,
            "cusps_stopped": cusps_stopped, "violations": violations}


def test_the_targets_are_issue_21s():
    met = benchmark.family_targets(_run(0.04), 0.5, 1.0)
    assert met == dict.fromkeys(("goal", "reverse_rms", "cusps", "ratio", "violations"), True)
    assert not benchmark.family_targets(_run(0.06), 0.5, 1.0)["reverse_rms"]
    assert benchmark.family_targets(_run(0.06), 0.5, 2.0)["reverse_rms"]  # 10 cm at 2 m/s
    assert not benchmark.family_targets(_run(0.11), 0.5, 2.0)["reverse_rms"]
    assert not benchmark.family_targets(_run(0.01, goal_error=0.101), 0.5, 1.0)["goal"]
    assert not benchmark.family_targets(_run(0.01, heading=0.051), 0.5, 1.0)["goal"]
    assert not benchmark.family_targets(_run(0.01, goal=False), 0.5, 1.0)["goal"]
    assert not benchmark.family_targets(_run(0.01, cusps_stopped=False), 0.5, 1.0)["cusps"]
    assert not benchmark.family_targets(_run(0.01, violations=1), 0.5, 1.0)["violations"]
    assert not benchmark.family_targets(_run(0.01), 0.71, 1.0)["ratio"]
    assert not benchmark.family_targets(_run(0.01), math.nan, 1.0)["ratio"]
    # A run that stopped short has the RMS of a part: no ratio target met.
    assert not benchmark.family_targets(_run(0.01, goal=False), 0.5, 1.0)["ratio"]


@pytest.mark.parametrize("argv, message", [
    (["--family", "0"], "--family must be a positive number of samples, got 0"),
    (["--family", "1", "--vehicles", "two"], "--vehicles: expected comma-separated numbers"),
    (["--family", "1", "--scenarios", "u_turn"], "--scenarios: unknown u_turn"),
])
def test_bad_family_arguments_get_one_line(argv, message, capsys):
    with pytest.raises(SystemExit) as exit_info:
        benchmark.main(argv)
    assert exit_info.value.code == 2
    error = capsys.readouterr().err.strip().splitlines()[-1]
    assert message in error and "Traceback" not in error


def test_the_clearance_column_is_the_driven_bodys_distance_to_the_parked_cars():
    pytest.importorskip("ompl")
    from mpc_tracker.params import resolve
    from mpc_tracker.sim.manoeuvres import scenario_poses

    poses = scenario_poses("parallel_parking", resolve({}))  # antenna poses, vehicle heading
    assert 0.0 < benchmark.parking_clearance(poses, {}, "parallel_parking") < 0.2
    # Parked 2 m further along, the body is inside the car ahead.
    assert benchmark.parking_clearance(poses + [2.0, 0.0, 0.0], {}, "parallel_parking") == 0.0


def test_a_noisy_biased_wheel_speed_switches_each_cusp_at_rest_on_a_held_out_plant():
    # Vehicle 2, seed 1's sample 1 (speed loop 0.43 s, told 0.56; wheel speed -0.19 m/s
    # biased, 0.04 m/s noise): switched on one sample each, its wheel speed 2 sigma off,
    # the car still rolling at 0.12-0.13 m/s, 86 and 104 mm from its two cusps. At rest is
    # now CUSP_STOP_HOLD_S of slow samples: 20 and 31 mm, at 0.09 and 0.05 m/s (the bias
    # learnt 0.02 m/s short of the drawn one).
    from mpc_tracker.sim.manoeuvres import run_manoeuvre

    sample = benchmark.family_samples(2, seed=1, vehicles=[2])[1]
    values = {**sample.values(benchmark.family_shipped(2)), "reverse_speed_limit": 2.0,
              "path_speed": 2.0}
    run = run_manoeuvre(benchmark.family_poses("three_point_turn", values), values,
                        benchmark.FAMILY_DURATION)
    segments = [step.reference.progress.segment for step in run.log.steps]
    switches = [segments.index(cusp + 1) for cusp in range(2)]
    applied = run.log.array("applied")
    rolling = [abs(float(applied[k - 1, 0])) for k in switches]
    assert max(rolling) < 0.1, rolling  # the plant's speed when it was judged at rest
    assert max(run.metrics["cusp_stop_errors_m"]) < 0.05, run.metrics["cusp_stop_errors_m"]
