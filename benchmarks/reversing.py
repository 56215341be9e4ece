# SPDX-License-Identifier: Apache-2.0
"""Cross-track error driving forward and in reverse along paths with cusps (issue 21).

One row per manoeuvre x plant x reverse speed x MPC variant: RMS and max distance (m) of the
true antenna point to the tracked segment, over the forward and over the reverse segments,
the largest distance from a cusp when the next segment began, and the goal. The antenna
ahead of the rear axle trails when reversing (its zero dynamics are unstable: the
non-minimum-phase side), so the horizon and weights are varied::

    python benchmarks/reversing.py            # every row, as a Markdown table
    python benchmarks/reversing.py --quick    # the kinematic plant only
    python benchmarks/reversing.py --family 5 # the plant family on KS (below)

``--family N``: samples 0 .. N - 1 of each vehicle of config/plant_family.yaml
(mpc_tracker/sim/family.py: the same sample values as ``compare --plant-family`` at the same
``--seed``, speed loop, servo, delay and sensors), every one on CommonRoad's KS model: its
ST and MB diverge for v < 0, and the family's yaw inertia and cornering stiffness, which only
ST and MB have, do not apply. The MPC runs with config/vehicle_N.yaml as shipped, told the
sample's speed loop, servo and delay within its 0.7-1.3 factors; the reversing pure pursuit
with one set of gains per vehicle (``family_vehicle_N`` of config/baselines.yaml, else
``vehicle_N``). Scenarios: the three-point turn and the reverse S of MANOEUVRES on the
vehicle's geometry, and the parallel parking planned for the vehicle (sim/parking.py) into
gaps of 2.25 and 1.5 car lengths (parallel_parking, tight_parking), at reverse speeds 1 and
2 m/s; the body (width, overhangs) is CommonRoad's car's. The final pose is judged where the
car came to rest (FAMILY_SETTLE s after the goal). Every row, then per
scenario x speed how many samples meet each of issue 21's targets and the MPC / pure pursuit
RMS ratio's median and worst. ``--zero-speed-bias`` sets the wheel-speed sensor's drawn bias
to 0, ``--kinematic-column`` adds the MPC with the kinematic model (the model KS is),
``--scenarios`` picks some, ``--clearance`` adds each parking run's least distance from
the driven body to the parked cars (shapely's polygons); docs/evaluation.md has the measured
tables.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import statistics
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from mpc_tracker.commands.compare import family_gains, vehicle_values
from mpc_tracker.control.collision import footprint_polygon
from mpc_tracker.control.model import VehicleGeometry
from mpc_tracker.control.reference import PathError
from mpc_tracker.params import load_parameter_file, resolve
from mpc_tracker.sim.baselines import load_tuned, tuned_gains
from mpc_tracker.sim.family import FamilyError, PlantSample, load_family, sample_family
from mpc_tracker.sim.manoeuvres import (
    MANOEUVRES,
    manoeuvre_poses,
    run_manoeuvre,
    scenario_poses,
)
from mpc_tracker.sim.parking import SCENARIO_GAPS, parking_scene
from mpc_tracker.sim.plants import vehicle_parameters

CONFIG = Path(__file__).resolve().parents[1] / "config"
# CommonRoad KS of vehicle 2 with its YAML (as shipped: the dynamic prediction model), a
# 0.3 s speed loop and 0.1 s servo (told), 2 cm GPS noise; and the same with the kinematic
# prediction model, the model KS is (no tyre slip). CommonRoad's ST and MB diverge when
# v < 0 (their tyre slip angle -u / v), so no plant with slip can drive these backwards.
KS_V2 = {**load_parameter_file(CONFIG / "vehicle_2.yaml", "controller"),
         "delay_compensation": 0.0,  # the plant has no delay: told so
         "plant_model": "ks", "plant_speed_time_constant": 0.3,
         "plant_steering_time_constant": 0.1, "speed_time_constant": 0.3,
         "steering_time_constant": 0.1, "plant_gps_noise_std": 0.02}
PLANTS: dict[str, dict[str, Any]] = {
    "kinematic": {},
    "ks_v2_lags_noise": KS_V2,
    "ks_v2_lags_noise, kinematic model": {**KS_V2, "prediction_model": "kinematic",
                                          "disturbance_time_constant": 0.0},
}
VARIANTS: dict[str, dict[str, Any]] = {
    "default (N 20, Q 10/10/20)": {},
    "N 10": {"horizon_steps": 10},
    "N 40": {"horizon_steps": 40},
    "heading weight 100": {"state_weights": [10.0, 10.0, 100.0],
                           "terminal_weights": [300.0, 300.0, 3000.0]},
    "position weight 50": {"state_weights": [50.0, 50.0, 20.0]},
}
# The reversing pure pursuit with config/baselines.yaml's gains for that plant's car.
PURE_PURSUIT = "pure pursuit (tuned gains)"
GAIN_KEYS = {"kinematic": "default", "ks_v2_lags_noise": "vehicle_2",
             "ks_v2_lags_noise, kinematic model": "vehicle_2"}
SCENARIOS = ("three_point_turn", "reverse_s", "straight_reverse")
SPEEDS = (1.0, 2.0)  # m/s, reverse_speed_limit (and path_speed 2 m/s forward)


def _pooled(rows: list[dict[str, Any]], direction: int) -> tuple[float, float]:
    """RMS (over all steps) and max of the segments of one direction."""
    chosen = [row for row in rows if row["direction"] == direction and row["steps"] > 0]
    if not chosen:
        return math.nan, math.nan
    steps = sum(row["steps"] for row in chosen)
    mean_square = sum(row["rms_m"] ** 2 * row["steps"] for row in chosen) / steps
    return math.sqrt(mean_square), max(row["max_m"] for row in chosen)


def row(scenario: str, plant: str, speed: float, variant: str) -> dict[str, Any]:
    """One measured row."""
    values = {**PLANTS[plant], **VARIANTS.get(variant, {}), "reverse_speed_limit": speed,
              "path_speed": 2.0}
    controller, gains = "mpc", None
    if variant == PURE_PURSUIT:
        controller = "pure_pursuit"
        gains = tuned_gains(load_tuned(CONFIG / "baselines.yaml"), controller,
                            GAIN_KEYS[plant])
    geometry = VehicleGeometry(float(values.get("wheelbase", 2.5)),
                               float(values.get("gps_offset_forward", 1.25)),
                               float(values.get("gps_offset_left", 0.0)))
    poses = manoeuvre_poses(MANOEUVRES[scenario], geometry, heading=0.3)
    metrics = run_manoeuvre(poses, values, controller=controller, gains=gains).metrics
    forward = _pooled(metrics["segments"], 1)
    reverse = _pooled(metrics["segments"], -1)
    cusps = [math.nan if error is None else error for error in metrics["cusp_stop_errors_m"]]
    return {"scenario": scenario, "plant": plant, "speed": speed, "variant": variant,
            "forward": forward, "reverse": reverse,
            "cusp_max": max(cusps) if cusps else math.nan,
            "goal": metrics["goal_reached"], "goal_error": metrics["goal_position_error_m"],
            "wrong_sign": sum(row["wrong_sign_commands"] for row in metrics["segments"])}


# --family: config/plant_family.yaml's samples, each on CommonRoad's KS model (see above).
FAMILY_FILE = CONFIG / "plant_family.yaml"
FAMILY_MODEL = "ks"
FAMILY_SCENARIOS = ("three_point_turn", "reverse_s", "parallel_parking", "tight_parking")
# Issue 21's targets: final pose, reverse cross-track RMS per reverse speed (m), the MPC's
# RMS against the reversing pure pursuit's on the same plant.
GOAL_POSITION_TARGET = 0.10  # m
GOAL_HEADING_TARGET = 0.05  # rad
REVERSE_RMS_TARGETS = {1.0: 0.05, 2.0: 0.10}  # reverse speed (m/s) -> m
RATIO_TARGET = 0.7
# s: every family run ends here (the scenarios take 20-35 s at 1 m/s in reverse); a run
# not at its goal by then did not reach it.
FAMILY_DURATION = 60.0
# s the car is held after its goal: the final pose judged is where it came to rest (the
# goal counts goal_tolerance before the end, of the delay-compensated state, while the car
# still rolls; a 0.5 s speed loop has stopped within 5 s).
FAMILY_SETTLE = 5.0


def family_samples(size: int, seed: int = 0, vehicles: Sequence[int] | None = None,
                   path: Path = FAMILY_FILE, zero_speed_bias: bool = False
                   ) -> list[PlantSample]:
    """Samples 0 .. ``size`` - 1 of each vehicle, every one on KS (``sample_family``'s values).

    The family's ``models`` are replaced, nothing else: sample i has the speed loop, servo,
    delay, sensor noise and noise seed of ``compare --plant-family``'s sample i.
    ``zero_speed_bias``: the wheel-speed sensor's bias set to 0 (all else as drawn).
    """
    family = load_family(path)
    chosen = tuple(vehicles) if vehicles else family.vehicles
    samples = [dataclasses.replace(sample, model=FAMILY_MODEL)
               for sample in sample_family(family, chosen, size, seed)]
    if zero_speed_bias:
        samples = [dataclasses.replace(sample, plant={**sample.plant, "plant_speed_bias": 0.0})
                   for sample in samples]
    return samples


def commonroad_body(vehicle: int) -> dict[str, float]:
    """The car's body from CommonRoad's length ``l`` and width ``w`` (its YAML has none).

    The library gives no overhangs: the body is centred on the wheelbase's middle, as
    CommonRoad's planners place a car's rectangle. It sizes the parking scenes (the gaps are
    2.25 and 1.5 car lengths) and the footprints their plans are checked with.
    """
    p = vehicle_parameters(vehicle)
    overhang = 0.5 * (float(p.l) - (float(p.a) + float(p.b)))
    return {"vehicle_width": float(p.w), "vehicle_front_overhang": overhang,
            "vehicle_rear_overhang": overhang}


def family_shipped(vehicle: int, path: Path = FAMILY_FILE) -> dict[str, Any]:
    """The vehicle's values: ``compare``'s (the family's params, its YAML over them), its body.

    The body is :func:`commonroad_body`'s.
    """
    return {**vehicle_values(resolve(dict(load_family(path).params)), str(vehicle)),
            **commonroad_body(vehicle)}


def family_poses(scenario: str, values: dict[str, Any]) -> np.ndarray:
    """Antenna poses of ``scenario`` for the vehicle of ``values`` (PathError: cannot drive it).

    The three-point turn and the reverse S are MANOEUVRES' moves driven by the vehicle's own
    geometry (its wheelbase and antenna); the parking is planned for the car (scenario_poses).
    """
    if scenario in MANOEUVRES:
        return manoeuvre_poses(MANOEUVRES[scenario], VehicleGeometry.from_parameters(values),
                               heading=0.3)
    return scenario_poses(scenario, values)


def parking_clearance(states: np.ndarray, values: dict[str, Any], scenario: str) -> float:
    """m: the driven body's least distance to the parked cars of a parking ``scenario``.

    The true antenna states (K, 3) taken back to the rear axle, the car's footprint there
    and the scene's cars as shapely's polygons (not the planner's grid check); 0 where they
    touch or overlap.
    """
    from shapely.geometry import Polygon, box

    resolved = resolve(dict(values))
    footprint = footprint_polygon(resolved)
    scene = parking_scene(footprint, SCENARIO_GAPS[scenario])
    geometry = VehicleGeometry.from_parameters(resolved)
    rear_x, rear_y = geometry.rear_axle(states[:, 0], states[:, 1], states[:, 2])
    cars = [box(*obstacle) for obstacle in scene.obstacles]
    nearest = math.inf
    for x, y, heading in zip(rear_x, rear_y, states[:, 2], strict=True):
        c, s = math.cos(heading), math.sin(heading)
        body = Polygon([(x + c * u - s * v, y + s * u + c * v) for u, v in footprint])
        nearest = min(nearest, *(body.distance(car) for car in cars))
    return nearest


def _run_metrics(poses: np.ndarray, values: dict[str, Any], controller: str,
                 gains: dict[str, Any] | None, clearance_of: str | None = None
                 ) -> dict[str, Any]:
    """The numbers of one run: RMS per direction, cusps, goal, violations.

    ``clearance_of``: a parking scenario whose cars the run's clearance is measured to.
    """
    run = run_manoeuvre(poses, values, FAMILY_DURATION, controller, gains,
                        settle=FAMILY_SETTLE)
    metrics = run.metrics
    cusps = metrics["cusp_stop_errors_m"]
    clearance = (parking_clearance(run.log.array("states"), values, clearance_of)
                 if clearance_of else math.nan)
    return {"clearance": clearance,
            "rms": metrics["cross_track_rms_m"], "forward": _pooled(metrics["segments"], 1),
            "reverse": _pooled(metrics["segments"], -1),
            "cusps": cusps, "cusps_stopped": all(
                error is not None and error <= values["cusp_tolerance"] for error in cusps),
            "goal": metrics["goal_reached"], "goal_error": metrics["goal_position_error_m"],
            "goal_heading": metrics["goal_heading_error_rad"],
            "rest_error": metrics.get("settled_goal_position_error_m", math.nan),
            "rest_heading": metrics.get("settled_goal_heading_error_rad"),
            "violations": metrics["constraint_violations"]}


# The MPC columns: as shipped (config/vehicle_N.yaml: the dynamic prediction model, slip KS
# does not have), and with the kinematic model KS is, as the parking table above.
FAMILY_MPC: dict[str, dict[str, Any]] = {
    "MPC": {},
    "MPC (kinematic model)": {"prediction_model": "kinematic", "disturbance_time_constant": 0.0},
}


def family_row(sample: PlantSample, scenario: str, speed: float,
               shipped: dict[str, Any], gains: dict[str, Any],
               columns: Sequence[str] = ("MPC",), clearance: bool = False) -> dict[str, Any]:
    """One sample x scenario x reverse speed: each MPC column's run and the pure pursuit's.

    ``clearance``: each run's least distance to the parked cars too (parking scenarios).
    """
    values = {**sample.values(shipped), "reverse_speed_limit": speed, "path_speed": 2.0}
    base = {"vehicle": sample.vehicle, "sample": sample.index, "scenario": scenario,
            "speed": speed, "plant": dict(sample.plant), "told": dict(sample.told)}
    try:
        poses = family_poses(scenario, values)
    except PathError as error:
        return {**base, "refused": str(error)}
    clearance_of = scenario if clearance and scenario in SCENARIO_GAPS else None
    pure = _run_metrics(poses, values, "pure_pursuit", gains, clearance_of)
    runs = {}
    for name in columns:
        mpc = _run_metrics(poses, {**values, **FAMILY_MPC[name]}, "mpc", None, clearance_of)
        ratio = mpc["rms"] / pure["rms"] if pure["rms"] > 0.0 else math.nan
        reverse_ratio = (mpc["reverse"][0] / pure["reverse"][0] if pure["reverse"][0] > 0.0
                         else math.nan)
        runs[name] = {**mpc, "ratio": ratio, "reverse_ratio": reverse_ratio,
                      "targets": family_targets(mpc, ratio, speed)}
    return {**base, "mpc": runs, "pure_pursuit": pure}


def family_targets(mpc: dict[str, Any], ratio: float, speed: float) -> dict[str, bool]:
    """Which of issue 21's targets an MPC run meets (``ratio``: its RMS over the PP's).

    The final pose is where the car came to rest. A run that did not reach its goal meets
    no ratio target (its RMS is of a part).
    """
    heading = mpc["rest_heading"]
    reverse_target = REVERSE_RMS_TARGETS.get(speed, math.nan)
    return {
        "goal": bool(mpc["goal"]) and mpc["rest_error"] <= GOAL_POSITION_TARGET
        and heading is not None and heading <= GOAL_HEADING_TARGET,
        "reverse_rms": bool(mpc["reverse"][0] <= reverse_target),
        "cusps": bool(mpc["cusps_stopped"]),
        "ratio": bool(mpc["goal"]) and bool(ratio <= RATIO_TARGET),
        "violations": mpc["violations"] == 0,
    }


FAMILY_HEADER = ("| vehicle | sample | speed loop / servo / delay s | GPS cm | scenario "
                 "| reverse m/s | controller | fwd / rev RMS mm | fwd / rev max mm | cusps mm "
                 "| goal mm / mrad (at the goal step; at rest) | violations | RMS / PP's "
                 "| targets missed |")


def _cusps(errors: list[float | None]) -> str:
    return ", ".join("never" if e is None else f"{1e3 * e:.0f}" for e in errors) or "-"


def _goal(run: dict[str, Any]) -> str:
    def pose(error: float, heading: float | None) -> str:
        return f"{_mm(error)} / {'-' if heading is None else f'{1e3 * heading:.0f}'}"

    if not run["goal"]:
        return f"{pose(run['goal_error'], run['goal_heading'])} (not reached)"
    return (f"{pose(run['goal_error'], run['goal_heading'])}; "
            f"{pose(run['rest_error'], run['rest_heading'])}")


def family_lines(r: dict[str, Any], clearance: bool = False) -> list[str]:
    """The rows of one sample x scenario x speed: each MPC column, then the pure pursuit.

    ``clearance``: a last column, the run's least distance to the parked cars (mm).
    """
    plant = r["plant"]
    lags = (f"{plant['plant_speed_time_constant']:.2f} / "
            f"{plant['plant_steering_time_constant']:.2f} / {plant['plant_actuation_delay']:.2f}")
    head = (f"| {r['vehicle']} | {r['sample']} | {lags} | "
            f"{100 * plant['plant_gps_noise_std']:.1f} | {r['scenario']} | {r['speed']:g} |")
    if "refused" in r:
        return [head + f" - | cannot drive it: {r['refused']} |" + " |" * (7 if clearance else 6)]
    runs = [*r["mpc"].items(), (PURE_PURSUIT, r["pure_pursuit"])]
    lines = []
    for name, run in runs:
        ratio = f"{run['ratio']:.3f}" if "ratio" in run else "-"
        missed = ("-" if "targets" not in run else
                  ", ".join(t for t, met in run["targets"].items() if not met) or "none")
        lines.append(head + f" {name} | {_mm(run['forward'][0])} / {_mm(run['reverse'][0])} | "
                     f"{_mm(run['forward'][1])} / {_mm(run['reverse'][1])} | "
                     f"{_cusps(run['cusps'])} | {_goal(run)} | {run['violations']} | {ratio} | "
                     f"{missed} |" + (f" {_mm(run['clearance'])} |" if clearance else ""))
    return lines


def family_summary(rows: list[dict[str, Any]]) -> list[str]:
    """Per MPC column x scenario x speed: samples meeting each target, the ratios' spread."""
    lines = ["| controller | scenario | reverse m/s | samples run | cannot drive "
             "| goal 0.10 m / 0.05 rad | reverse RMS target | cusps within cusp_tolerance "
             "| RMS / PP's <= 0.7 | no violations | goal reached "
             "| RMS / PP's median / worst (goal reached) "
             "| rev RMS / PP's median / worst (goal reached) |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    keys = sorted({(r["scenario"], r["speed"]) for r in rows},
                  key=lambda k: (FAMILY_SCENARIOS.index(k[0]), k[1]))
    columns = [c for c in FAMILY_MPC if any(c in r.get("mpc", {}) for r in rows)]
    for column in columns:
        for scenario, speed in keys:
            chosen = [r for r in rows if (r["scenario"], r["speed"]) == (scenario, speed)]
            run = [r["mpc"][column] for r in chosen if "refused" not in r]
            reached = [m for m in run if m["goal"]]
            counts = [f"{sum(m['targets'][name] for m in run)}/{len(run)}"
                      for name in ("goal", "reverse_rms", "cusps", "ratio", "violations")]

            def spread(name: str, runs: list[dict[str, Any]] = reached) -> str:
                ratios = [m[name] for m in runs if np.isfinite(m[name])]
                if not ratios:
                    return "-"
                return f"{statistics.median(ratios):.3f} / {max(ratios):.3f}"

            lines.append(f"| {column} | {scenario} | {speed:g} | {len(run)} | "
                         f"{len(chosen) - len(run)} | " + " | ".join(counts)
                         + f" | {len(reached)}/{len(run)} | {spread('ratio')} | "
                         f"{spread('reverse_ratio')} |")
    return lines


def family_main(size: int, seed: int, vehicles: Sequence[int] | None,
                columns: Sequence[str] = ("MPC",), zero_speed_bias: bool = False,
                scenarios: Sequence[str] = FAMILY_SCENARIOS, clearance: bool = False) -> int:
    """Run the family, print every row and the summary (``clearance``: a column more)."""
    try:
        samples = family_samples(size, seed, vehicles, zero_speed_bias=zero_speed_bias)
    except FamilyError as error:
        print(f"reversing.py: {error}")
        return 2
    tuned = load_tuned(CONFIG / "baselines.yaml")
    shipped = {v: family_shipped(v) for v in {s.vehicle for s in samples}}
    gains = {v: family_gains(tuned, "pure_pursuit", v) for v in shipped}
    header = FAMILY_HEADER + (" closest to the parked cars mm |" if clearance else "")
    print(header)
    print("|" + "---|" * header.count(" | ") + "---|")
    rows = []
    for sample in samples:
        for scenario in scenarios:
            for speed in SPEEDS:
                r = family_row(sample, scenario, speed, shipped[sample.vehicle],
                               gains[sample.vehicle], columns, clearance)
                rows.append(r)
                print("\n".join(family_lines(r, clearance)), flush=True)
    print()
    print("\n".join(family_summary(rows)))
    return 0


def _mm(value: float) -> str:
    return "-" if not np.isfinite(value) else f"{1e3 * value:.1f}"


def main(argv: list[str] | None = None) -> int:
    """Print every row as a Markdown table."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="the kinematic plant only")
    parser.add_argument("--family", type=int, metavar="N",
                        help="N samples per vehicle of config/plant_family.yaml, on KS")
    parser.add_argument("--seed", type=int, default=0, help="the family's sampling seed")
    parser.add_argument("--vehicles", help="comma-separated vehicles (default: the family's)")
    parser.add_argument("--kinematic-column", action="store_true",
                        help="with --family: the MPC with the kinematic model too")
    parser.add_argument("--scenarios", help="with --family: comma-separated, of "
                        f"{', '.join(FAMILY_SCENARIOS)} (default: all)")
    parser.add_argument("--zero-speed-bias", action="store_true",
                        help="with --family: the wheel-speed sensor without its drawn bias")
    parser.add_argument("--clearance", action="store_true",
                        help="with --family: each parking run's least distance to the parked "
                        "cars (shapely)")
    args = parser.parse_args(argv)
    if args.family is not None:
        if args.family < 1:
            parser.error(f"--family must be a positive number of samples, got {args.family}")
        try:
            vehicles = ([int(v) for v in args.vehicles.split(",")] if args.vehicles
                        else None)
        except ValueError:
            parser.error(f"--vehicles: expected comma-separated numbers, got {args.vehicles!r}")
        scenarios = (tuple(args.scenarios.split(",")) if args.scenarios
                     else FAMILY_SCENARIOS)
        unknown = [name for name in scenarios if name not in FAMILY_SCENARIOS]
        if unknown:
            parser.error(f"--scenarios: unknown {', '.join(unknown)} (expected some of "
                         f"{', '.join(FAMILY_SCENARIOS)})")
        columns = tuple(FAMILY_MPC) if args.kinematic_column else ("MPC",)
        return family_main(args.family, args.seed, vehicles, columns, args.zero_speed_bias,
                           scenarios, args.clearance)
    plants = ("kinematic",) if args.quick else tuple(PLANTS)
    print("| scenario | plant | reverse m/s | variant | fwd RMS mm | fwd max mm | rev RMS mm "
          "| rev max mm | cusp stop max mm | goal | goal error mm | wrong-sign v |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    for scenario in SCENARIOS:
        for plant in plants:
            for speed in SPEEDS:
                for variant in (*VARIANTS, PURE_PURSUIT):
                    r = row(scenario, plant, speed, variant)
                    print(f"| {scenario} | {plant} | {speed:g} | {variant} | "
                          f"{_mm(r['forward'][0])} | {_mm(r['forward'][1])} | "
                          f"{_mm(r['reverse'][0])} | {_mm(r['reverse'][1])} | "
                          f"{_mm(r['cusp_max'])} | {'yes' if r['goal'] else 'NO'} | "
                          f"{_mm(r['goal_error'])} | {r['wrong_sign']} |", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
