# SPDX-License-Identifier: Apache-2.0
"""How fast the controller is, measured in one run against its own solver and a cvxpy version.

Every measurement uses the same control problems: the steps of a closed-loop run of the
study's run 3 at each horizon, recorded once and replayed. For each horizon the benchmark
times the controller step (linearise, update, solve, extract) and, on the very QPs the
controller gave OSQP, a bare OSQP with the same settings (its own solve and update timers,
and the Python ``update`` + ``solve`` round trip). Passes of the two alternate, so a busy
machine slows both alike. At horizon 10 it also times the same MPC written with cvxpy and
rebuilt every step (benchmarks/cvxpy_baseline.py, when cvxpy is installed), pure pursuit
and the MPC tracker on a path (both with their reference query), and the whole offline
closed loop. At horizon 20 it times the MPC with the actuator states against the kinematic
MPC on the same problems, recorded from a closed loop of CommonRoad vehicle 2 on its ST
plant (servo, delay, GPS noise). No ROS here: the latency through the real nodes is
benchmarks/latency.py.
"""

from __future__ import annotations

import argparse
import importlib
import importlib.metadata
import importlib.util
import json
import os
import platform
import sys
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
import osqp

from mpc_tracker.control import tracking_step as tracker_module
from mpc_tracker.control.mpc import LtvMpc, MpcResult, MpcSettings
from mpc_tracker.control.qp_solver import QuadraticProgram
from mpc_tracker.sim.experiment import run_study
from mpc_tracker.sim.scenarios import STUDY_RUNS

SCENARIO = "study3"
HORIZONS = (10, 20, 50, 100)
COMPARISON_HORIZON = 10  # where cvxpy and pure pursuit are compared
PATH_TRACK = "circle"  # where pure pursuit is compared
CVXPY_BASELINE = Path(__file__).resolve().parent / "cvxpy_baseline.py"
# The MPC with actuator states against the kinematic MPC (the controller before them): the
# closed loop the problems are recorded from, as the ideal-actuator vehicle table of
# docs/evaluation.md runs it.
ACTUATED_HORIZON = 20
ACTUATED_VEHICLE = "2"  # config/vehicle_2.yaml: dynamic prediction, disturbance
# The actuators that table tells the MPC (the plant's are ideal): kept over the file's guess
# of a car not identified, so the rows time the same problems as before the file had one.
ACTUATED_CONSTANTS = {"speed_time_constant": 0.0, "steering_time_constant": 0.03,
                      "delay_compensation": 0.0}
ACTUATED_RUN = {"track": "lane_change", "speed": 8.0, "plant_model": "st", "noise": 0.02,
                "delay": 0.1, "lateral_acceleration_limit": 4.0}
# Each variant: the vehicle's parameters with these overrides (None: as the file has them).
# The first three without the car file's lateral-jerk weight: the MPCs the states were added to.
ACTUATED_VARIANTS = {
    "kinematic": {"prediction_model": "kinematic", "steering_time_constant": 0.0,
                  "disturbance_time_constant": 0.0, "lateral_jerk_weight": 0.0},
    "servo": {"prediction_model": "kinematic", "disturbance_time_constant": 0.0,
              "lateral_jerk_weight": 0.0},
    "speed_servo": {"prediction_model": "kinematic", "disturbance_time_constant": 0.0,
                    "speed_time_constant": 0.3, "lateral_jerk_weight": 0.0},
    "vehicle": {},
    # The same without the lateral-jerk weight: what writing P's numbers each step costs.
    "vehicle_without_lateral_jerk": {"lateral_jerk_weight": 0.0},
}

# Targets on this machine (medians): reported, never asserted in tests.
TARGETS = {
    "step_ms_horizon_10": ("<=", 0.2),
    "ratio_vs_osqp_solve": ("<=", 4.0),
    "ratio_vs_cvxpy": (">=", 100.0),
    "ratio_horizon_100_vs_10": ("<=", 10.0),
    "offline_realtime_factor": (">=", 100.0),
    "ratio_servo_vs_kinematic": ("<=", 1.5),
    "ratio_speed_servo_vs_kinematic": ("<=", 1.5),
}


