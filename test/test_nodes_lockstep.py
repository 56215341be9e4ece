# SPDX-License-Identifier: Apache-2.0
"""Closed loop through ROS: simulator (lockstep), path_publisher and controller processes.

A lockstep run is deterministic, so it must reproduce the offline closed loop fed the same
path and noise seed to 1e-6 m, converge as the offline run does, and give the same command
sequence every time. "The same path" is the nav_msgs/Path the controller receives, built
here by the same conversion functions; the offline tracker is set up as the node sets up its
own: its ControlLoop, the path handed to it by the node's PathUpdates, answering each
odometry the simulator would publish.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
from ros_rig import (
    LOCKSTEP_DURATION,
    LOCKSTEP_RATE,
    PARAMS,
    run_lockstep,
    schema_values,
    study_start,
)

from mpc_tracker.analysis.evaluation import PathSample
from mpc_tracker.commands.run import track_reference, track_start
from mpc_tracker.control.control_loop import ControlLoop, Fix
from mpc_tracker.control.path_updates import ImmediateBuilds, PathUpdates
from mpc_tracker.control.tracking_step import TrackingStep
from mpc_tracker.control.vehicle_frame import antenna_frame_twist
from mpc_tracker.messages import MessageBuilder, path_arrays, rclpy_types, to_nanoseconds
from mpc_tracker.nodes.path_publisher import path_poses
from mpc_tracker.params import load_parameter_file, resolve
from mpc_tracker.sim.experiment import run_study, run_track
from mpc_tracker.sim.scenarios import STUDY_RUNS
from mpc_tracker.sim.simulation import Plant, PlantOptions, run_closed_loop

NOISE = {"plant_gps_noise_std": 0.01, "plant_heading_noise_std": 0.002, "plant_seed": 11}
@pytest.fixture(scope="module")
def study3_runs(domain_id, tmp_path_factory) -> dict[str, dict]:
    """Study run 3: noise-free, and twice with the same seeded GPS and heading noise."""
    path = {"scenario": "study3"}
    runs = {}
    for name, plant in (("clean", {}), ("noisy_a", NOISE), ("noisy_b", NOISE)):
        runs[name] = run_lockstep(domain_id, tmp_path_factory.mktemp(name),
                                  {**study_start("study3"), **plant}, path)
    return runs


def publisher_values(scenario: str) -> dict[str, Any]:
    return resolve({**load_parameter_file(PARAMS, "path_publisher"), "scenario": scenario})


class LoopController:
    """The controller node's ControlLoop as the offline loop's controller.

    Each measurement becomes the odometry the simulator would publish (stamped with the
    step's time, with the antenna twist of the plant's wheel-speed and yaw-rate sensors, which
    the estimator dead-reckons on), answered on the stamp's clock, as the node answers it under
    sim time.
    """

    def __init__(self, loop: ControlLoop, frame_id: str, plant: Plant) -> None:
        self.loop = loop
        self.settings = loop.settings
        self.frame_id = frame_id
        self.plant = plant

    def _twist(self) -> tuple[float, float, float]:
        speed, yaw_rate = (float(v) for v in self.plant.measure_twist())
        return antenna_frame_twist(speed, yaw_rate, self.settings.geometry)

    def step(self, time: float, state: np.ndarray) -> TrackingStep:
        fix = Fix(to_nanoseconds(time), self.frame_id, "gps_link", state, self._twist())
        decision = self.loop.receive_odometry(fix, fix.time)
        assert decision.step is not None, decision.message
        return decision.step


def offline_with_the_same_path(
    scenario: str, options: PlantOptions, start: np.ndarray, start_steering: float,
    start_motion: np.ndarray, duration: float,
) -> np.ndarray:
    """The offline loop, with the node's ControlLoop fed the path the controller receives."""
    values = schema_values()
    poses, times = path_poses(publisher_values(scenario))
    pose_stamps = None if times is None else [to_nanoseconds(t) for t in times]
    poses, stamps = path_arrays(MessageBuilder(rclpy_types).path(0, "map", poses, pose_stamps))
    loop = ControlLoop(values)
    updates: PathUpdates[PathSample] = PathUpdates(loop, ImmediateBuilds())
    updates.path_arrived(PathSample(0, "map", poses, stamps), False, values)
    answer = updates.take_ready(values, 0)  # as the node's path updates take it
    assert loop.tracker.reference is not None, [n.text for n in answer.notices]
    plant = Plant(loop.settings.geometry, start, options, initial_steering=start_steering,
                  initial_speed=float(start_motion[0]))
    controller = LoopController(loop, "map", plant)
    return run_closed_loop(controller, plant, duration).array("states")


def offline_study3(options: PlantOptions) -> np.ndarray:
    run = STUDY_RUNS["study3"]
    return offline_with_the_same_path("study3", options, np.array(run.initial_state),
                                      run.reference_input[1], np.array(run.reference_input),
                                      LOCKSTEP_DURATION)


