# SPDX-License-Identifier: Apache-2.0
"""The sweep that tunes the baselines: a small grid of gains per vehicle, best mean RMS.

Each candidate runs every track x speed of the sweep on the vehicle's plant with the
disturbances of the comparison; its score is the mean cross-track RMS of the antenna (m),
a run that misses its goal counting as 1 m. ``python -m mpc_tracker.sim.tuning --out DIR``
writes ``DIR/sweep.json`` (every candidate's runs) and ``DIR/baselines.yaml`` (the best
gains per vehicle and controller, the format of ``config/baselines.yaml``).

``--family FILE`` sweeps the same grids over a plant family instead (:mod:`mpc_tracker.sim.family`,
``config/plant_family.yaml``): each candidate runs on ``--family-size`` sampled plants of the
vehicle, drawn at ``--seed`` (default 1; ``compare`` measures at seed 0, other plants), on the
family's tracks and speeds (or ``--speeds``); the best gains per vehicle go to ``baselines.yaml``
as ``family_vehicle_N``, the one set ``compare --plant-family`` gives every sample of that
vehicle.

``--mpc`` sweeps the MPC's estimator settings instead (:data:`MPC_GRID`) on a few rows
(:data:`MPC_ROWS`) at a noise seed that is not the comparison's, and writes
``DIR/mpc_sweep.json``: how ``config/vehicle_N.yaml`` was chosen (docs/evaluation.md,
"Vehicle table: ideal actuators").
"""

from __future__ import annotations

import argparse
import itertools
import json
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import yaml

from mpc_tracker.params import SCHEMA_BY_NAME, load_parameter_file, resolve
from mpc_tracker.sim.experiment import run_track
from mpc_tracker.sim.family import PlantFamily, load_family, sample_family
from mpc_tracker.sim.plants import plant_options_from

GRIDS: dict[str, dict[str, tuple[float, ...]]] = {
    "pure_pursuit": {"lookahead_time": (0.25, 0.5, 1.0, 1.5),
                     "min_lookahead": (1.5, 3.0, 5.0, 8.0), "max_lookahead": (20.0,)},
    "stanley": {"gain": (0.25, 0.5, 1.0, 2.0, 4.0, 8.0), "softening": (0.5, 2.0)},
}
TRACKS = ("lane_change", "s_curve", "circle")
SPEEDS = (4.0, 8.0, 12.0)
MISSED_GOAL_RMS = 1.0  # m, the score of a run that does not reach its goal
MPC_GRID: dict[str, tuple[float, ...]] = {
    "disturbance_time_constant": (1.0, 2.0, 4.0), "measurement_filter_time": (0.3, 0.6, 1.0)}
MPC_ROWS = (("lane_change", 4.0), ("lane_change", 12.0), ("s_curve", 8.0), ("circle", 8.0))
MPC_SEED = 1  # the MPC is tuned at this noise seed; compare's table is at seed 0


def candidates(controller: str) -> list[dict[str, float]]:
    """Every combination of the controller's grid."""
    grid = GRIDS[controller]
    return [dict(zip(grid, combination, strict=True))
            for combination in itertools.product(*grid.values())]


def sweep_values(vehicle: int | None, plant: str, lateral_acceleration: float
                 ) -> dict[str, Any]:
    """Parameters of a sweep: the vehicle's file (``None``: the defaults) and the plant."""
    overrides: dict[str, Any] = {}
    if vehicle is not None:
        config = Path(__file__).resolve().parents[2] / "config" / f"vehicle_{vehicle}.yaml"
        overrides = {k: v for k, v in load_parameter_file(config, "controller").items()
                     if k in SCHEMA_BY_NAME}
    overrides.update(plant_model=plant, lateral_acceleration_limit=lateral_acceleration)
    return resolve(overrides)


def score(controller: str, gains: Mapping[str, float], values: Mapping[str, Any],
          noise: float, delay: float, tracks: Sequence[str], speeds: Sequence[float]
          ) -> tuple[float, list[dict[str, Any]]]:
    """Mean cross-track RMS (m) of ``gains`` over tracks x speeds, and the runs' metrics."""
    options = plant_options_from(values, gps_noise_std=noise, actuation_delay=delay)
    runs = []
    for track in tracks:
        for speed in speeds:
            metrics = run_track(track, values, controller, speed, options,
                                baseline_gains=gains).metrics
            runs.append({key: metrics[key] for key in
                         ("track", "speed", "cross_track_rms_m", "cross_track_max_m",
                          "goal_reached")})
    scores = [run["cross_track_rms_m"] if run["goal_reached"] else MISSED_GOAL_RMS
              for run in runs]
    return sum(scores) / len(scores), runs