@dataclass(frozen=True)
class BenchmarkOptions:
    """How much to measure."""

    horizons: tuple[int, ...] = HORIZONS
    duration: float = 60.0  # s of closed loop recorded per horizon
    passes: int = 8  # timed rounds over the recorded steps, after one warm-up pass
    cvxpy_steps: int = 120  # recorded steps (evenly spread) solved with cvxpy
    offline_runs: int = 3  # timed 60 s closed-loop runs
    actuated_duration: float = 20.0  # s of the ST closed loop recorded for the actuated rows

    @classmethod
    def quick(cls) -> BenchmarkOptions:
        """A smaller run that finishes well within a minute."""
        return cls(duration=20.0, passes=2, cvxpy_steps=20, offline_runs=1,
                   actuated_duration=6.0)


@dataclass(frozen=True)
class ControlProblem:
    """The input of one controller step, as it happened in a closed-loop run."""

    state: np.ndarray  # (3,) measured antenna state
    reference_states: np.ndarray  # (N+1, 3)
    reference_inputs: np.ndarray  # (N, 2)
    previous_command: np.ndarray | None
    elapsed: float | None  # s since the previous command
    disturbance: np.ndarray | None = None  # (2,) learnt disturbance (actuated model only)


def timing_stats(seconds: Sequence[float]) -> dict[str, float]:
    """Median, 90th and 99th percentile and maximum in milliseconds, and the sample count."""
    ms = 1e3 * np.asarray(seconds, dtype=float)
    if ms.size == 0:
        return {"median": float("nan"), "p90": float("nan"), "p99": float("nan"),
                "max": float("nan"), "count": 0}
    p50, p90, p99 = np.percentile(ms, [50, 90, 99])
    return {"median": float(p50), "p90": float(p90), "p99": float(p99),
            "max": float(ms.max()), "count": int(ms.size)}


def record_problems(
    values: Mapping[str, Any], horizon: int, duration: float
) -> tuple[MpcSettings, list[ControlProblem], np.ndarray]:
    """Run the scenario closed loop at ``horizon``; its steps' inputs and the commands given."""
    run = run_study(SCENARIO, dict(values, horizon_steps=horizon), duration)
    log = run.log
    start_command = np.array(STUDY_RUNS[SCENARIO].reference_input)  # as run_study starts
    problems = []
    for k, step in enumerate(log.steps):
        if step.mpc is None:  # the reference said not to drive: no controller step
            continue
        problems.append(
            ControlProblem(
                state=log.measured[k] if step.plan_state is None else step.plan_state,
                reference_states=step.reference.states,
                reference_inputs=step.reference.inputs,
                previous_command=start_command if k == 0 else log.commands[k - 1],
                elapsed=None if k == 0 else log.times[k] - log.times[k - 1],
            )
        )
    commands = np.array([log.commands[k] for k, s in enumerate(log.steps) if s.mpc is not None])
    return run.settings, problems, commands


def solve_problem(controller: LtvMpc, problem: ControlProblem) -> MpcResult:
    """One controller step on a recorded problem."""
    return controller.solve(
        problem.state,
        problem.reference_states,
        problem.reference_inputs,
        problem.previous_command,
        problem.elapsed,
        problem.disturbance,
    )


def controller_pass(
    settings: MpcSettings, problems: Sequence[ControlProblem], record: bool = False
) -> dict[str, Any]:
    """Time a fresh controller over the problems; optionally keep the QPs it gave OSQP."""
    controller = LtvMpc(settings)
    initial_qp = controller.current_qp()
    step_s, iterations, commands, qps = [], [], [], []
    clock = time.perf_counter
    for problem in problems:
        started = clock()
        result = solve_problem(controller, problem)
        step_s.append(clock() - started)
        iterations.append(result.iterations)
        if record:
            commands.append(result.command)
            qps.append(controller.current_qp())
    return {
        "step_s": step_s,
        "iterations": iterations,
        "commands": np.array(commands),
        "qps": qps,
        "initial_qp": initial_qp,
        "solver_options": controller.solver_options,
    }


def osqp_pass(
    initial_qp: QuadraticProgram, solver_options: Mapping[str, Any],
    qps: Sequence[QuadraticProgram],
) -> dict[str, list[float]]:
    """A bare OSQP, set up as the controller's, given the same QPs in the same order.

    Its warm starts and iterations are then the controller's; OSQP's timers give its own
    solve and update (refactorisation) times, the wall clock the Python round trip.
    """
    solver = osqp.OSQP()
    solver.setup(
        initial_qp.cost_matrix,
        initial_qp.linear_cost,
        initial_qp.constraint_matrix,
        initial_qp.lower,
        initial_qp.upper,
        **solver_options,
    )
    round_trip_s, solve_s, update_s, iterations = [], [], [], []
    clock = time.perf_counter
    for qp in qps:
        started = clock()
        solver.update(
            q=qp.linear_cost, l=qp.lower, u=qp.upper, Ax=qp.constraint_matrix.data
        )
        result = solver.solve(raise_error=False)
        round_trip_s.append(clock() - started)
        solve_s.append(result.info.solve_time)
        update_s.append(result.info.update_time)
        iterations.append(result.info.iter)
    return {"round_trip_s": round_trip_s, "solve_s": solve_s, "update_s": update_s,
            "iterations": iterations}


