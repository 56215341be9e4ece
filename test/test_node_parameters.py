# SPDX-License-Identifier: Apache-2.0
"""The one place the nodes read rclpy beyond its public API: the parameter overrides.

rclpy does not say which names a node's ``-p`` arguments and parameter files set, and rclpy
ignores a value for a name the node never declares (a typo runs on the default). The nodes read
``Node._parameter_overrides`` through :func:`parameter_override_names` to refuse such names;
this test fails when an rclpy release renames or drops that attribute, so the refusal cannot
silently stop working. In-process node, loopback only, its own ROS_DOMAIN_ID.
"""

from __future__ import annotations

import os

import pytest

rclpy = pytest.importorskip("rclpy")

from mpc_tracker.nodes.parameters import (  # noqa: E402
    check_overrides,
    parameter_override_names,
    params_files,
)
from mpc_tracker.params import ParameterError  # noqa: E402


@pytest.fixture
def node_with(ros_domain, tmp_path):
    from rclpy.context import Context

    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    os.environ.pop("ROS_LOCALHOST_ONLY", None)
    contexts = []

    def make(*ros_args: str):
        context = Context()
        rclpy.init(context=context, domain_id=ros_domain,
                   signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
        contexts.append(context)
        return rclpy.create_node("controller", context=context,
                                 cli_args=["--ros-args", *ros_args])

    yield make
    for context in contexts:
        context.try_shutdown()


def test_the_overrides_of_arguments_and_files_are_read(node_with, tmp_path):
    params = tmp_path / "p.yaml"
    params.write_text("/**:\n  ros__parameters:\n    horizon_steps: 12\n")
    node = node_with("-p", "path_speed:=1.5", "--params-file", str(params))
    assert parameter_override_names(node) >= {"path_speed", "horizon_steps"}
    node.destroy_node()


def test_a_typo_in_an_argument_is_refused(node_with):
    node = node_with("-p", "horizon_step:=5")
    with pytest.raises(ParameterError, match="'horizon_step' \\(did you mean 'horizon_steps'"):
        check_overrides(node)
    node.destroy_node()


def test_parameter_files_are_found_only_in_the_ros_arguments():
    argv = ["controller", "--params-file", "not_ros.yaml", "--ros-args", "-p", "a:=1",
            "--params-file", "one.yaml", "--", "--params-file", "app.yaml", "--ros-args",
            "--params-file", "two.yaml"]
    assert params_files(argv) == ["one.yaml", "two.yaml"]


def test_an_empty_list_in_a_parameter_file_is_the_empty_list(node_with, tmp_path):
    # rclpy cannot type `footprint: []` and leaves it not set; the bags' own parameter
    # files write the default footprint so. It was refused ("expected a list of numbers,
    # got None").
    from mpc_tracker.nodes.parameters import NodeParameters

    params = tmp_path / "p.yaml"
    params.write_text("/**:\n  ros__parameters:\n    footprint: []\n    horizon_steps: 12\n")
    node = node_with("--params-file", str(params))
    values = NodeParameters(node, "controller").values
    assert values["footprint"] == [] and values["horizon_steps"] == 12
    node.destroy_node()