def family_score(controller: str, gains: Mapping[str, float], family: PlantFamily,
                 vehicle: int, size: int, seed: int, rows: Sequence[tuple[str, float]]
                 ) -> tuple[float, list[dict[str, Any]]]:
    """Mean cross-track RMS (m) of ``gains`` over ``size`` sampled plants of ``vehicle`` x rows.

    Each sample runs with its own plant (lags, delay, car, noise and its seed) under the
    vehicle's YAML and the family's parameters, as ``compare --plant-family`` runs it.
    """
    shipped = family_values(family, vehicle)
    runs = []
    for sample in sample_family(family, [vehicle], size, seed):
        values = resolve(sample.values(shipped))
        options = plant_options_from(values)
        for track, speed in rows:
            metrics = run_track(track, values, controller, speed, options,
                                compensate_delay=False, baseline_gains=gains).metrics
            runs.append({"plant_sample": sample.index, "plant": sample.model,
                         **{key: metrics[key] for key in
                            ("track", "speed", "cross_track_rms_m", "cross_track_max_m",
                             "goal_reached")}})
    scores = [run["cross_track_rms_m"] if run["goal_reached"] else MISSED_GOAL_RMS
              for run in runs]
    return sum(scores) / len(scores), runs


def family_values(family: PlantFamily, vehicle: int) -> dict[str, Any]:
    """The family's parameters under vehicle ``vehicle``'s YAML (as compare applies them)."""
    config = Path(__file__).resolve().parents[2] / "config" / f"vehicle_{vehicle}.yaml"
    overrides = {k: v for k, v in load_parameter_file(config, "controller").items()
                 if k in SCHEMA_BY_NAME}
    return resolve({**family.params, **overrides})


def mpc_sweep(values: Mapping[str, Any], noise: float, delay: float, seed: int,
              rows: Sequence[tuple[str, float]] = MPC_ROWS) -> list[dict[str, Any]]:
    """Mean MPC cross-track RMS (m) of every :data:`MPC_GRID` candidate over ``rows``."""
    results = []
    for combination in itertools.product(*MPC_GRID.values()):
        candidate = dict(zip(MPC_GRID, combination, strict=True))
        run_values = resolve({**values, **candidate})
        options = plant_options_from(run_values, gps_noise_std=noise, actuation_delay=delay,
                                     seed=seed)
        runs = []
        for track, speed in rows:
            metrics = run_track(track, run_values, "mpc", speed, options).metrics
            runs.append({key: metrics[key] for key in
                         ("track", "speed", "cross_track_rms_m", "cross_track_max_m",
                          "goal_reached")})
        scores = [run["cross_track_rms_m"] if run["goal_reached"] else MISSED_GOAL_RMS
                  for run in runs]
        results.append({"settings": candidate, "mean_rms_m": sum(scores) / len(scores),
                        "runs": runs})
    return results


