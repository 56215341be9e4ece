# SPDX-License-Identifier: Apache-2.0
"""``mpc-tracker simulate``: one offline closed-loop run, with metrics and a figure.

Scenarios are the study's runs (a timed reference robot, as the study tracked it), tracks
(a geometric path driven at a speed profile, by the MPC or a baseline controller) or
manoeuvres with cusps (``three_point_turn``, ``parallel_parking``, ``tight_parking``, driven
with ``allow_reversing``).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from mpc_tracker.analysis.plotting import plot_run
from mpc_tracker.commands.bag import write_simulate_bag
from mpc_tracker.commands.common import (
    CommandError,
    add_params_argument,
    load_values,
    output_directory,
    write_json,
    writing,
)
from mpc_tracker.control.model import VehicleGeometry
from mpc_tracker.control.reference import PathError
from mpc_tracker.params import ParameterError
from mpc_tracker.sim.experiment import CONTROLLERS, TrackRun, run_study, run_track, track_values
from mpc_tracker.sim.manoeuvres import MANOEUVRE_SCENARIOS, run_manoeuvre, scenario_poses
from mpc_tracker.sim.plants import plant_from_values
from mpc_tracker.sim.scenarios import STUDY_RUNS, TRACKS, is_track
from mpc_tracker.sim.simulation import PlantOptions


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``simulate`` subcommand."""
    parser = subparsers.add_parser("simulate", help="run one scenario offline")
    names = ", ".join([*sorted(STUDY_RUNS), *TRACKS, *MANOEUVRE_SCENARIOS, "file:PATH.csv"])
    parser.add_argument("--scenario", required=True, help=f"one of {names}")
    parser.add_argument("--model", choices=("exact", "study"), help="override the model")
    parser.add_argument("--controller", choices=CONTROLLERS, default="mpc",
                        help="who steers a track (default: mpc)")
    parser.add_argument("--speed", type=float,
                        help="path speed on a track (m/s); raises speed_limit to 1.2 x speed")
    parser.add_argument("--noise", type=float, default=0.0,
                        help="GPS noise, standard deviation per coordinate (m)")
    parser.add_argument("--delay", type=float, default=0.0,
                        help="actuation delay of the plant (s); the MPC compensates it")
    parser.add_argument("--seed", type=int, default=0, help="seed of the GPS noise")
    add_params_argument(parser)
    parser.add_argument("--duration", type=float, help="seconds to simulate")
    parser.add_argument("--out", type=Path, required=True, help="output directory")
    parser.set_defaults(func=simulate)


def plant_options(noise: float, delay: float, seed: int) -> PlantOptions:
    """Plant disturbances from the command line, checked."""
    if not noise >= 0.0:
        raise CommandError(f"--noise must be zero or positive, got {noise}")
    if not 0.0 <= delay <= 2.0:
        raise CommandError(f"--delay must be between 0 and 2 s, got {delay}")
    return PlantOptions(gps_noise_std=noise, actuation_delay=delay, seed=seed)


def check_plant(values: dict) -> None:
    """Fail in one line, before anything runs, for a plant the parameters cannot build.

    E.g. a CommonRoad ``vehicle`` whose wheelbase is not the parameters' ``wheelbase``.
    """
    try:
        plant_from_values(values, VehicleGeometry.from_parameters(values), np.zeros(3))
    except (ValueError, ParameterError) as error:
        raise CommandError(str(error)) from None


def output_for_bag(path: Path) -> Path:
    """The output directory, checked before the run: writable, and no other bag in ``bag``."""
    from mpc_tracker.bag.run_bag import written_by_simulate

    out = output_directory(path)
    if (out / "bag").exists() and not written_by_simulate(out / "bag"):
        raise CommandError(f"{out / 'bag'} exists already and is not a bag of simulate; "
                           "bags are never overwritten")
    return out


def simulate(args: argparse.Namespace) -> int:
    """Run, write metrics.json and figure.png, print a summary."""
    values = load_values(args.params)
    if args.model:
        values["model"] = args.model
    if args.duration is not None and not args.duration > 0.0:
        raise CommandError(f"--duration must be positive, got {args.duration}")
    check_plant(values)
    if args.scenario in STUDY_RUNS:
        return simulate_study(args, values)
    if is_track(args.scenario):
        return simulate_track(args, values)
    if args.scenario in MANOEUVRE_SCENARIOS:
        return simulate_manoeuvre(args, values)
    raise CommandError(
        f"unknown scenario {args.scenario!r}: expected one of "
        f"{', '.join([*sorted(STUDY_RUNS), *TRACKS, *MANOEUVRE_SCENARIOS])} or file:PATH.csv"
    )


