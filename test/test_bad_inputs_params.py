# SPDX-License-Identifier: Apache-2.0
"""Parameter files with typos or other nodes' sections: one-line errors, as ROS matches names.

rclpy silently ignores a file's value for a parameter a node never declares; here an unknown
name is an error naming the closest known one, in the offline command (exit 2) and in the nodes
(exit 2 before they start). Sections apply as rcl applies them: ``controller`` is
``/controller``, ``*`` is one name token, ``**`` any number of them.
"""

from __future__ import annotations

import subprocess
from pathlib import Path

import pytest
from ros_processes import installed_executable

from mpc_tracker.cli import main
from mpc_tracker.params import ParameterError, load_parameter_file

DATA = Path(__file__).resolve().parent / "data"
BAG = DATA / "study3_lockstep" / "bag"


def write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "params.yaml"
    path.write_text(text)
    return path


TYPO = "/**:\n  ros__parameters:\n    horizon_step: 5\n"


def test_a_typo_in_the_wildcard_section_is_one_line_and_exit_2(tmp_path, capsys):
    code = main(["evaluate", str(BAG), "--params", str(write(tmp_path, TYPO))])
    captured = capsys.readouterr()
    assert code == 2
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1, captured.err
    assert "'horizon_step'" in lines[0] and "did you mean 'horizon_steps'" in lines[0]


def test_a_typo_in_the_nodes_own_namespaced_section_is_an_error(tmp_path):
    path = write(tmp_path, "/ns/controller:\n  ros__parameters:\n    step_tme: 0.2\n")
    with pytest.raises(ParameterError, match="'step_tme' .*did you mean 'step_time'"):
        load_parameter_file(path, "controller", "/ns")


@pytest.mark.parametrize(
    ("section", "namespace", "applies"),
    [
        ("/**", "/", True),
        ("/**", "/a/b", True),
        ("controller", "/", True),
        ("controller", "/ns", False),  # rcl reads a bare key as a root-namespace name
        ("/controller", "/ns", False),
        ("/ns/controller", "/ns", True),
        ("/ns/controller", "/", False),
        ("/**/controller", "/", True),
        ("/**/controller", "/a/b", True),
        ("/*/controller", "/ns", True),
        ("/*/controller", "/", False),
        ("/ns/*", "/ns", True),
        ("/ns/simulator", "/ns", False),
    ],
)
def test_sections_apply_as_rcl_matches_node_names(section, namespace, applies):
    from mpc_tracker.params import section_matches

    assert section_matches(section, "controller", namespace) is applies


def test_the_namespaced_section_sets_values_and_other_nodes_sections_are_not_checked(tmp_path):
    path = write(
        tmp_path,
        "/**:\n  ros__parameters:\n    horizon_steps: 12\n"
        "/ns/controller:\n  ros__parameters:\n    horizon_steps: 30\n"
        "/ns/simulator:\n  ros__parameters:\n    not_ours_at_all: 1\n"
        "/other/controller:\n  ros__parameters:\n    horizon_step: 1\n",
    )
    assert load_parameter_file(path, "controller", "/ns") == {"horizon_steps": 30}
    assert load_parameter_file(path, "controller") == {"horizon_steps": 12}


def test_ros_own_parameters_are_accepted_and_nested_names_flattened(tmp_path):
    path = write(
        tmp_path,
        "/**:\n  ros__parameters:\n    use_sim_time: true\n    horizon_steps: 12\n"
        "    qos_overrides:\n      /odom:\n        subscription:\n          depth: 5\n",
    )
    assert load_parameter_file(path, "controller") == {
        "use_sim_time": True,
        "horizon_steps": 12,
        "qos_overrides./odom.subscription.depth": 5,
    }


def test_another_nodes_parameter_in_the_nodes_own_section_is_an_error(tmp_path):
    path = write(tmp_path, "controller:\n  ros__parameters:\n    mode: lockstep\n")
    with pytest.raises(ParameterError, match="'mode'.*another node \\(simulator\\)"):
        load_parameter_file(path, "controller")


def run_controller(env: dict[str, str], *ros_args: str) -> subprocess.CompletedProcess:
    """The installed controller with ``ros_args``; a node that starts is stopped after 10 s."""
    command = [str(installed_executable("controller")), "--ros-args", *ros_args]
    try:
        return subprocess.run(command, env=env, capture_output=True, text=True, timeout=10,
                              check=False)
    except subprocess.TimeoutExpired:
        pytest.fail("the controller started despite the unknown parameter")


def test_the_controller_refuses_a_typo_in_its_namespaced_section(
    tmp_path, ros_local_env
):
    path = write(tmp_path, "/**/controller:\n  ros__parameters:\n    horizon_step: 5\n")
    result = run_controller(ros_local_env, "-r", "__ns:=/robot", "--params-file", str(path))
    assert result.returncode == 2, result.stderr
    assert "Traceback" not in result.stderr
    assert "'horizon_step' (did you mean 'horizon_steps'?)" in result.stderr


def test_the_controller_refuses_an_unknown_command_line_parameter(
    ros_local_env,
):
    result = run_controller(ros_local_env, "-p", "speed_limt:=1.0")
    assert result.returncode == 2, result.stderr
    assert "Traceback" not in result.stderr
    assert "did you mean 'speed_limit'" in result.stderr


def test_the_controller_refuses_a_lifecycle_value_that_is_no_bool(
    ros_local_env,  # noqa: F811 - fixture
):
    result = run_controller(ros_local_env, "-p", "lifecycle:=sometimes")
    assert result.returncode == 2, result.stderr
    assert "Traceback" not in result.stderr
    [line] = result.stderr.strip().splitlines()
    assert "'lifecycle' to 'sometimes'" in line and "expecting type 'BOOL'" in line
