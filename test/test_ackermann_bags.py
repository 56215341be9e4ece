# SPDX-License-Identifier: Apache-2.0
"""A bag of an Ackermann robot evaluates, plots and replay-checks like a Twist one.

With ``command_type: ackermann`` the controller sends AckermannDriveStamped on ackermann_cmd and
no cmd_vel: ``run``'s recorder records that topic, ``simulate`` writes it, and every offline
command reads the commands from the topic the run's parameters name (else the one the bag
has). Each command is tried on an Ackermann-only bag from ``run`` (through ROS) and from
``simulate``.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from bag_helpers import REPO, chunks, copy_bag, damaged_copy
from cli_helpers import cli, one_line_error, parameter_file
from ros_processes import acquire_domain_id, ros_environment

from mpc_tracker.bag import BagReader
from mpc_tracker.cli import main

DURATION = "10"  # s of study run 3








def topics_of(bag: Path) -> dict[str, int]:
    with BagReader(bag) as reader:
        return {t.name: t.message_count for t in reader.metadata.topics}


@pytest.fixture(scope="module")
def ros_run(tmp_path_factory) -> Path:
    """``mpc-tracker run`` of study run 3 with command_type ackermann (lockstep)."""
    root = tmp_path_factory.mktemp("ackermann_run")
    params = parameter_file(root / "ackermann.yaml", command_type="ackermann")
    lease = acquire_domain_id()
    try:
        result = subprocess.run(
            [sys.executable, "-m", "mpc_tracker", "run", "--scenario", "study3",
             "--duration", DURATION, "--params", str(params), "--out", str(root / "out")],
            env={**os.environ, **ros_environment(lease.domain_id)}, cwd=REPO,
            capture_output=True, text=True, timeout=300)
    finally:
        lease.release()
    assert result.returncode == 0, result.stdout + result.stderr
    return root / "out"


@pytest.fixture(scope="module")
def simulated(tmp_path_factory) -> dict[str, Path]:
    """``simulate`` of study run 3 with each command_type: the output directories."""
    root = tmp_path_factory.mktemp("ackermann_simulate")
    outs = {}
    for command_type in ("twist_stamped", "ackermann", "both"):
        params = parameter_file(root / f"{command_type}.yaml", command_type=command_type)
        outs[command_type] = root / command_type
        assert main(["simulate", "--scenario", "study3", "--duration", "8", "--params",
                     str(params), "--out", str(outs[command_type])]) == 0
    return outs


@pytest.fixture(params=["run", "simulate"])
def ackermann_out(request) -> Path:
    """The output directory of an Ackermann run: through ROS, or offline."""
    if request.param == "run":
        return request.getfixturevalue("ros_run")
    return request.getfixturevalue("simulated")["ackermann"]


def test_run_finishes_with_its_metrics_and_plots(ros_run):
    metrics = json.loads((ros_run / "metrics.json").read_text())
    assert metrics["steps"] == 100 and metrics["constraint_violations"] == 0
    assert (ros_run / "plot.png").stat().st_size > 0
    assert (ros_run / "figure.png").stat().st_size > 0


def test_the_bag_has_the_ackermann_commands_and_no_cmd_vel(ackermann_out):
    counts = topics_of(ackermann_out / "bag")
    assert "/cmd_vel" not in counts
    assert counts["/ackermann_cmd"] >= 80


def test_evaluate_reproduces_the_runs_metrics(ackermann_out, tmp_path, capsys):
    code, out, err = cli(capsys, "evaluate", ackermann_out / "bag", "--json", tmp_path / "m.json")
    assert code == 0, err
    evaluated = json.loads((tmp_path / "m.json").read_text())
    expected = json.loads((ackermann_out / "metrics.json").read_text())
    for key in ("position_error_rms_m", "position_error_max_m", "position_error_final_m"):
        assert evaluated[key] == pytest.approx(expected[key], rel=1e-9, abs=1e-12), key
    assert evaluated["constraint_violations"] == expected["constraint_violations"] == 0


def test_plot_writes_the_figure(ackermann_out, tmp_path, capsys):
    code, out, err = cli(capsys, "plot", ackermann_out / "bag", "--out", tmp_path / "p.png")
    assert code == 0, err
    assert (tmp_path / "p.png").stat().st_size > 10_000


def test_replay_check_reproduces_the_commands_exactly(ackermann_out, capsys):
    code, out, err = cli(capsys, "replay-check", ackermann_out / "bag", "--tolerance", "0")
    assert code == 0, out + err
    assert "ok: largest 0 " in out
    compared = int(out.split("compared ")[1].split()[0])
    assert compared >= 80, out  # 80 steps offline, 100 through ROS


def test_bag_info_says_where_the_commands_are(ackermann_out, capsys):
    code, out, err = cli(capsys, "bag", "info", ackermann_out / "bag")
    assert code == 0, err
    assert ("Commands:     /ackermann_cmd (ackermann_msgs/msg/AckermannDriveStamped: "
            "command_type ackermann in the run's parameters)") in out


def test_a_directory_of_ackermann_bags_is_a_table_of_ok_rows(ros_run, simulated, tmp_path,
                                                              capsys):
    tree = tmp_path / "tree"
    shutil.copytree(ros_run / "bag", tree / "ros")
    shutil.copytree(simulated["ackermann"] / "bag", tree / "offline")
    for command in ("evaluate", "replay-check"):
        code, out, err = cli(capsys, command, tree, "--workers", "1")
        assert code == 0, out + err
        assert "2 bags: 2 ok" in out


def test_the_same_run_evaluates_alike_from_ackermann_and_twist_commands(simulated, capsys):
    metrics = {}
    for command_type in ("twist_stamped", "ackermann", "both"):
        code, out, err = cli(capsys, "evaluate", simulated[command_type] / "bag")
        assert code == 0, err
        metrics[command_type] = [line for line in out.splitlines()
                                 if not line.startswith("solve_time_ms")]  # timed anew
    assert len(metrics["twist_stamped"]) >= 6
    assert metrics["ackermann"] == metrics["twist_stamped"] == metrics["both"]


def test_both_reads_the_ackermann_commands_and_bag_info_says_so(simulated, capsys):
    assert {"/cmd_vel", "/ackermann_cmd"} <= set(topics_of(simulated["both"] / "bag"))
    code, out, _ = cli(capsys, "bag", "info", simulated["both"] / "bag")
    assert code == 0
    assert "Commands:     /ackermann_cmd (ackermann_msgs/msg/AckermannDriveStamped: " \
           "command_type both in the run's parameters)" in out


def test_without_stored_parameters_the_bags_command_topic_is_used(ros_run, tmp_path, capsys):
    """As ``ros2 bag record`` leaves it: no parameters, the commands on ackermann_cmd."""
    bag = copy_bag(ros_run / "bag", tmp_path / "plain", custom_data={})
    code, out, err = cli(capsys, "replay-check", bag, "--tolerance", "0")
    assert code == 0, out + err
    code, out, _ = cli(capsys, "bag", "info", bag)
    assert "Commands:     /ackermann_cmd (ackermann_msgs/msg/AckermannDriveStamped: the " \
           "bag's only command topic)" in out


def test_a_bag_without_the_topic_its_parameters_name_says_which_to_record(simulated, tmp_path,
                                                                         capsys):
    bag = copy_bag(simulated["ackermann"] / "bag", tmp_path / "no_commands",
                       {"/ackermann_cmd"})
    for command in (["evaluate", bag], ["plot", bag, "--out", tmp_path / "p.png"],
                    ["replay-check", bag]):
        line = one_line_error(*cli(capsys, *command)[::2])
        assert "has no /ackermann_cmd topic" in line and "record ackermann_cmd" in line
    assert not (tmp_path / "p.png").exists()


@pytest.mark.parametrize("kind", ["zstd", "crc"])
def test_a_corrupt_chunk_of_an_ackermann_bag_is_one_line_and_a_nonzero_exit(
        ros_run, tmp_path, capsys, kind):
    assert len(chunks(next((ros_run / "bag").glob("*.mcap")))) >= 3
    bag, offset = damaged_copy(ros_run / "bag", tmp_path / f"bag_{kind}", kind)
    for command in (["evaluate", bag], ["plot", bag, "--out", tmp_path / "p.png"],
                    ["replay-check", bag], ["bag", "info", bag]):
        line = one_line_error(*cli(capsys, *command)[::2])
        assert f"chunk at byte {offset}" in line and "bag repair" in line, line