def measure_horizons(
    recordings: Mapping[int, tuple[MpcSettings, list[ControlProblem], np.ndarray]],
    passes: int,
    progress: Callable[[str], None] = lambda message: None,
) -> dict[str, dict[str, Any]]:
    """Controller and bare-OSQP timings at each recorded horizon.

    One untimed pass per horizon first (it also keeps the QPs for the bare OSQP); then
    ``passes`` rounds, each timing one controller pass and one bare-OSQP pass at every
    horizon, so a change of machine load during the run reaches all horizons and both
    measurements alike.
    """
    samples: dict[int, dict[str, Any]] = {}
    for horizon, (settings, problems, _) in recordings.items():
        recorded = controller_pass(settings, problems, record=True)
        osqp_pass(recorded["initial_qp"], recorded["solver_options"], recorded["qps"])
        samples[horizon] = {"recorded": recorded, "step_s": [], "round_trip_s": [],
                            "solve_s": [], "update_s": [], "iterations_match": True}
    for round_index in range(passes):
        progress(f"timing round {round_index + 1} of {passes} over horizons "
                 + ", ".join(str(h) for h in recordings))
        for horizon, (settings, problems, _) in recordings.items():
            sample, recorded = samples[horizon], samples[horizon]["recorded"]
            sample["step_s"] += controller_pass(settings, problems)["step_s"]
            replay = osqp_pass(recorded["initial_qp"], recorded["solver_options"],
                               recorded["qps"])
            for name in ("round_trip_s", "solve_s", "update_s"):
                sample[name] += replay[name]
            sample["iterations_match"] &= replay["iterations"] == recorded["iterations"]
    measured = {}
    for horizon, (_, problems, commands) in recordings.items():
        sample, recorded = samples[horizon], samples[horizon]["recorded"]
        measured[str(horizon)] = {
            "steps": len(problems),
            "step": timing_stats(sample["step_s"]),
            "osqp_solve": timing_stats(sample["solve_s"]),
            "osqp_update": timing_stats(sample["update_s"]),
            "osqp_round_trip": timing_stats(sample["round_trip_s"]),
            "iterations_median": float(np.median(recorded["iterations"])),
            "iterations_max": int(np.max(recorded["iterations"])),
            "bare_osqp_iterations_match": bool(sample["iterations_match"]),
            # The replayed steps give exactly the closed loop's commands.
            "replay_matches_closed_loop": bool(np.array_equal(recorded["commands"], commands)),
        }
    return measured


@contextmanager
def _recording_tracker_mpc() -> Iterator[list[ControlProblem]]:
    """While active, the trackers the offline runs build record their MPC's step inputs."""
    recorded: list[ControlProblem] = []

    def copy(values: np.ndarray | None) -> np.ndarray | None:
        return None if values is None else np.array(values, dtype=float)

    class RecordingMpc(LtvMpc):
        def solve(self, state: np.ndarray, reference_states: np.ndarray,
                  reference_inputs: np.ndarray, previous_command: np.ndarray | None = None,
                  elapsed_since_previous: float | None = None,
                  disturbance: np.ndarray | None = None,
                  speed_bounds: np.ndarray | None = None) -> MpcResult:
            # The recorded runs have no speed limit of the stack: no bounds to replay.
            assert speed_bounds is None, "a recorded bench run with a speed limit"
            recorded.append(ControlProblem(
                copy(state), copy(reference_states), copy(reference_inputs),
                copy(previous_command), elapsed_since_previous, copy(disturbance)))
            return super().solve(state, reference_states, reference_inputs, previous_command,
                                 elapsed_since_previous, disturbance)

    original = tracker_module.LtvMpc
    tracker_module.LtvMpc = RecordingMpc
    try:
        yield recorded
    finally:
        tracker_module.LtvMpc = original


