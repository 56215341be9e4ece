# SPDX-License-Identifier: Apache-2.0
"""A path re-sent at 1, 10 and 100 Hz over DDS drives like the path sent once (lockstep).

The path_publisher re-sends its path on the sim clock as a planner re-sends its plan; the
controller must neither restart the speed ramp nor lose steps to rebuilding it.
"""

from __future__ import annotations

import numpy as np
import pytest
from ros_rig import run_lockstep, schema_values

from mpc_tracker.commands.run import track_reference, track_start

TRACK = "lane_change"
DURATION = 20.0  # s of simulated time


@pytest.fixture(scope="module")
def runs(domain_id, tmp_path_factory) -> dict[float, dict]:
    values = schema_values()
    reference = track_reference(TRACK, values)
    (x, y, yaw), steering = track_start(reference, values["step_time"])
    simulator = {"initial_x": float(x), "initial_y": float(y), "initial_yaw": float(yaw),
                 "initial_steering": steering}
    results = {}
    for rate in (0.0, 1.0, 10.0, 100.0):
        run = run_lockstep(domain_id, tmp_path_factory.mktemp(f"resend_{rate:g}"), simulator,
                           {"scenario": TRACK, "republish_rate": rate}, duration=DURATION)
        states = run["log"]["states"]
        errors = reference.cross_track_distance(states[:, :2])
        results[rate] = {"mean_speed": float(np.mean(run["log"]["applied"][:, 0])),
                         "rms": float(np.sqrt(np.mean(errors**2))),
                         "controller_log": run["controller_log"]}
    return results


@pytest.mark.parametrize("rate", [1.0, 10.0, 100.0])
def test_a_path_re_sent_over_dds_drives_within_5_percent_of_the_single_path(runs, rate):
    single, replanned = runs[0.0], runs[rate]
    assert single["mean_speed"] > 1.0
    assert replanned["mean_speed"] == pytest.approx(single["mean_speed"], rel=0.05), (
        replanned["controller_log"][-3000:])
    assert replanned["rms"] <= 1.05 * single["rms"] + 1e-4
    # The same path again is not rebuilt: one "new path" line, however often it came.
    assert replanned["controller_log"].count("new path") == 1
