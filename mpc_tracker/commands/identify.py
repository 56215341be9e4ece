# SPDX-License-Identifier: Apache-2.0
"""``mpc-tracker identify``: actuator constants of a car from its bags.

Fits the speed-loop and steering-servo time constants, the actuation delay, a steering offset
and a speed scale (:mod:`mpc_tracker.analysis.identification`) and writes a ROS 2 parameter
file with the controller's ``speed_time_constant``, ``steering_time_constant`` and
``delay_compensation``; the offset and the scale (the controller has no parameters for them)
are in the printed report, in the file's comments and in a JSON report beside it
(``vehicle.yaml`` -> ``vehicle.identify.json``). A parameter the bags do not excite is refused,
with what to record; ``--only`` fits and writes the others. Bad input is one line and exit 2,
and nothing is written.
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from mpc_tracker.analysis.identification import (
    KINEMATIC_LATERAL_ACCELERATION,
    PARAMETERS,
    UNITS,
    BagSeries,
    Identification,
    IdentificationError,
    NotIdentifiableError,
    identify,
    read_bag_series,
)
from mpc_tracker.bag import BagError, BagReader
from mpc_tracker.bag.run_bag import PARAMETERS_KEY
from mpc_tracker.commands.common import CommandError, add_params_argument, load_values
from mpc_tracker.control.model import VehicleGeometry
from mpc_tracker.params import SCHEMA_BY_NAME, ParameterError, resolve

# What the controller takes (written to the parameter file), with the digits written.
CONTROLLER_PARAMETERS = ("speed_time_constant", "steering_time_constant", "delay_compensation")
DECIMALS = {"speed_time_constant": 3, "steering_time_constant": 3, "delay_compensation": 3,
            "steering_offset": 4, "speed_scale": 4}
GEOMETRY_NAMES = ("wheelbase", "gps_offset_forward", "gps_offset_left", "odometry_point")


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``identify`` subcommand."""
    parser = subparsers.add_parser(
        "identify", help="fit the speed loop, steering servo and delay to bags",
        description="Fit speed_time_constant, steering_time_constant, delay_compensation, a "
                    "steering offset and a speed scale to the commands and odometry of bags; "
                    "write a ROS 2 parameter file (and a JSON report beside it).")
    parser.add_argument("bags", type=Path, nargs="+", metavar="BAG", help="bag directories")
    parser.add_argument("--out", type=Path, required=True,
                        help="parameter file to write (e.g. vehicle.yaml)")
    add_params_argument(parser)
    parser.add_argument("--only", metavar="NAMES",
                        help="comma-separated parameters to fit and write (default all: "
                             f"{','.join(PARAMETERS)}); the others are held at --params")
    parser.add_argument("--dynamic", action="store_true",
                        help="also fit the cornering stiffnesses (not supported yet)")
    parser.add_argument("--command-topic", help="command topic (default ackermann_cmd or cmd_vel)")
    parser.add_argument("--odom-topic", help="odometry topic (default odom)")
    parser.set_defaults(func=identify_command)


def fitted_names(only: str | None) -> list[str]:
    """The parameters to fit: ``--only``'s, checked, else all."""
    if only is None:
        return list(PARAMETERS)
    names = [name.strip() for name in only.split(",") if name.strip()]
    unknown = [name for name in names if name not in PARAMETERS]
    if unknown or not names:
        raise CommandError(f"--only takes names among {', '.join(PARAMETERS)}, got {only!r}")
    return names


def check_writable(out: Path) -> None:
    """Fail before any work unless ``out`` can be written (its directory exists, writable)."""
    directory = out.parent if str(out.parent) else Path(".")
    if out.is_dir():
        raise CommandError(f"--out {out} is a directory")
    if not directory.is_dir():
        raise CommandError(f"cannot write {out}: directory {directory} does not exist")
    writable = os.access(directory, os.W_OK | os.X_OK)
    if not writable or (out.exists() and not os.access(out, os.W_OK)):
        raise CommandError(f"cannot write {out}: permission denied")