def actuated_values(values: Mapping[str, Any]) -> dict[str, Any]:
    """``values`` with vehicle ACTUATED_VEHICLE's file and the recorded run's limit over them."""
    from mpc_tracker.commands.compare import vehicle_values
    from mpc_tracker.params import resolve

    run = ACTUATED_RUN
    merged = dict(values, plant_model=run["plant_model"],
                  lateral_acceleration_limit=run["lateral_acceleration_limit"],
                  horizon_steps=ACTUATED_HORIZON, **ACTUATED_CONSTANTS)
    return vehicle_values(resolve(merged), ACTUATED_VEHICLE, ACTUATED_CONSTANTS)


def record_vehicle_problems(
    values: Mapping[str, Any], duration: float
) -> tuple[dict[str, Any], list[ControlProblem], np.ndarray]:
    """The MPC's steps of ACTUATED_RUN on the ST plant, with the vehicle's full MPC.

    Returns the run's parameters, the problems (4-state plan states, disturbances) and the
    commands the closed loop applied.
    """
    from mpc_tracker.sim.experiment import run_track
    from mpc_tracker.sim.plants import plant_options_from

    run = ACTUATED_RUN
    vehicle = actuated_values(values)
    options = plant_options_from(vehicle, gps_noise_std=run["noise"],
                                 actuation_delay=run["delay"], seed=0)
    with _recording_tracker_mpc() as problems:
        track_run = run_track(run["track"], vehicle, "mpc", run["speed"], options, duration)
    commands = np.array([step.mpc.command for step in track_run.log.steps
                         if step.mpc is not None])
    return track_run.values, problems, commands


def variant_problems(
    settings: MpcSettings, problems: Sequence[ControlProblem]
) -> list[ControlProblem]:
    """The recorded problems as an MPC of ``settings`` takes them, as the tracker gives them.

    The kinematic MPC plans from the antenna state alone; one with a speed loop from the
    state and the speed it was told last (the recording has no speed state); the disturbance
    goes only to an MPC that learns one.
    """
    actuated = settings.actuated
    learns = actuated is not None and settings.disturbance_time_constant > 0.0

    def state(problem: ControlProblem) -> np.ndarray:
        if actuated is None:
            return problem.state[:3]
        if actuated.has_speed_state:
            told = (problem.reference_inputs[0] if problem.previous_command is None
                    else problem.previous_command)
            return np.append(problem.state[:4], told[0])
        return problem.state[:4]

    return [replace(p, state=state(p), disturbance=p.disturbance if learns else None)
            for p in problems]


def measure_actuated(
    values: Mapping[str, Any], duration: float, passes: int,
    progress: Callable[[str], None] = lambda message: None,
) -> dict[str, Any]:
    """The N = 20 step of the kinematic MPC, with the servo state, and the vehicle's full MPC.

    All three on the same problems (the full MPC's closed loop on the ST plant), after one
    untimed pass each; then ``passes`` rounds timing each once, so load changes reach all.
    """
    progress(f"actuated rows: recording {duration:g} s of {ACTUATED_RUN['track']} at "
             f"{ACTUATED_RUN['speed']:g} m/s on the ST plant of vehicle {ACTUATED_VEHICLE}")
    run_values, recorded, commands = record_vehicle_problems(values, duration)
    variant_values = {name: dict(run_values, **overrides)
                      for name, overrides in ACTUATED_VARIANTS.items()}
    settings = {name: MpcSettings.from_parameters(v) for name, v in variant_values.items()}
    problems = {name: variant_problems(settings[name], recorded) for name in ACTUATED_VARIANTS}
    samples = {name: {"step_s": [], "solve_s": []} for name in ACTUATED_VARIANTS}
    iterations, replay_matches = {}, False
    for name in ACTUATED_VARIANTS:
        controller = LtvMpc(settings[name])
        results = [solve_problem(controller, problem) for problem in problems[name]]
        iterations[name] = [result.iterations for result in results]
        if name == "vehicle":
            replay_matches = bool(np.array_equal([r.command for r in results], commands))
    clock = time.perf_counter
    for round_index in range(passes):
        progress(f"actuated rows: timing round {round_index + 1} of {passes}")
        for name in ACTUATED_VARIANTS:
            controller, sample = LtvMpc(settings[name]), samples[name]
            for problem in problems[name]:
                started = clock()
                result = solve_problem(controller, problem)
                sample["step_s"].append(clock() - started)
                sample["solve_s"].append(result.solve_time_s)
    variants = {
        name: {
            "state_size": int(problems[name][0].state.size) if problems[name] else None,
            **{key: variant_values[name][key] for key in (
                "prediction_model", "steering_time_constant", "speed_time_constant",
                "disturbance_time_constant", "lateral_jerk_weight")},
            "step": timing_stats(samples[name]["step_s"]),
            "osqp_run": timing_stats(samples[name]["solve_s"]),
            "iterations_median": float(np.median(iterations[name])),
        }
        for name in ACTUATED_VARIANTS
    }
    kinematic_step = variants["kinematic"]["step"]["median"]
    run = ACTUATED_RUN
    return {
        "measured": True,
        "note": (f"N={ACTUATED_HORIZON}, {len(recorded)} steps of {run['track']} at "
                 f"{run['speed']:g} m/s on the ST plant of vehicle {ACTUATED_VEHICLE} "
                 f"(noise {run['noise']:g} m, delay {run['delay']:g} s, lateral limit "
                 f"{run['lateral_acceleration_limit']:g} m/s^2)"),
        "horizon": ACTUATED_HORIZON,
        "steps": len(recorded),
        "variants": variants,
        "replay_matches_closed_loop": replay_matches,
        "ratio_servo_vs_kinematic": variants["servo"]["step"]["median"] / kinematic_step,
        "ratio_speed_servo_vs_kinematic": (variants["speed_servo"]["step"]["median"]
                                           / kinematic_step),
        "ratio_vehicle_vs_kinematic": variants["vehicle"]["step"]["median"] / kinematic_step,
        "ratio_lateral_jerk_vs_without": (
            variants["vehicle"]["step"]["median"]
            / variants["vehicle_without_lateral_jerk"]["step"]["median"]),
    }