def simulate_study(args: argparse.Namespace, values: dict) -> int:
    """One of the study's runs, as the study ran it (optionally with noise and delay)."""
    if args.controller != "mpc":
        raise CommandError("the study's runs track a timed reference: only --controller mpc")
    if args.speed is not None:
        raise CommandError("--speed applies to tracks; the study's runs fix their speed")
    options = None
    if args.noise or args.delay:
        options = plant_options(args.noise, args.delay, args.seed)
    out = output_for_bag(args.out)
    run = run_study(args.scenario, values, args.duration, options)
    write_json(out / "metrics.json", run.metrics)
    write_simulate_bag(out, run, values, options)
    log = run.log
    with writing(out / "figure.png"):
        plot_run(
            out / "figure.png",
            log.array("times"),
            log.array("states"),
            run.reference_states,
            log.array("commands"),
            title=f"{args.scenario}, model {values['model']}",
        )
    metrics = run.metrics
    settling = metrics["settling_time_s"]
    print(
        f"{args.scenario} ({values['model']} model): "
        f"position error rms {metrics['position_error_rms_m']:.4f} m, "
        f"final {metrics['position_error_final_m']:.2e} m, "
        f"settled {'never' if settling is None else f'at {settling:.1f} s'}, "
        f"{metrics['constraint_violations']} constraint violations, "
        f"{metrics['solver_failures']} solver failures, "
        f"step {metrics['solve_time_ms']['median']:.3f} ms median"
    )
    print(f"wrote {out / 'metrics.json'}, {out / 'figure.png'} and {out / 'bag'}")
    return 0


def simulate_track(args: argparse.Namespace, values: dict) -> int:
    """A track followed by the chosen controller; cross-track metrics."""
    if args.speed is not None and not args.speed > 0.0:
        raise CommandError(f"--speed must be positive, got {args.speed}")
    options = plant_options(args.noise, args.delay, args.seed)
    out = output_for_bag(args.out)
    try:
        run = run_track(args.scenario, values, args.controller, args.speed, options,
                        args.duration)
    except (PathError, ParameterError, ValueError) as error:  # run_track's documented errors
        raise CommandError(str(error)) from None
    write_json(out / "metrics.json", run.metrics)
    write_simulate_bag(out, run, values, options)
    with writing(out / "figure.png"):
        plot_track_run(out / "figure.png", run)
    metrics = run.metrics
    ending = "goal reached" if metrics["goal_reached"] else "goal NOT reached"
    if run.reference.end_warning:
        ending += f" ({run.reference.end_warning})"
    print(
        f"{args.scenario} at {run.speed:g} m/s, {args.controller}: "
        f"cross-track rms {metrics['cross_track_rms_m']:.4f} m, "
        f"max {metrics['cross_track_max_m']:.4f} m, {ending}, "
        f"{metrics['constraint_violations']} constraint violations, "
        f"{metrics['solver_failures']} solver failures"
    )
    print(f"wrote {out / 'metrics.json'}, {out / 'figure.png'} and {out / 'bag'}")
    return 0


def simulate_manoeuvre(args: argparse.Namespace, values: dict) -> int:
    """A manoeuvre with cusps (allow_reversing set): per-segment, cusp and goal metrics."""
    if args.speed is not None and not args.speed > 0.0:
        raise CommandError(f"--speed must be positive, got {args.speed}")
    options = plant_options(args.noise, args.delay, args.seed)
    values = {**values, "allow_reversing": True}
    if args.noise or args.delay:  # the plant's as run_track's: the MPC is told the delay
        values.update(plant_gps_noise_std=options.gps_noise_std,
                      plant_actuation_delay=options.actuation_delay,
                      plant_seed=options.seed, delay_compensation=options.actuation_delay)
    out = output_for_bag(args.out)
    try:
        values = track_values(values, args.speed)
        poses = scenario_poses(args.scenario, values)
        run = run_manoeuvre(poses, values, 120.0 if args.duration is None else args.duration,
                            controller=args.controller)
    except (PathError, ParameterError, ValueError) as error:
        raise CommandError(str(error)) from None
    write_json(out / "metrics.json", run.metrics)
    write_simulate_bag(out, run, run.values)
    metrics = run.metrics
    ending = "goal reached" if metrics["goal_reached"] else "goal NOT reached"
    if not metrics["goal_reached"] and run.log.steps:
        ending += f" ({run.log.steps[-1].message})"
    stop = metrics["cusp_stop_error_max_m"]
    heading = metrics["goal_heading_error_rad"]
    print(
        f"{args.scenario}, {args.controller}: cross-track rms "
        f"{metrics['cross_track_rms_m']:.4f} m, max {metrics['cross_track_max_m']:.4f} m, "
        f"{round(metrics['cusps_stopped'] * metrics['cusps'])}/{metrics['cusps']} cusps "
        f"stopped within {run.values['cusp_tolerance']:g} m (largest "
        f"{'-' if stop is None else f'{stop:.4f} m'}), {ending}, goal error "
        f"{metrics['goal_position_error_m']:.4f} m, "
        f"{'-' if heading is None else f'{heading:.4f} rad'}, "
        f"{metrics['constraint_violations']} constraint violations, "
        f"{metrics['solver_failures']} solver failures"
    )
    print(f"wrote {out / 'metrics.json'}, {out / 'plot.png'} and {out / 'bag'}")
    return 0


def plot_track_run(path: Path, run: TrackRun) -> Path:
    """The study-style figure against the path point the controller aimed at each step."""
    log = run.log
    progress = np.array([
        step.reference.progress_m if step.reference is not None else np.nan
        for step in log.steps
    ])
    progress = np.nan_to_num(progress, nan=0.0)
    aimed = run.reference.states_along(progress)
    return plot_run(
        path,
        log.array("times"),
        log.array("states"),
        aimed,
        log.array("commands"),
        title=(f"{run.track} at {run.speed:g} m/s, {run.controller}: cross-track rms "
               f"{run.metrics['cross_track_rms_m']:.4f} m"),
        reference_path_xy=run.reference.path.xy,
    )
