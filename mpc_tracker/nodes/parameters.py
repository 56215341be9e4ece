# SPDX-License-Identifier: Apache-2.0
"""ROS parameters from the schema: declared with descriptions and ranges, validated on change.

A node declares every :data:`~mpc_tracker.params.SCHEMA` entry that names it. Values from
parameter files and ``-p name:=value`` are checked at start; a change through the
SetParameters service is checked by :meth:`ParamSpec.validate` and rejected with its reason,
or kept as pending until the node takes it with :meth:`NodeParameters.take_changes` (at its
next cycle, so a change never interrupts a step).
"""

from __future__ import annotations

import sys
from typing import Any

from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    ParameterType,
    SetParametersResult,
)
from rclpy.node import Node
from rclpy.parameter import Parameter

from mpc_tracker.params import (
    SCHEMA,
    SCHEMA_BY_NAME,
    ParameterError,
    ParamSpec,
    is_ros_parameter,
    load_parameter_file,
    unknown_parameter_message,
)

_INT_LIMIT = 2**63 - 1


def descriptor(spec: ParamSpec, read_only: bool = False) -> ParameterDescriptor:
    """Descriptor of a schema entry: type, description, range or choices, read-only."""
    kind = spec.kind
    described = spec.description
    if spec.choices:
        described += f" (one of: {', '.join(spec.choices)})"
    result = ParameterDescriptor(
        name=spec.name,
        type={
            bool: ParameterType.PARAMETER_BOOL,
            int: ParameterType.PARAMETER_INTEGER,
            float: ParameterType.PARAMETER_DOUBLE,
            str: ParameterType.PARAMETER_STRING,
            list: ParameterType.PARAMETER_DOUBLE_ARRAY,
        }[kind],
        description=described,
        read_only=spec.read_only or read_only,
    )
    if spec.takes_bool or (kind is list and not spec.default):
        # -p NAME:=true arrives as a bool, and rclpy types an empty list default as a byte
        # array (then refusing any list of numbers): ParamSpec.validate checks the type.
        result.type = ParameterType.PARAMETER_NOT_SET
        result.dynamic_typing = True
    if spec.choices:
        result.additional_constraints = f"one of: {', '.join(spec.choices)}"
    if kind is int and (spec.minimum is not None or spec.maximum is not None):
        low = -_INT_LIMIT if spec.minimum is None else int(spec.minimum)
        high = _INT_LIMIT if spec.maximum is None else int(spec.maximum)
        result.integer_range = [IntegerRange(from_value=low, to_value=high, step=0)]
    elif kind in (float, list) and (spec.minimum is not None or spec.maximum is not None):
        low = -sys.float_info.max if spec.minimum is None else float(spec.minimum)
        high = sys.float_info.max if spec.maximum is None else float(spec.maximum)
        # For arrays ROS does not check the range; ParamSpec.validate checks each element.
        result.floating_point_range = [FloatingPointRange(from_value=low, to_value=high, step=0.0)]
    return result


def _plain(value: Any, spec: ParamSpec) -> Any:
    """Arrays come from rclpy as array.array; the schema works with lists.

    An empty list in a parameter file (``footprint: []``, as a bag's own parameters write
    the default) has no ROS type, so rclpy gives the parameter as not set (None): for a
    list it is that empty list.
    """
    if value is None and spec.kind is list:
        return []
    if value is not None and not isinstance(value, bool | int | float | str | list):
        return list(value)
    return value


def params_files(argv: list[str]) -> list[str]:
    """The ``--params-file FILE`` arguments inside the ``--ros-args`` parts of ``argv``.

    Read from the command line by the ROS 2 argument syntax (``--ros-args ... --``, which
    rcl documents), since rclpy does not expose the files it loaded.
    """
    files = []
    in_ros_args = False
    for index, item in enumerate(argv):
        if item == "--ros-args":
            in_ros_args = True
        elif item == "--":
            in_ros_args = False
        elif in_ros_args and item == "--params-file" and index + 1 < len(argv):
            files.append(argv[index + 1])
    return files