def test_lockstep_runs_take_every_step_without_a_timeout(study3_runs):
    for run in study3_runs.values():
        assert len(run["log"]["time"]) == int(LOCKSTEP_DURATION * LOCKSTEP_RATE)
        np.testing.assert_allclose(np.diff(run["log"]["time"]), 1.0 / LOCKSTEP_RATE, atol=1e-9)
        assert "stopping for this step" not in run["simulator_log"]  # no step timed out


def test_lockstep_trajectory_matches_the_offline_loop_fed_the_same_path_and_seed(study3_runs):
    for name, options in (("clean", PlantOptions()),
                          ("noisy_a", PlantOptions(gps_noise_std=0.01, heading_noise_std=0.002,
                                                   seed=11))):
        offline = offline_study3(options)
        ros = study3_runs[name]["log"]["states"]
        assert ros.shape == offline.shape
        difference = np.abs(ros - offline)
        assert difference[:, :2].max() < 1e-6, (name, difference[:, :2].max())
        assert difference[:, 2].max() < 1e-6


def test_two_lockstep_runs_give_identical_command_sequences(study3_runs):
    a, b = study3_runs["noisy_a"]["log"], study3_runs["noisy_b"]["log"]
    np.testing.assert_array_equal(a["commands"], b["commands"])
    np.testing.assert_array_equal(a["measured"], b["measured"])
    assert not np.array_equal(a["measured"], a["states"])  # the noise was on


def test_lockstep_study3_converges_like_the_offline_run(study3_runs):
    offline = run_study("study3", schema_values())
    log = study3_runs["clean"]["log"]
    times = log["time"]
    reference = offline.reference.state_at(times)
    ros_errors = np.hypot(*(log["states"][:, :2] - reference[:, :2]).T)
    offline_errors = np.hypot(*(offline.log.array("states")[:, :2]
                                - offline.reference_states[:, :2]).T)
    assert ros_errors[0] == pytest.approx(np.sqrt(2.0))
    for after, limit in ((15.0, 0.05), (30.0, 0.005)):
        window = (times >= after) & (times <= 50.0)  # the published trajectory ends at 60 s
        assert ros_errors[window].max() < limit
        assert offline_errors[window].max() < limit
    commands = log["commands"]
    assert commands[:, 0].min() >= 0.0 and commands[:, 0].max() <= 2.0 + 1e-9
    assert np.abs(commands[:, 1]).max() <= np.radians(30.0) + 1e-9


FIGURE_EIGHT_DURATION = 70.0  # s: a lap at 2 m/s


@pytest.fixture(scope="module")
def figure_eight(domain_id, tmp_path_factory) -> dict:
    """A figure-eight run, started on the path at rest as the offline run_track starts."""
    values = schema_values()
    state, steering = track_start(track_reference("figure_eight", values), values["step_time"])
    simulator = {"initial_x": float(state[0]), "initial_y": float(state[1]),
                 "initial_yaw": float(state[2]), "initial_speed": 0.0,
                 "initial_steering": steering}
    run = run_lockstep(domain_id, tmp_path_factory.mktemp("figure_eight"),
                       simulator, {"scenario": "figure_eight"},
                       duration=FIGURE_EIGHT_DURATION)
    return {**run, "start": state, "steering": steering}


def test_lockstep_figure_eight_matches_the_offline_loop_fed_the_same_path(figure_eight):
    # At rest the odometry cannot tell the steering angle: the loop starts from [0, 0].
    offline = offline_with_the_same_path("figure_eight", PlantOptions(), figure_eight["start"],
                                         figure_eight["steering"],
                                         np.array([0.0, figure_eight["steering"]]),
                                         FIGURE_EIGHT_DURATION)
    ros = figure_eight["log"]["states"]
    assert ros.shape == offline.shape == (int(FIGURE_EIGHT_DURATION * LOCKSTEP_RATE), 3)
    assert np.abs(ros - offline).max() < 1e-6


def test_lockstep_figure_eight_tracks_like_the_offline_run(figure_eight):
    values = schema_values()
    offline = run_track("figure_eight", values, duration=FIGURE_EIGHT_DURATION)
    reference = track_reference("figure_eight", values)
    ros_errors = reference.cross_track_distance(figure_eight["log"]["states"][:, :2])
    ros_rms = float(np.sqrt(np.mean(ros_errors**2)))
    assert ros_errors.max() < 0.01
    assert offline.metrics["cross_track_max_m"] < 0.01
    assert ros_rms == pytest.approx(offline.metrics["cross_track_rms_m"], rel=0.25, abs=2e-4)
    # It went round: the antenna passed both lobes' far ends (x = +-20 m).
    x = figure_eight["log"]["states"][:, 0]
    assert x.max() > 19.0 and x.min() < -19.0