def load_cvxpy_baseline() -> tuple[Callable[..., Any] | None, str]:
    """``cvxpy_step`` from benchmarks/cvxpy_baseline.py, or None and why it is not there."""
    try:
        import cvxpy
    except ImportError:
        return None, "cvxpy is not installed (pip install -r requirements-bench.txt)"
    if not CVXPY_BASELINE.is_file():
        return None, f"{CVXPY_BASELINE} not found (run from a source checkout)"
    name = "mpc_tracker_benchmarks_cvxpy_baseline"
    module = sys.modules.get(name)
    if module is None:
        spec = importlib.util.spec_from_file_location(name, CVXPY_BASELINE)
        module = importlib.util.module_from_spec(spec)
        sys.modules[name] = module  # its dataclasses look their module up there
        spec.loader.exec_module(module)
    return module.cvxpy_step, f"cvxpy {cvxpy.__version__}, problem rebuilt every step, OSQP"


def spread(count: int, total: int) -> np.ndarray:
    """``count`` indices spread evenly over ``range(total)``."""
    return np.unique(np.linspace(0, total - 1, min(count, total)).round().astype(int))


def measure_cvxpy(
    settings: MpcSettings,
    problems: Sequence[ControlProblem],
    commands: np.ndarray,
    count: int,
    chunks: int = 2,
) -> dict[str, Any]:
    """The cvxpy formulation on ``count`` of the recorded problems (after three untimed).

    The problems are solved in ``chunks``, each after a timed pass of our controller over all
    problems, so the ratio compares steps measured under the same machine load.
    """
    if settings.model != "exact":
        return {"measured": False, "note": "cvxpy rows skipped: it implements the exact model"}
    cvxpy_step, note = load_cvxpy_baseline()
    if cvxpy_step is None:
        return {"measured": False, "note": f"cvxpy rows skipped: {note}"}

    def step(problem: ControlProblem) -> Any:
        return cvxpy_step(settings, problem.state, problem.reference_states,
                          problem.reference_inputs, problem.previous_command, problem.elapsed)

    for problem in problems[:3]:
        step(problem)
    indices = spread(count, len(problems))
    results, controller_s = [], []
    for chunk in np.array_split(indices, max(1, chunks)):
        controller_s += controller_pass(settings, problems)["step_s"]
        results += [step(problems[i]) for i in chunk]
    differences = np.abs(np.array([r.command for r in results]) - commands[indices])
    return {
        "measured": True,
        "note": note,
        "controller_step": timing_stats(controller_s),
        "step": timing_stats([r.total_s for r in results]),
        "solver": timing_stats([r.solver_s for r in results]),
        "statuses": sorted({r.status for r in results}),
        "max_command_difference": float(differences.max()),
    }