def main(argv: Sequence[str] | None = None) -> int:
    """Sweep the grids for each vehicle; write sweep.json and baselines.yaml."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--vehicles", default="1,2,3",
                        help="comma-separated CommonRoad vehicles, or 'default'")
    parser.add_argument("--plant", default="st")
    parser.add_argument("--noise", type=float, default=0.02)
    parser.add_argument("--delay", type=float, default=0.1)
    parser.add_argument("--lateral-acceleration", type=float, default=4.0)
    parser.add_argument("--speeds", help="comma-separated speeds (default: "
                        f"{','.join(f'{s:g}' for s in SPEEDS)}; with --family the family's)")
    parser.add_argument("--reuse", type=Path, action="append", default=[],
                        help="sweep.json of an earlier sweep whose candidates are not rerun")
    parser.add_argument("--mpc", action="store_true",
                        help="sweep the MPC's estimator settings (MPC_GRID on MPC_ROWS) instead")
    parser.add_argument("--seed", type=int, default=MPC_SEED,
                        help="noise seed of --mpc; sampling seed of --family")
    parser.add_argument("--family", type=Path,
                        help="sweep over this plant family's samples (family_vehicle_N gains)")
    parser.add_argument("--family-size", type=int, default=4,
                        help="samples per vehicle of --family")
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args(argv)
    if args.mpc:
        return _main_mpc(args)
    if args.family is not None:
        return _main_family(args)
    speeds = [float(s) for s in args.speeds.split(",")] if args.speeds else list(SPEEDS)
    scorers = {}
    for name in args.vehicles.split(","):
        vehicle = None if name == "default" else int(name)
        values = sweep_values(vehicle, args.plant, args.lateral_acceleration)
        scorers["default" if vehicle is None else f"vehicle_{vehicle}"] = (
            lambda controller, gains, values=values: score(
                controller, gains, values, args.noise, args.delay, TRACKS, speeds))
    _sweep(args, scorers, {})
    return 0


def _main_family(args: argparse.Namespace) -> int:
    """``--family``: every baseline candidate on sampled plants of each vehicle."""
    family = load_family(args.family)
    speeds = [float(s) for s in args.speeds.split(",")] if args.speeds else None
    rows = [(track, speed) for track, track_speeds in family.tracks.items()
            for speed in (speeds or track_speeds)]
    scorers = {
        f"family_vehicle_{vehicle}": (
            lambda controller, gains, vehicle=vehicle: family_score(
                controller, gains, family, vehicle, args.family_size, args.seed, rows))
        for vehicle in (int(v) for v in args.vehicles.split(","))
    }
    _sweep(args, scorers, {"family": str(args.family), "family_size": args.family_size,
                           "seed": args.seed})
    return 0


def _sweep(args: argparse.Namespace,
           scorers: dict[str, Callable[[str, dict[str, float]], tuple[float, Any]]],
           noted: dict[str, Any]) -> None:
    """Every candidate of every grid for each key of ``scorers``; the best to baselines.yaml.

    ``scorers[key](controller, gains)`` gives (mean RMS, runs); candidates of ``--reuse``
    files are not scored again. ``noted`` goes into each sweep.json entry.
    """
    earlier = {(entry["vehicle"], entry["controller"], json.dumps(entry["gains"], sort_keys=True)):
               entry for path in args.reuse for entry in json.loads(path.read_text())}
    args.out.mkdir(parents=True, exist_ok=True)
    sweep: list[dict[str, Any]] = []
    best: dict[str, dict[str, dict[str, float]]] = {name: {} for name in GRIDS}
    for key, scorer in scorers.items():
        for controller in GRIDS:
            results = []
            for gains in candidates(controller):
                known = earlier.get((key, controller, json.dumps(gains, sort_keys=True)))
                if known is not None:
                    mean, runs = known["mean_rms_m"], known["runs"]
                else:
                    mean, runs = scorer(controller, gains)
                results.append((mean, gains))
                sweep.append({"vehicle": key, "controller": controller, "gains": gains,
                              "mean_rms_m": mean, **noted, "runs": runs})
                print(f"{key} {controller} {gains}: mean rms {mean:.4f} m", flush=True)
            best[controller][key] = min(results, key=lambda item: item[0])[1]
    (args.out / "sweep.json").write_text(json.dumps(sweep, indent=2) + "\n")
    (args.out / "baselines.yaml").write_text(yaml.safe_dump(best, sort_keys=True))


def _main_mpc(args: argparse.Namespace) -> int:
    """``--mpc``: the estimator sweep of each vehicle, to ``mpc_sweep.json``."""
    args.out.mkdir(parents=True, exist_ok=True)
    sweep = []
    for name in args.vehicles.split(","):
        vehicle = None if name == "default" else int(name)
        values = sweep_values(vehicle, args.plant, args.lateral_acceleration)
        for entry in mpc_sweep(values, args.noise, args.delay, args.seed):
            sweep.append({"vehicle": name, "seed": args.seed, **entry})
            print(f"vehicle {name} {entry['settings']}: mean rms {entry['mean_rms_m']:.4f} m",
                  flush=True)
    (args.out / "mpc_sweep.json").write_text(json.dumps(sweep, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