def check_parameter_files(node: Node, node_name: str, files: list[str]) -> None:
    """Refuse names the node does not know in the sections of ``files`` that reach it.

    rclpy silently ignores a file's value for a parameter the node never declares, so a typo
    (``horizon_step``) would run the robot on the default. The check is the offline command's:
    sections addressed to this node take its own parameters, ``/**`` and other wildcards any
    node's of this package, and ROS's own parameters are always fine.
    """
    for path in files:
        load_parameter_file(path, node.get_name(), node.get_namespace(), schema_node=node_name,
                            require_section=False)


def parameter_override_names(node: Node) -> set[str]:
    """Names the node's ``-p`` arguments and parameter files set, declared or not.

    rclpy has no public accessor for them: this reads ``Node._parameter_overrides``, which
    rclpy fills from the node's ROS arguments at construction (checked against rclpy 7.1.6,
    ROS 2 Jazzy). test_node_parameters.py fails if a later rclpy renames or drops it.
    """
    overrides = getattr(node, "_parameter_overrides", None)
    if not isinstance(overrides, dict):
        raise RuntimeError("rclpy.node.Node._parameter_overrides is gone: this rclpy is newer "
                           "than 7.1 and mpc_tracker's parameter checks need updating")
    return set(overrides)


def check_overrides(node: Node) -> None:
    """Refuse a ``-p NAME:=VALUE`` (or file value) that no node of this package declares."""
    overrides = parameter_override_names(node)
    unknown = sorted(name for name in overrides
                     if name not in SCHEMA_BY_NAME and not is_ros_parameter(name))
    if unknown:
        raise ParameterError(unknown_parameter_message(
            unknown, SCHEMA_BY_NAME, f"{node.get_fully_qualified_name()}"))


class NodeParameters:
    """The schema parameters of one node: current values and validated pending changes."""

    def __init__(self, node: Node, node_name: str, read_only: bool = False,
                 deferred: bool = False) -> None:
        """Declare ``node_name``'s parameters; ``read_only`` for a node that reads them once.

        The values are checked now, or with ``deferred`` at :meth:`read` (a managed node's
        configure transition, which fails on a bad value instead of the process).
        """
        self._node = node
        self.specs = {spec.name: spec for spec in SCHEMA if node_name in spec.nodes}
        check_parameter_files(node, node_name, params_files(sys.argv))
        check_overrides(node)
        for spec in self.specs.values():
            node.declare_parameter(spec.name, spec.default, descriptor(spec, read_only))
        self.values: dict[str, Any] = {}
        self._pending: dict[str, Any] = {}
        if not deferred:
            self.read()
        node.add_on_set_parameters_callback(self._on_set)

    def value(self, name: str) -> Any:
        """The current value of one parameter, checked (raises ParameterError)."""
        spec = self.specs[name]
        return spec.validate(_plain(self._node.get_parameter(name).value, spec))

    def read(self) -> dict[str, Any]:
        """Check every current value into ``values`` (raises ParameterError with the reason).

        Values from files, the command line and accepted changes alike; nothing is pending
        afterwards.
        """
        values = {name: self.value(name) for name in self.specs}
        self.values = values
        self._pending.clear()
        return values

    def _on_set(self, parameters: list[Parameter]) -> SetParametersResult:
        checked = {}
        for parameter in parameters:
            spec = self.specs.get(parameter.name)
            if spec is None:
                continue  # use_sim_time and other ROS parameters
            try:
                checked[parameter.name] = spec.validate(_plain(parameter.value, spec))
            except ParameterError as error:
                return SetParametersResult(successful=False, reason=str(error))
        self._pending.update(checked)
        return SetParametersResult(successful=True)

    def take_changes(self) -> dict[str, Any]:
        """Changes accepted since the last call (empty if none); ``values`` includes them."""
        changes = {
            name: value for name, value in self._pending.items() if self.values[name] != value
        }
        self._pending.clear()
        self.values.update(changes)
        return changes