def measure_pure_pursuit(
    values: Mapping[str, Any], passes: int, duration: float
) -> dict[str, Any]:
    """Pure pursuit's step, and the MPC tracker's, on the same path and states.

    Both include their query of the path reference (the MPC's at horizon 10); the states are
    those of a pure-pursuit closed-loop run around the circle track.
    """
    from mpc_tracker.control.tracking_step import MpcTracker
    from mpc_tracker.sim.baselines import PurePursuit
    from mpc_tracker.sim.experiment import run_track

    values = dict(values, horizon_steps=COMPARISON_HORIZON)
    run = run_track(PATH_TRACK, values, controller="pure_pursuit", duration=duration)
    settings = MpcSettings.from_parameters(run.values)
    samples = list(zip(run.log.times, run.log.measured, strict=True))
    start_command = np.array([0.0, run.log.applied[0][1]])
    step_s: dict[str, list[float]] = {"pure_pursuit": [], "mpc_tracker": []}
    clock = time.perf_counter
    for pass_index in range(passes + 1):  # the first pass warms up
        for name in step_s:
            tracker = (PurePursuit(settings, run.reference) if name == "pure_pursuit"
                       else MpcTracker(settings, run.reference))
            tracker.start_from(start_command)
            for sample_time, state in samples:
                started = clock()
                tracker.step(sample_time, state)
                if pass_index:
                    step_s[name].append(clock() - started)
    return {
        "measured": True,
        "note": f"{PATH_TRACK} track, {len(samples)} states, reference query included",
        "step": timing_stats(step_s["pure_pursuit"]),
        "mpc_tracker_step": timing_stats(step_s["mpc_tracker"]),
    }


def measure_offline(values: Mapping[str, Any], runs: int) -> dict[str, Any]:
    """Wall time of the whole offline closed loop (plant, tracker, metrics) of a 60 s run."""
    walls = []
    for _ in range(runs):
        started = time.perf_counter()
        run = run_study(SCENARIO, values)
        walls.append(time.perf_counter() - started)
    simulated = len(run.log.times) * run.settings.step_time
    wall = float(np.median(walls))
    return {"simulated_s": simulated, "wall_s": wall, "wall_s_all": walls,
            "realtime_factor": simulated / wall, "horizon": run.settings.horizon_steps}


def machine_description() -> dict[str, Any]:
    """What the numbers were measured on."""
    versions = {"python": platform.python_version()}
    for name in ("numpy", "scipy", "osqp", "cvxpy"):
        try:
            versions[name] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            versions[name] = None
    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return {
        "cpu": cpu,
        "cores": os.cpu_count(),
        "load_average": list(os.getloadavg()) if hasattr(os, "getloadavg") else None,
        "versions": versions,
        # Set on some machines for old OpenBLAS builds; it slows a current numpy.
        "openblas_env": {name: os.environ[name] for name in
                         ("OPENBLAS_CORETYPE", "OPENBLAS_L2_SIZE") if name in os.environ},
        "executable": sys.executable,
    }


def evaluate_targets(results: Mapping[str, Any]) -> dict[str, dict[str, Any]]:
    """Each target with its measured value and whether it is met (None: not measured)."""
    measured = {
        "step_ms_horizon_10": results["step_ms"].get(str(COMPARISON_HORIZON), {}).get("median"),
        "ratio_vs_osqp_solve": results["ratio_vs_osqp_solve"],
        "ratio_vs_cvxpy": results["ratio_vs_cvxpy"],
        "ratio_horizon_100_vs_10": results["ratio_horizon_100_vs_10"],
        "offline_realtime_factor": results["offline_realtime_factor"],
        "ratio_servo_vs_kinematic": results["ratio_servo_vs_kinematic"],
        "ratio_speed_servo_vs_kinematic": results["ratio_speed_servo_vs_kinematic"],
    }
    evaluated = {}
    for name, (relation, bound) in TARGETS.items():
        value = measured[name]
        met = None if value is None else (value <= bound if relation == "<=" else value >= bound)
        evaluated[name] = {"value": value, "target": f"{relation} {bound:g}", "met": met}
    return evaluated


