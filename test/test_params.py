# SPDX-License-Identifier: Apache-2.0
"""The parameter schema and ROS 2 parameter files."""

from pathlib import Path

import pytest

from mpc_tracker.control.mpc import MpcSettings
from mpc_tracker.params import (
    SCHEMA,
    ParameterError,
    defaults,
    load_parameter_file,
    resolve,
    validate,
    with_defaults,
)

CONFIG = Path(__file__).resolve().parent.parent / "config"


def test_every_parameter_has_a_description_and_a_valid_default():
    for spec in SCHEMA:
        assert spec.description
        assert spec.validate(spec.default) == spec.default


def test_shipped_parameter_files_use_only_known_names_and_build_settings():
    for name in ("params.yaml", "study.yaml"):
        values = load_parameter_file(CONFIG / name, "controller")
        assert set(values) <= set(defaults())
        MpcSettings.from_parameters(resolve(values))


def test_params_yaml_holds_the_schema_defaults():
    assert resolve(load_parameter_file(CONFIG / "params.yaml")) == defaults()


def test_with_defaults_fills_only_the_names_left_out_and_copies():
    given = {"path_speed": 1.5, "not_a_schema_name": 3}
    merged = with_defaults(given)
    assert merged == {**defaults(), "path_speed": 1.5, "not_a_schema_name": 3}
    merged["horizon_steps"] = -1  # a copy: neither the caller's values nor the schema change
    assert "horizon_steps" not in given and with_defaults({}) == defaults()


@pytest.mark.parametrize(
    ("name", "value", "reason"),
    [
        ("horizon_steps", 0, "below the minimum"),
        ("horizon_steps", 2.5, "integer"),
        ("steering_limit", float("nan"), "not finite"),
        ("state_weights", [1.0, 2.0], "expected 3 numbers"),
        ("state_weights", [1.0, -2.0, 3.0], "below the minimum"),
        ("model", "magic", "not one of"),
        ("speed_limit", "fast", "expected a number"),
        ("no_such_parameter", 1, "unknown parameter"),
    ],
)
def test_bad_values_are_rejected_with_their_reason(name, value, reason):
    with pytest.raises(ParameterError, match=reason):
        validate({name: value})


def test_node_section_overrides_the_wildcard_section(tmp_path):
    path = tmp_path / "p.yaml"
    path.write_text(
        "/**:\n  ros__parameters:\n    horizon_steps: 12\n    step_time: 0.05\n"
        "controller:\n  ros__parameters:\n    horizon_steps: 30\n"
    )
    assert load_parameter_file(path, "controller") == {"horizon_steps": 30, "step_time": 0.05}
    assert load_parameter_file(path, "simulator") == {"horizon_steps": 12, "step_time": 0.05}


@pytest.mark.parametrize(
    ("text", "reason"),
    [
        ("horizon_steps: [", "not valid YAML"),
        ("- 1\n- 2\n", "no '/\\*\\*: ros__parameters:' section"),
        ("/**:\n  params: {}\n", "lacks a 'ros__parameters'"),
        ("other:\n  ros__parameters: {}\n", "has none of the sections"),
    ],
)
def test_malformed_files_give_a_clear_error(tmp_path, text, reason):
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    with pytest.raises(ParameterError, match=reason):
        load_parameter_file(path, "controller")


def test_missing_file_is_a_parameter_error(tmp_path):
    with pytest.raises(ParameterError, match="cannot read"):
        load_parameter_file(tmp_path / "absent.yaml")
