# SPDX-License-Identifier: Apache-2.0
"""The offline bag tools as a user runs them: golden bags, simulate's bag, bad input."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import yaml
from bag_helpers import DATA, REPO

from mpc_tracker.bag import BagWriter, qos_profile
from mpc_tracker.bag import serialization as m

GOLDEN = ["study3_lockstep", "figure_eight_lockstep"]


def mpc_tracker(*args: str | Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "mpc_tracker", *map(str, args)], cwd=REPO,
                          capture_output=True, text=True, timeout=120, check=False)


def in_process(capsys, *args: str | Path) -> subprocess.CompletedProcess:
    """Run the command in this process (an uncaught exception fails the test with its trace)."""
    from mpc_tracker.cli import main

    code = main(list(map(str, args)))
    captured = capsys.readouterr()
    return subprocess.CompletedProcess(args, code, captured.out, captured.err)


def assert_one_line_error(result: subprocess.CompletedProcess, expected: str) -> None:
    assert result.returncode == 2, result.stdout + result.stderr
    assert "Traceback" not in result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("mpc-tracker "), result.stderr
    assert expected in lines[0]


def assert_metrics_equal(actual: dict, expected: dict) -> None:
    for key, value in expected.items():
        if key in ("source", "steps"):
            continue
        if isinstance(value, float):
            assert actual[key] == pytest.approx(value, rel=1e-9, abs=1e-12), key
        elif isinstance(value, dict):  # solve times: diagnostics carry 6 significant digits
            for name, number in value.items():
                assert actual[key][name] == pytest.approx(number, rel=1e-5), f"{key}.{name}"
        else:
            assert actual[key] == value, key


# -- golden bags (recorded by test/data/make_golden_bags.py) ----------------------------------
@pytest.mark.parametrize("name", GOLDEN)
def test_replay_check_passes_on_the_golden_bags(name):
    result = mpc_tracker("replay-check", DATA / name / "bag")
    assert result.returncode == 0, result.stdout + result.stderr
    assert "ok: largest" in result.stdout
    steps = json.loads((DATA / name / "metrics.json").read_text())["steps"]
    assert f"compared {steps} commands" in result.stdout


def test_replay_check_fails_when_the_controller_changes(tmp_path):
    changed = tmp_path / "changed.yaml"
    changed.write_text(yaml.safe_dump({"/**": {"ros__parameters": {
        "state_weights": [20.0, 20.0, 20.0]}}}))
    result = mpc_tracker("replay-check", DATA / "study3_lockstep" / "bag", "--params", changed)
    assert result.returncode == 1
    assert "FAILED" in result.stdout
    loose = mpc_tracker("replay-check", DATA / "study3_lockstep" / "bag", "--params", changed,
                        "--tolerance", "10")
    assert loose.returncode == 0


@pytest.mark.parametrize("name", GOLDEN)
def test_evaluate_reproduces_the_metrics_of_the_golden_runs(name, tmp_path):
    result = mpc_tracker("evaluate", DATA / name / "bag", "--json", tmp_path / "m.json")
    assert result.returncode == 0, result.stderr
    expected = json.loads((DATA / name / "metrics.json").read_text())
    assert_metrics_equal(json.loads((tmp_path / "m.json").read_text()), expected)


def test_plot_writes_the_figure_of_a_golden_bag(tmp_path):
    result = mpc_tracker("plot", DATA / "figure_eight_lockstep" / "bag", "--out",
                         tmp_path / "plot.png")
    assert result.returncode == 0, result.stderr
    assert (tmp_path / "plot.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_bag_info_lists_topics_types_and_counts():
    bag = DATA / "study3_lockstep" / "bag"
    result = mpc_tracker("bag", "info", bag)
    assert result.returncode == 0, result.stderr
    info = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert f"Messages:     {info['message_count']}" in result.stdout
    for entry in info["topics_with_message_count"]:
        line = next(x for x in result.stdout.splitlines()
                    if x.split() and x.split()[0] == entry["topic_metadata"]["name"])
        assert entry["topic_metadata"]["type"] in line
        assert str(entry["message_count"]) in line.split()


# -- simulate's bag --------------------------------------------------------------------------
@pytest.mark.parametrize("scenario", [
    ["--scenario", "study3", "--duration", "8"],
    ["--scenario", "figure_eight", "--duration", "8", "--noise", "0.02", "--delay", "0.1"],
])
def test_simulate_leaves_a_bag_that_evaluate_and_replay_check_agree_with(scenario, tmp_path):
    out = tmp_path / "out"
    result = mpc_tracker("simulate", *scenario, "--out", out)
    assert result.returncode == 0, result.stderr
    check = mpc_tracker("replay-check", out / "bag")
    assert check.returncode == 0, check.stdout + check.stderr
    evaluated = mpc_tracker("evaluate", out / "bag", "--json", tmp_path / "m.json")
    assert evaluated.returncode == 0, evaluated.stderr
    expected = json.loads((out / "metrics.json").read_text())
    expected = {k: v for k, v in expected.items()
                if k in json.loads((tmp_path / "m.json").read_text())}
    assert len(expected) >= 6
    assert_metrics_equal(json.loads((tmp_path / "m.json").read_text()), expected)


def test_simulate_replaces_its_own_bag_but_no_other(tmp_path):
    out = tmp_path / "out"
    for _ in range(2):
        assert mpc_tracker("simulate", "--scenario", "study1", "--duration", "1",
                           "--out", out).returncode == 0
    other = tmp_path / "other"
    (other / "bag").mkdir(parents=True)
    (other / "bag" / "mine.txt").write_text("keep")
    result = mpc_tracker("simulate", "--scenario", "study1", "--duration", "1", "--out", other)
    assert_one_line_error(result, "exists already")
    assert (other / "bag" / "mine.txt").read_text() == "keep"


# -- bad input -------------------------------------------------------------------------------
def chatter_bag(path: Path) -> Path:
    """A valid bag without a run's topics."""
    with BagWriter(path) as writer:
        topic = writer.add_topic("/chatter", "std_msgs/msg/String", [qos_profile()])
        string = m.typestore().types["std_msgs/msg/String"]
        writer.write(topic, 1, m.serialize(string(data="hello")))
    return path