def report_path(out: Path) -> Path:
    """The JSON report beside the parameter file: ``vehicle.yaml`` -> ``vehicle.identify.json``."""
    return out.with_name(f"{out.stem}.identify.json")


def recorded_parameters(bag: Path) -> dict[str, Any]:
    """The parameters a run's bag says it used (offline runs record them), else {}."""
    try:
        text = (BagReader(bag).metadata.custom_data or {}).get(PARAMETERS_KEY)
        stored = json.loads(text) if text else {}
    except (BagError, ValueError):
        return {}
    if not isinstance(stored, dict):
        return {}
    try:
        return resolve({k: v for k, v in stored.items() if k in SCHEMA_BY_NAME})
    except ParameterError:
        return {}


def vehicle_values(args: argparse.Namespace) -> tuple[dict[str, Any], str]:
    """The vehicle's parameters and where they came from: --params, the bag, or the defaults."""
    if args.params is not None:
        return load_values(args.params), str(args.params)
    if args.bags[0].exists():
        recorded = recorded_parameters(args.bags[0])
        if recorded:
            return recorded, f"the parameters recorded in {args.bags[0]}"
    return resolve({}), "the schema defaults (pass --params VEHICLE.yaml)"


def identify_command(args: argparse.Namespace) -> int:
    """Read the bags, fit, print the report, write the parameter file and the JSON report."""
    if args.dynamic:
        raise CommandError("--dynamic (cornering stiffnesses) is not supported: identify the "
                           "actuators without it")
    fit = fitted_names(args.only)
    check_writable(args.out)
    values, geometry_source = vehicle_values(args)
    geometry = VehicleGeometry.from_parameters(values)
    series: list[BagSeries] = []
    for bag in args.bags:
        try:
            series.append(read_bag_series(
                bag, geometry, odometry_point=str(values["odometry_point"]),
                command_topic=args.command_topic, odometry_topic=args.odom_topic))
        except IdentificationError as error:
            raise CommandError(str(error)) from None
    held = {name: float(values[name]) for name in CONTROLLER_PARAMETERS}
    try:
        result = identify(series, geometry.wheelbase, fit, held,
                          acceleration_limit=float(values["acceleration_limit"]),
                          steering_rate_limit=float(values["steering_rate_limit"]))
    except NotIdentifiableError as error:
        rest = [name for name in fit if name not in error.reasons]
        hint = f" (--only {','.join(rest)} fits and writes the others)" if rest else ""
        raise CommandError(f"{error}{hint}") from None
    except IdentificationError as error:
        raise CommandError(str(error)) from None
    document = report_document(result, series, values, geometry_source)
    text = parameter_file_text(result, document)
    write_outputs(args.out, text, document)
    print(report_text(result, series, geometry_source))
    print(f"wrote {args.out} and {report_path(args.out)}")
    return 0


def rounded(name: str, value: float) -> float:
    """``value`` with the digits the report and the file give it."""
    return round(float(value), DECIMALS[name]) + 0.0  # no -0.0


def _value_text(result: Identification, name: str) -> str:
    estimate = result.estimates[name]
    unit = f" {estimate.unit}" if estimate.unit else ""
    if not estimate.identified:
        return f"{rounded(name, estimate.value):g}{unit} (held, not fitted)"
    digits = DECIMALS[name]
    return f"{estimate.value:.{digits}f} +- {estimate.std:.{digits}f}{unit}"