def run_benchmark(
    values: Mapping[str, Any],
    options: BenchmarkOptions = BenchmarkOptions(),
    progress: Callable[[str], None] = lambda message: None,
) -> dict[str, Any]:
    """Measure everything; returns the JSON document (horizons as string keys)."""
    started = time.perf_counter()
    results: dict[str, Any] = {"machine": machine_description(), "options": {
        "horizons": list(options.horizons), "duration_s": options.duration,
        "passes": options.passes, "cvxpy_steps": options.cvxpy_steps,
        "offline_runs": options.offline_runs, "scenario": SCENARIO,
        "actuated_duration_s": options.actuated_duration}}
    recordings = {}
    for horizon in options.horizons:
        progress(f"horizon {horizon}: recording {options.duration:g} s of closed loop")
        recordings[horizon] = record_problems(values, horizon, options.duration)
    per_horizon = measure_horizons(recordings, options.passes, progress)
    comparison = recordings.get(COMPARISON_HORIZON)
    results["horizons"] = per_horizon
    results["step_ms"] = {h: {k: m["step"][k] for k in ("median", "p90", "p99", "max")}
                          for h, m in per_horizon.items()}
    results["osqp_solve_ms"] = {h: m["osqp_solve"]["median"] for h, m in per_horizon.items()}
    results["osqp_update_ms"] = {h: m["osqp_update"]["median"] for h, m in per_horizon.items()}
    results["osqp_round_trip_ms"] = {h: m["osqp_round_trip"]["median"]
                                     for h, m in per_horizon.items()}

    if comparison is None:
        note = f"horizon {COMPARISON_HORIZON} not benchmarked"
        results["cvxpy"] = {"measured": False, "note": f"cvxpy rows skipped: {note}"}
        results["pure_pursuit"] = {"measured": False, "note": f"pure pursuit skipped: {note}"}
    else:
        settings, problems, commands = comparison
        progress(f"cvxpy formulation: {min(options.cvxpy_steps, len(problems))} steps")
        results["cvxpy"] = measure_cvxpy(settings, problems, commands, options.cvxpy_steps,
                                         options.passes)
        progress(f"pure pursuit and the MPC tracker on the {PATH_TRACK} track")
        results["pure_pursuit"] = measure_pure_pursuit(values, options.passes, options.duration)
    cvxpy = results["cvxpy"]
    results["cvxpy_step_ms"] = cvxpy["step"]["median"] if cvxpy["measured"] else None
    results["cvxpy_solver_ms"] = cvxpy["solver"]["median"] if cvxpy["measured"] else None
    pursuit = results["pure_pursuit"]
    results["pure_pursuit_step_ms"] = pursuit["step"]["median"] if pursuit["measured"] else None
    results["mpc_tracker_path_step_ms"] = (
        pursuit["mpc_tracker_step"]["median"] if pursuit["measured"] else None
    )

    results["actuated"] = measure_actuated(values, options.actuated_duration, options.passes,
                                           progress)
    for name in ("ratio_servo_vs_kinematic", "ratio_speed_servo_vs_kinematic",
                 "ratio_vehicle_vs_kinematic"):
        results[name] = results["actuated"][name]

    progress(f"offline closed loop: {options.offline_runs} x 60 s of {SCENARIO}")
    results["offline"] = measure_offline(values, options.offline_runs)
    results["offline_realtime_factor"] = results["offline"]["realtime_factor"]

    reference = per_horizon.get(str(COMPARISON_HORIZON))
    step_10 = None if reference is None else reference["step"]["median"]
    results["ratio_vs_osqp_solve"] = (
        None if reference is None else step_10 / reference["osqp_solve"]["median"]
    )
    results["ratio_vs_osqp_update_and_solve"] = (
        None if reference is None else step_10 / (
            reference["osqp_solve"]["median"] + reference["osqp_update"]["median"])
    )
    # Against our steps timed between the cvxpy chunks (same load as the cvxpy steps).
    results["ratio_vs_cvxpy"] = (
        results["cvxpy_step_ms"] / cvxpy["controller_step"]["median"] if cvxpy["measured"]
        else None
    )
    longest = per_horizon.get("100")
    results["ratio_horizon_100_vs_10"] = (
        None if longest is None or step_10 is None else longest["step"]["median"] / step_10
    )
    results["targets"] = evaluate_targets(results)
    results["benchmark_wall_s"] = time.perf_counter() - started
    return results


