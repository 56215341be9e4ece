# SPDX-License-Identifier: Apache-2.0
"""Cross-track error driving forward and in reverse along paths with cusps (issue 21).

One row per manoeuvre x plant x reverse speed x MPC variant: RMS and max distance (m) of the
true antenna point to the tracked segment, over the forward and over the reverse segments,
the largest distance from a cusp when the next segment began, and the goal. The antenna
ahead of the rear axle trails when reversing (its zero dynamics are unstable: the
non-minimum-phase side), so the horizon and weights are varied::

    python benchmarks/reversing.py            # every row, as a Markdown table
    python benchmarks/reversing.py --quick    # the kinematic plant only
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path
from typing import Any

import numpy as np

from mpc_tracker.control.model import VehicleGeometry
from mpc_tracker.params import load_parameter_file
from mpc_tracker.sim.baselines import load_tuned, tuned_gains
from mpc_tracker.sim.manoeuvres import MANOEUVRES, manoeuvre_poses, run_manoeuvre

CONFIG = Path(__file__).resolve().parents[1] / "config"
# CommonRoad KS of vehicle 2 with its YAML (as shipped: the dynamic prediction model), a
# 0.3 s speed loop and 0.1 s servo (told), 2 cm GPS noise; and the same with the kinematic
# prediction model, the model KS is (no tyre slip). CommonRoad's ST and MB diverge when
# v < 0 (their tyre slip angle -u / v), so no plant with slip can drive these backwards.
KS_V2 = {**load_parameter_file(CONFIG / "vehicle_2.yaml", "controller"),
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


def _mm(value: float) -> str:
    return "-" if not np.isfinite(value) else f"{1e3 * value:.1f}"


def main(argv: list[str] | None = None) -> int:
    """Print every row as a Markdown table."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="the kinematic plant only")
    args = parser.parse_args(argv)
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
