# SPDX-License-Identifier: Apache-2.0
"""replay-check reproduces a realtime run exactly, from the controller's step records.

In realtime the recorder's receive order is not the controller's (the path was used a few
odometries later than the bag says, best-effort odometry can be dropped): replay-check of a
realtime bag failed by 0.2 m/s. The controller records what each step decided on; replayed
from those records the commands agree to 1e-9, whatever the bag lacks of the odometry.
"""

from __future__ import annotations

import dataclasses
import os
import subprocess
import sys
from pathlib import Path

import pytest
from bag_helpers import copy_bag
from ros_processes import acquire_domain_id, ros_environment

from mpc_tracker.analysis.evaluation import load_run
from mpc_tracker.analysis.replay_check import replay_check
from mpc_tracker.cli import main
from mpc_tracker.params import resolve

TOLERANCE = 1e-9


@pytest.fixture(scope="module")
def realtime_bag(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("realtime")
    lease = acquire_domain_id()
    try:
        env = {**os.environ, **ros_environment(lease.domain_id)}
        result = subprocess.run(
            [sys.executable, "-m", "mpc_tracker", "run", "--scenario", "lane_change",
             "--mode", "realtime", "--duration", "6", "--out", str(out)],
            env=env, capture_output=True, text=True, timeout=180)
    finally:
        lease.release()
    assert result.returncode == 0, result.stdout + result.stderr
    return out / "bag"


def values_of(run) -> dict:
    return resolve(run.parameters())


def test_a_realtime_run_replays_to_1e_9_from_its_step_records(realtime_bag):
    run = load_run(realtime_bag)
    assert run.step_records, "the controller's ~/steps records are in the bag"
    result = replay_check(run, values_of(run), TOLERANCE)
    # 6 s at 50 Hz; the first second or two pass before the controller has the path.
    assert result.compared >= 100, result.compared
    assert result.passed, (result.speed.describe("m/s"), result.steering.describe("rad"))


def test_odometry_the_bag_lacks_does_not_matter(realtime_bag):
    run = load_run(realtime_bag)
    thinned = dataclasses.replace(run, odometry=run.odometry[::3])
    result = replay_check(thinned, values_of(run), TOLERANCE)
    assert result.passed and result.compared == replay_check(run, values_of(run),
                                                               TOLERANCE).compared


def test_without_step_records_odometry_the_bag_lacks_gives_other_commands(realtime_bag):
    """Why the records exist: without them the replay sees only the odometry the bag has.

    A realtime bag can lack odometry the controller used (best effort), or hold the path
    earlier than the controller took it; this run's own bag may have neither (one fresh-clone
    CI run), so the bag is thinned as in the test above, which passes with the records.
    """
    run = load_run(realtime_bag)
    thinned = dataclasses.replace(run, odometry=run.odometry[::3], step_records=[])
    assert not replay_check(thinned, values_of(run), TOLERANCE).passed


def test_a_realtime_bag_without_step_records_says_it_cannot_be_replayed_exactly(
        realtime_bag, tmp_path, capsys):
    """As ``ros2 bag record /odom /cmd_vel /reference_path ...`` leaves it (and best effort
    drops some odometry): not "FAILED" but why, and which topic to record."""
    bag = copy_bag(realtime_bag, tmp_path / "plain", skipped={"/controller/steps"},
                   keep=lambda message, index: message.topic != "/odom" or index % 3 == 0)
    code = main(["replay-check", str(bag)])
    captured = capsys.readouterr()
    assert code == 2, captured.out + captured.err
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in captured.err, captured.err
    assert "cannot be replayed exactly" in lines[0] and "record /controller/steps" in lines[0]
    assert "FAILED" not in captured.out