def format_report(results: Mapping[str, Any]) -> str:
    """The table (median, p90, p99, max in ms) and the ratios against the targets."""
    machine = results["machine"]
    load = machine["load_average"]
    lines = [f"{machine['cpu']}, {machine['cores']} cores"
             + ("" if load is None else f", load average {load[0]:.2f} at the start"),
             f"{'measurement (ms)':<44}{'median':>9}{'p90':>9}{'p99':>9}{'max':>9}"]

    def row(label: str, stats: Mapping[str, float]) -> None:
        lines.append(f"{label:<44}" + "".join(
            f"{stats[key]:>9.4f}" for key in ("median", "p90", "p99", "max")))

    for horizon, measured in results["horizons"].items():
        row(f"controller step, N={horizon}", measured["step"])
        row(f"  OSQP solve (own timer), N={horizon}", measured["osqp_solve"])
        row(f"  OSQP update, refactorisation, N={horizon}", measured["osqp_update"])
        row(f"  Python update+solve round trip, N={horizon}", measured["osqp_round_trip"])
    cvxpy = results["cvxpy"]
    if cvxpy["measured"]:
        row(f"cvxpy formulation step, N={COMPARISON_HORIZON}", cvxpy["step"])
        row(f"  cvxpy's solver time, N={COMPARISON_HORIZON}", cvxpy["solver"])
        row(f"  controller step between its chunks, N={COMPARISON_HORIZON}",
            cvxpy["controller_step"])
    pursuit = results["pure_pursuit"]
    if pursuit["measured"]:
        row(f"pure pursuit step, {PATH_TRACK} track", pursuit["step"])
        row(f"  MPC tracker step (N={COMPARISON_HORIZON}), same states",
            pursuit["mpc_tracker_step"])
    actuated = results["actuated"]
    labels = {"kinematic": "kinematic MPC", "servo": "with servo state",
              "speed_servo": "with speed and servo states",
              "vehicle": f"vehicle {ACTUATED_VEHICLE}: dynamic+servo+dist."}
    for name, label in labels.items():
        row(f"step N={actuated['horizon']}, {label}", actuated["variants"][name]["step"])
    offline = results["offline"]
    lines.append("")
    for note in (cvxpy, pursuit):
        if not note["measured"]:
            lines.append(note["note"])
    if cvxpy["measured"]:
        lines.append(f"cvxpy vs controller commands: max difference "
                     f"{cvxpy['max_command_difference']:.1e} ({cvxpy['note']})")
    iterations = ", ".join(f"N={h}: {m['iterations_median']:g}"
                           for h, m in results["horizons"].items())
    lines.append(f"OSQP iterations (median): {iterations}")
    lines.append(f"offline closed loop: {offline['simulated_s']:g} s of {SCENARIO} "
                 f"(N={offline['horizon']}) in {offline['wall_s']:.3f} s wall")
    iterations = ", ".join(f"{name} {v['iterations_median']:g}"
                           for name, v in actuated["variants"].items())
    lines.append(f"actuated rows: {actuated['note']}; OSQP iterations (median): {iterations}; "
                 f"vehicle / kinematic step {actuated['ratio_vehicle_vs_kinematic']:.2f}; "
                 f"vehicle / without its lateral-jerk weight "
                 f"{actuated['ratio_lateral_jerk_vs_without']:.2f}")
    lines.append("")
    lines.append(f"{'ratio / target':<44}{'value':>9}  {'target':<10}met")
    for name, target in results["targets"].items():
        value = "n/a" if target["value"] is None else f"{target['value']:.2f}"
        met = {True: "yes", False: "NO", None: "-"}[target["met"]]
        lines.append(f"{name:<44}{value:>9}  {target['target']:<10}{met}")
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    """``python benchmarks/speed.py [--quick] [--json FILE] [--params FILE]``."""
    from mpc_tracker.commands.common import CommandError, load_values

    parser = argparse.ArgumentParser(
        prog="benchmarks/speed.py",
        description="time the controller step, OSQP alone, the cvxpy formulation, the offline loop")
    parser.add_argument("--json", type=Path, help="write the results to this JSON file")
    parser.add_argument("--quick", action="store_true",
                        help="fewer steps and passes (well within a minute)")
    parser.add_argument("--params", type=Path, help="ROS 2 parameter YAML file")
    args = parser.parse_args(argv)
    try:
        values = load_values(args.params)
        if args.json is not None:
            if args.json.is_dir():
                raise CommandError(f"--json {args.json} is a directory; give a file name")
            args.json.parent.mkdir(parents=True, exist_ok=True)
    except (CommandError, OSError) as error:
        print(f"{parser.prog}: error: {error}", file=sys.stderr)
        return 2
    options = BenchmarkOptions.quick() if args.quick else BenchmarkOptions()

    def progress(message: str) -> None:
        print(f"bench: {message}", file=sys.stderr, flush=True)

    results = run_benchmark(values, options, progress)
    print(format_report(results))
    if args.json is not None:
        args.json.write_text(json.dumps(results, indent=2, sort_keys=True) + "\n")
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
