# SPDX-License-Identifier: Apache-2.0
"""Bad input to the offline commands is one line and a non-zero exit, with nothing half-written.

Each case is one the commands used to answer with a traceback: a tune search range the schema
refuses, an output directory that cannot be written (for root too: sysfs refuses new files),
output read by ``head``, a CommonRoad car without its geometry; and ``run`` into an earlier
run's directory keeps the earlier bag unless told to replace it.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
import yaml
from bag_helpers import DATA, REPO
from ros_processes import acquire_domain_id, ros_environment

from mpc_tracker.bag import BagReader, BagWriter

UNWRITABLE = Path("/sys/kernel")  # a directory nobody, root included, can create files in


def mpc_tracker(*args, env: dict[str, str] | None = None, timeout: float = 120
                ) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "mpc_tracker", *map(str, args)], cwd=REPO,
                          env=env, capture_output=True, text=True, timeout=timeout)


def one_line_error(result: subprocess.CompletedProcess) -> str:
    assert result.returncode == 2, result.stdout + result.stderr
    assert "Traceback" not in result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, result.stderr
    return lines[0]


def parameter_file(path: Path, **values) -> Path:
    path.write_text(yaml.safe_dump({"/**": {"ros__parameters": values}}))
    return path


# -- tune ---------------------------------------------------------------------------------------
@pytest.mark.parametrize(("entry", "expected"), [
    ({"name": "horizon_steps", "parameter": "horizon_steps", "low": 8, "high": 54885,
      "type": "int"}, "horizon_steps: 54885 is above the maximum 200"),
    ({"name": "model", "parameter": "prediction_model", "low": 0, "high": 1},
     "prediction_model is a str parameter"),
    ({"name": "horizon", "parameter": "horizon_steps", "low": 8, "high": 40},
     "horizon_steps is an integer: give the entry type: int"),
    ({"name": "weight", "parameter": "state_weights", "elements": [0], "low": -5.0,
      "high": 10.0}, "state_weights: -5.0 is below the minimum"),
])
def test_tune_refuses_a_search_range_outside_the_schema_before_any_study(tmp_path, entry,
                                                                         expected):
    space = tmp_path / "space.yaml"
    space.write_text(yaml.safe_dump({"search": [entry]}))
    out = tmp_path / "out"
    line = one_line_error(mpc_tracker("tune", "--space", space, "--tracks", "lane_change",
                                      "--speeds", "4", "--trials", "1", "--workers", "1",
                                      "--out", out))
    assert expected in line and str(space) in line
    assert not out.exists()  # no study.db, no cells


# -- output directories that cannot be written --------------------------------------------------
def require_unwritable() -> None:
    if not UNWRITABLE.is_dir():
        pytest.skip(f"{UNWRITABLE} is not a directory here")
    try:
        (UNWRITABLE / "mpc_tracker_probe").write_text("")
    except OSError:
        return
    pytest.fail(f"{UNWRITABLE} accepted a file")


@pytest.mark.parametrize("scenario", ["study3", "lane_change"])
def test_simulate_into_a_directory_it_cannot_write_is_one_line(scenario):
    require_unwritable()
    line = one_line_error(mpc_tracker("simulate", "--scenario", scenario, "--duration", "1",
                                      "--out", UNWRITABLE))
    assert f"cannot write into output directory {UNWRITABLE}" in line


def test_run_into_a_directory_it_cannot_write_is_one_line_before_anything_starts():
    require_unwritable()
    line = one_line_error(mpc_tracker("run", "--scenario", "study3", "--duration", "1",
                                      "--out", UNWRITABLE))
    assert f"cannot write into output directory {UNWRITABLE}" in line


# -- output read by head ------------------------------------------------------------------------
def test_bag_info_piped_into_head_ends_quietly():
    process = subprocess.Popen(
        [sys.executable, "-m", "mpc_tracker", "bag", "info", DATA / "study3_lockstep" / "bag"],
        cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    first = process.stdout.readline()
    process.stdout.close()  # as head does after its lines
    _, err = process.communicate(timeout=60)
    assert first.startswith(b"Bag:")
    assert err == b"", err.decode()
    # 141, as a tool killed by SIGPIPE, when it was still writing; 0 when all its output was
    # in the pipe before the reader closed it (a loaded machine ran it so): no traceback either way.
    assert process.returncode in (0, 141)


# -- a CommonRoad car without its geometry ------------------------------------------------------
@pytest.mark.parametrize("command", [["simulate", "--scenario", "study3"],
                                     ["simulate", "--scenario", "lane_change"],
                                     ["run", "--scenario", "study3"]])
def test_a_plant_the_geometry_does_not_fit_is_one_line_and_nothing_written(tmp_path, command):
    params = parameter_file(tmp_path / "st.yaml", plant_model="st", vehicle=2)
    out = tmp_path / "out"
    line = one_line_error(mpc_tracker(*command, "--duration", "1", "--params", params,
                                      "--out", out))
    assert line.endswith("wheelbase 2.5 m is not vehicle 2's 2.5789 m (lf + lr): use "
                         "config/vehicle_2.yaml")
    assert not out.exists()


# -- run into an earlier run's directory -------------------------------------------------------
def earlier_run_bag(out: Path) -> Path:
    """A bag as an earlier ``mpc-tracker run`` leaves it (its source in custom data)."""
    from mpc_tracker.bag.run_bag import SOURCE_KEY
    from mpc_tracker.commands.run import RUN_SOURCE

    out.mkdir(parents=True)
    with BagWriter(out / "bag", custom_data={SOURCE_KEY: RUN_SOURCE}):
        pass
    return out / "bag"


def test_run_into_an_earlier_runs_directory_keeps_its_bag(tmp_path):
    bag = earlier_run_bag(tmp_path / "out")
    before = sorted(p.name for p in bag.iterdir())
    line = one_line_error(mpc_tracker("run", "--scenario", "study3", "--duration", "1",
                                      "--out", tmp_path / "out"))
    assert "holds the bag of an earlier run" in line and "--replace" in line
    assert sorted(p.name for p in bag.iterdir()) == before
    assert not (tmp_path / "out" / "logs").exists()  # nothing started


def test_run_with_replace_says_it_removed_the_earlier_bag(tmp_path):
    bag = earlier_run_bag(tmp_path / "out")
    lease = acquire_domain_id()
    try:
        result = mpc_tracker("run", "--scenario", "study3", "--duration", "2", "--replace",
                             "--out", tmp_path / "out", timeout=300,
                             env={**os.environ, **ros_environment(lease.domain_id)})
    finally:
        lease.release()
    assert result.returncode == 0, result.stdout + result.stderr
    assert f"removed the earlier run's bag {bag}" in result.stdout
    with BagReader(bag) as reader:  # the new run's
        assert reader.metadata.message_count > 0
