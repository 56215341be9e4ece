# SPDX-License-Identifier: Apache-2.0
"""Starts and stops with a lagged speed loop (issue 19): where the car comes to rest.

CommonRoad's KS model of vehicle 2 with a speed loop of ``--speed-lags`` s and a 0.1 s
steering servo, the MPC told both (kinematic prediction model: the model KS is; ``--plant st``:
its ST model with the YAML's dynamic prediction model). One row per
track x speed x lag: the antenna's resting point against the path's end (along the end
tangent, + past it; the run goes on after the goal until the car stands), the speed error
(actual minus reference rear-axle speed) and the cross-track error during the ramp from rest
and the final braking, for the three-point turn the cusp stop errors (where the antenna was
when the next segment began, as docs/evaluation.md reports them, and where the car turned),
and when the goal was reached::

    PYTHONPATH=. python benchmarks/lag_stops.py         # every row, as a Markdown table
    PYTHONPATH=. python benchmarks/lag_stops.py --set acceleration_limit=2.0
    PYTHONPATH=. python benchmarks/lag_stops.py --plant st --tracks lane_change,s_curve
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path
from typing import Any

import numpy as np

from mpc_tracker.control.mpc import MpcSettings
from mpc_tracker.control.reference import PathReference, path_reference
from mpc_tracker.control.tracking_step import MpcTracker, TrackingStep
from mpc_tracker.params import load_parameter_file, resolve
from mpc_tracker.sim.experiment import track_values
from mpc_tracker.sim.manoeuvres import manoeuvre_metrics, scenario_poses
from mpc_tracker.sim.plants import plant_from_values
from mpc_tracker.sim.scenarios import track
from mpc_tracker.sim.simulation import SimulatedPlant, SimulationLog, run_closed_loop

CONFIG = Path(__file__).resolve().parents[1] / "config"
SETTLE_S = 5.0  # s the run goes on after the goal, at most, for the car to come to rest


def ks_values(speed_lag: float, extra: dict[str, Any], plant: str = "ks") -> dict[str, Any]:
    """Vehicle 2 on its KS plant with the lags, the controller told them.

    ``plant`` "st": its ST plant with the YAML's own (dynamic) prediction model.
    """
    model = {"prediction_model": "kinematic", "disturbance_time_constant": 0.0}
    return {**load_parameter_file(CONFIG / "vehicle_2.yaml", "controller"),
            "delay_compensation": 0.0,  # the plant has no delay: told so
            "plant_model": plant, **(model if plant == "ks" else {}),
            "plant_speed_time_constant": speed_lag, "speed_time_constant": speed_lag,
            "plant_steering_time_constant": 0.1, "steering_time_constant": 0.1, **extra}


def drive(reference: Any, values: dict[str, Any], start: np.ndarray, duration: float
          ) -> tuple[SimulationLog, float | None]:
    """Closed loop from rest until the car stands after the goal; (log, goal time)."""
    settings = MpcSettings.from_parameters(values)
    tracker = MpcTracker(settings, reference, delay_compensation=values["delay_compensation"],
                         measurement_filter_time=values["measurement_filter_time"],
                         use_measured_twist=values["use_measured_twist"])
    steering = float(reference.horizon(0.0, start, 1, settings.step_time).inputs[0, 1])
    tracker.start_from(np.array([0.0, steering]))
    plant: SimulatedPlant = plant_from_values(values, settings.geometry, start,
                                              initial_steering=steering)
    goal: list[float] = []

    def finished(step: TrackingStep) -> bool:
        if step.status == "reference_warning":
            return True
        if step.status == "goal_reached" and not goal:
            goal.append(step.time)
        speed = abs(float(plant.speed)) if goal else math.inf  # type: ignore[attr-defined]
        return bool(goal) and (speed < 1e-3 or step.time > goal[0] + SETTLE_S)

    log = run_closed_loop(tracker, plant, duration, until=finished)
    return log, goal[0] if goal else None


def _rms(values: np.ndarray) -> float:
    return float(np.sqrt(np.mean(values**2))) if values.size else math.nan


def phase_rows(reference: PathReference, log: SimulationLog, acceleration: float,
               step_time: float) -> dict[str, float]:
    """Speed and cross-track errors during the ramp from rest and the final braking."""
    driving = [k for k, step in enumerate(log.steps)
               if step.reference is not None and step.status not in ("goal_reached",)]
    ref_speed = np.array([log.steps[k].reference.inputs[0, 0] for k in driving])  # type: ignore[union-attr]
    applied = log.array("applied")[:, 0]
    # The reference's speed is its secant over the step: the actual speed at mid-step.
    actual = np.array([0.5 * ((0.0 if k == 0 else applied[k - 1]) + applied[k])
                       for k in driving])
    progress = np.array([log.steps[k].reference.progress_m for k in driving])  # type: ignore[union-attr]
    errors = reference.cross_track_distance(log.array("states")[driving, :2])
    # The ramp ends where the reference speed stops rising (a lagged ramp starts flat).
    rising = np.diff(ref_speed) > 0.01 * acceleration * step_time
    rising[0] = True
    ramp_end = int(np.argmin(rising)) + 1 if not rising.all() else len(driving)
    profile = reference.speed
    increases = np.flatnonzero(np.diff(profile) > 1e-9)
    brake_from = float(reference.path.s[increases[-1] + 1]) if increases.size else 0.0
    ramp = np.arange(len(driving)) < ramp_end
    brake = progress >= brake_from
    speed_error = actual - ref_speed
    return {
        "ramp_speed_rms": _rms(speed_error[ramp]), "ramp_speed_max": float(
            np.max(np.abs(speed_error[ramp]), initial=0.0)),
        "brake_speed_rms": _rms(speed_error[brake]), "brake_speed_max": float(
            np.max(np.abs(speed_error[brake]), initial=0.0)),
        "ramp_xte_rms": _rms(errors[ramp]), "brake_xte_rms": _rms(errors[brake]),
        "xte_rms": _rms(errors), "xte_max": float(np.max(errors, initial=0.0)),
    }


def track_row(name: str, speed: float, lag: float, extra: dict[str, Any],
              plant: str = "ks") -> dict[str, Any]:
    """One track at one speed and lag."""
    values = track_values(ks_values(lag, extra, plant), speed)
    path = track(name)
    reference = path_reference(path.poses, None, values, path.speeds)
    assert isinstance(reference, PathReference)
    start = np.array([*reference.path.xy[0], reference.heading.heading[0]])
    log, goal = drive(reference, values, start, 200.0)
    end = reference.states_along(np.array([reference.path.length]))[0]
    rest = log.array("states")[-1]
    along = float(np.dot(rest[:2] - end[:2], [math.cos(end[2]), math.sin(end[2])]))
    row = {"track": name, "speed": speed, "lag": lag, "goal_s": goal,
           "stop_along_m": along, "stop_m": float(np.hypot(*(rest[:2] - end[:2])))}
    row.update(phase_rows(reference, log, float(values["path_acceleration_limit"]),
                          float(values["step_time"])))
    return row


def turn_row(speed: float, lag: float, extra: dict[str, Any]) -> dict[str, Any]:
    """The three-point turn (allow_reversing) at one speed and lag."""
    # Vehicle 2 steers to 1.066 rad: too tight a turn for the 7 m road's manoeuvre.
    values = resolve({**track_values(ks_values(lag, {"steering_limit": 0.5236, **extra}),
                                     speed), "allow_reversing": True})
    poses = scenario_poses("three_point_turn", values)
    reference = path_reference(poses, None, values)
    start = reference.segments[0].states_along(np.array([0.0]))[0]
    log, goal = drive(reference, values, start, 200.0)
    metrics = manoeuvre_metrics(reference, log, poses, values)
    # Where the car turned: the first step after the switch whose speed has left the old
    # segment's direction (the switch comes at 0.05 m/s, and a lagged car rolls on).
    segment = np.array([-1 if step.reference is None else step.reference.progress.segment
                        for step in log.steps])
    speeds = np.concatenate(([0.0], log.array("applied")[:-1, 0]))
    states = log.array("states")
    turns = []
    for index, point in enumerate(reference.cusp_points()):
        switched = np.flatnonzero(segment > index)
        old = reference.directions[index]
        after = [k for k in range(int(switched[0]), len(speeds)) if old * speeds[k] <= 0.0]
        turns.append(float(np.hypot(*(states[after[0], :2] - point))) if after else math.nan)
    return {"track": "three_point_turn", "speed": speed, "lag": lag, "goal_s": goal,
            "stop_m": metrics["goal_position_error_m"],
            "cusps_m": metrics["cusp_stop_errors_m"], "turns_m": turns,
            "xte_rms": metrics["cross_track_rms_m"], "xte_max": metrics["cross_track_max_m"]}


def _mm(value: float | None) -> str:
    return "-" if value is None or not math.isfinite(value) else f"{1000 * value:.1f}"


def _s(value: float | None) -> str:
    return "never" if value is None else f"{value:.1f}"


def main() -> None:
    """Print the rows as a Markdown table."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tracks", default="lane_change,s_curve,three_point_turn")
    parser.add_argument("--speeds", default="2,5,8")
    parser.add_argument("--speed-lags", default="0.3,0.5")
    parser.add_argument("--plant", choices=("ks", "st"), default="ks",
                        help="ks (kinematic prediction model), or st (the YAML's dynamic one; "
                        "forward only: no three-point turn)")
    parser.add_argument("--set", action="append", default=[], metavar="NAME=YAML",
                        help="a parameter for the controller (e.g. lag_profile=false)")
    args = parser.parse_args()
    import yaml

    extra = {name: yaml.safe_load(text) for name, text in
             (item.split("=", 1) for item in args.set)}
    print("| track | m/s | speed lag s | stop at end mm (+ past) | ramp speed err rms / max mm/s "
          "| brake speed err rms / max mm/s | xte ramp / brake / all rms mm | xte max mm "
          "| cusp stops mm (at the switch; where it turned) | goal at s |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for name in args.tracks.split(","):
        for speed in (float(v) for v in args.speeds.split(",")):
            if name == "three_point_turn" and speed > 2.0:
                continue  # its legs are 4-5 m: it never drives faster than about 2 m/s
            for lag in (float(v) for v in args.speed_lags.split(",")):
                if name == "three_point_turn" and args.plant == "ks":
                    row = turn_row(speed, lag, extra)
                    cusps = (", ".join(_mm(c) for c in row["cusps_m"]) + "; "
                             + ", ".join(_mm(c) for c in row["turns_m"]))
                    print(f"| {name} | {speed:g} | {lag:g} | {_mm(row['stop_m'])} | - | - "
                          f"| - / - / {_mm(row['xte_rms'])} | {_mm(row['xte_max'])} "
                          f"| {cusps} | {_s(row['goal_s'])} |", flush=True)
                    continue
                if name == "three_point_turn":
                    continue
                row = track_row(name, speed, lag, extra, args.plant)
                print(f"| {name} | {speed:g} | {lag:g} | {_mm(row['stop_along_m'])} "
                      f"| {_mm(row['ramp_speed_rms'])} / {_mm(row['ramp_speed_max'])} "
                      f"| {_mm(row['brake_speed_rms'])} / {_mm(row['brake_speed_max'])} "
                      f"| {_mm(row['ramp_xte_rms'])} / {_mm(row['brake_xte_rms'])} / "
                      f"{_mm(row['xte_rms'])} | {_mm(row['xte_max'])} | - | {_s(row['goal_s'])} |",
                      flush=True)


if __name__ == "__main__":
    main()