@pytest.fixture(scope="module")
def bad_inputs(tmp_path_factory) -> dict[str, tuple[Path, str]]:
    root = tmp_path_factory.mktemp("bad")
    text = root / "notes.txt"
    text.write_text("not a bag")
    empty = root / "empty"
    empty.mkdir()
    truncated = root / "truncated"
    shutil.copytree(DATA / "study3_lockstep" / "bag", truncated)
    mcap_file = truncated / "bag_0.mcap"
    mcap_file.write_bytes(mcap_file.read_bytes()[: mcap_file.stat().st_size // 2])
    corrupt = root / "corrupt"
    shutil.copytree(DATA / "study3_lockstep" / "bag", corrupt)
    data = bytearray((corrupt / "bag_0.mcap").read_bytes())
    data[len(data) - 300:len(data) - 200] = bytes(100)  # inside the summary section
    (corrupt / "bag_0.mcap").write_bytes(bytes(data))
    garbage = root / "garbage"
    garbage.mkdir()
    (garbage / "metadata.yaml").write_text("{{{ not yaml")
    (garbage / "garbage_0.mcap").write_bytes(b"\x00" * 1000)
    return {
        "missing": (root / "missing", "does not exist"),
        "text file": (text, "is not a rosbag2 bag"),
        "empty directory": (empty, "is not a rosbag2 bag"),
        "truncated": (truncated, "truncated"),
        "corrupt": (corrupt, "cannot read bag"),
        "garbage": (garbage, "Could not load YAML"),
        "no run topics": (chatter_bag(root / "chatter"), "has no /odom topic"),
    }


@pytest.mark.parametrize("command", [["evaluate"], ["plot", "--out", "/tmp/unused.png"],
                                     ["replay-check"], ["bag", "info"]])
@pytest.mark.parametrize("case", ["missing", "text file", "empty directory", "truncated",
                                  "corrupt", "garbage", "no run topics"])
def test_bad_input_gives_a_one_line_error_and_no_traceback(bad_inputs, command, case, capsys):
    path, expected = bad_inputs[case]
    result = in_process(capsys, *command[:2 if command[0] == "bag" else 1], path,
                        *command[1:] if command[0] == "plot" else [])
    if command == ["bag", "info"] and case == "no run topics":
        assert result.returncode == 0 and "/chatter" in result.stdout  # still a bag to inspect
        return
    assert_one_line_error(result, expected)


def test_bad_input_through_the_real_command_line_has_no_traceback(bad_inputs):
    for case in ("truncated", "corrupt"):
        path, expected = bad_inputs[case]
        assert_one_line_error(mpc_tracker("evaluate", path), expected)


def test_bag_repair_of_a_non_bag_is_a_one_line_error(bad_inputs, capsys):
    for case in ("missing", "text file", "garbage"):
        path, _ = bad_inputs[case]
        result = in_process(capsys, "bag", "repair", path)
        assert result.returncode == 2, result.stderr
        assert len(result.stderr.strip().splitlines()) == 1