def report_text(result: Identification, series: Sequence[BagSeries], geometry_source: str
                ) -> str:
    """The printed report: each parameter with its one-sigma confidence, and the residual."""
    commands = sorted({f"{s.command_topic} ({s.command_type.rsplit('/', 1)[-1]})" for s in series})
    lines = [f"identified from {len(series)} bag{'s' * (len(series) != 1)}, "
             f"{result.samples} odometry samples"
             + (f" ({result.turning} left out: lateral acceleration above "
                f"{KINEMATIC_LATERAL_ACCELERATION:g} m/s^2)" if result.turning else "")
             + f", commands on {', '.join(commands)}; "
             f"vehicle geometry from {geometry_source}"]
    width = max(len(name) for name in PARAMETERS)
    for name in PARAMETERS:
        lines.append(f"  {name:<{width}}  {_value_text(result, name)}")
    lines.append(f"  fit residual: speed rms {result.speed_rms:.4f} m/s, yaw rate rms "
                 f"{result.yaw_rate_rms:.5f} rad/s ({result.evaluations} model evaluations)")
    if any(s.twist_source == "poses" for s in series):
        lines.append("  (the odometry had no twist: speed and yaw rate differentiated from poses)")
    return "\n".join(lines)


def report_document(result: Identification, series: Sequence[BagSeries],
                    values: Mapping[str, Any], geometry_source: str) -> dict[str, Any]:
    """The JSON report: every parameter with its confidence, the residual, the inputs."""
    return {
        "bags": [s.source for s in series],
        "parameters": {
            name: {"value": estimate.value, "std": estimate.std, "unit": estimate.unit,
                   "identified": estimate.identified}
            for name, estimate in result.estimates.items()
        },
        "residual": {"speed_rms_m_s": result.speed_rms,
                     "yaw_rate_rms_rad_s": result.yaw_rate_rms,
                     "samples": result.samples, "samples_left_out_turning": result.turning,
                     "cost": result.cost,
                     "evaluations": result.evaluations},
        "inputs": [{"bag": s.source, "command_topic": s.command_topic,
                    "command_type": s.command_type, "odometry_topic": s.odometry_topic,
                    "twist_from": s.twist_source, "samples": len(s.times)} for s in series],
        "geometry": {name: values[name] for name in GEOMETRY_NAMES if name in values},
        "geometry_from": geometry_source,
    }


def parameter_file_text(result: Identification, document: Mapping[str, Any]) -> str:
    """The ROS 2 parameter file: the fitted controller parameters, the rest as comments."""
    estimates = result.estimates
    lines = ["# Identified by `mpc-tracker identify` from:"]
    lines += [f"#   {bag}" for bag in document["bags"]]
    lines.append(f"# Fit residual: speed rms {result.speed_rms:.4f} m/s, yaw rate rms "
                 f"{result.yaw_rate_rms:.5f} rad/s over {result.samples} samples.")
    lines.append("# Not controller parameters (trim the steering / the speed loop for them):")
    for name in ("steering_offset", "speed_scale"):
        lines.append(f"#   {name}: {_value_text(result, name)}")
    written = [name for name in CONTROLLER_PARAMETERS if estimates[name].identified]
    held = [name for name in CONTROLLER_PARAMETERS if not estimates[name].identified]
    if held:
        lines.append(f"# Not identified (--only), keep your own: {', '.join(held)}")
    lines += ["/**:", "  ros__parameters:"]
    if not written:
        lines.append("    {}")
    for name in written:
        estimate = estimates[name]
        lines.append(f"    {name}: {rounded(name, estimate.value)!r}  # {UNITS[name]}, +- "
                     f"{estimate.std:.{DECIMALS[name]}f}")
    return "\n".join(lines) + "\n"


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def write_outputs(out: Path, text: str, document: Mapping[str, Any]) -> None:
    """Write the parameter file and the JSON report, each complete or not at all."""
    targets = [(out, text), (report_path(out), json.dumps(document, indent=2, sort_keys=True)
                             + "\n")]
    staged: list[tuple[str, Path]] = []
    try:
        for target, content in targets:
            handle, name = tempfile.mkstemp(dir=target.parent, prefix=f".{target.name}.")
            staged.append((name, target))
            with os.fdopen(handle, "w") as stream:
                stream.write(content)
            os.chmod(name, 0o666 & ~_umask())
        for name, target in staged:
            os.replace(name, target)
    except OSError as error:
        for name, _ in staged:
            if os.path.exists(name):
                os.unlink(name)
        raise CommandError(f"cannot write {out}: {error.strerror or error}") from None
