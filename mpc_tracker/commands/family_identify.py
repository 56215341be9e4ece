# SPDX-License-Identifier: Apache-2.0
"""``compare --plant-family FILE --identify``: the identified column's parameter files, made.

For each sample of the family, what a new owner of that car would do:

1. drive it once with the MPC and the vehicle's shipped YAML, which knows only the file's
   guess of a car's speed loop, servo and delay (not this car's), on
   :data:`IDENTIFICATION_TRACK` at :data:`IDENTIFICATION_SPEED` from rest
   to the stop: the sampled plant (its model, ``plant_*`` values and noise seed), its
   odometry carrying the twist the plant's sensors measure (wheel speed and IMU yaw rate with
   the sample's noise and bias, the body's own yaw rate), written as a bag;
2. identify (:func:`mpc_tracker.analysis.identification.identify`, the core of
   ``mpc-tracker identify``) on that bag with the shipped YAML's geometry and limits;
3. write what it found as ``OUT/identified/vehicle_V/sample_I.yaml`` (and its
   ``.identify.json``), the files compare's ``--controller-params-per-sample`` reads.

A bag that identify refuses (a parameter it does not excite or leaves undetermined) leaves
no file for its sample: the sample has no identified run and is reported as refused, with
identify's reason. The bags are kept in ``OUT/identification/vehicle_V/sample_I/bag``.

Why that drive: a lane change from rest excites both channels, the speed loop (the start
and the stop, 0 to 4 m/s) and the servo (two steering transitions, about 0.09 rad), and lasts
about 31 s (docs/identify.md asks for 20 s or more). At 4 m/s, the low end of what
docs/identify.md recommends, the lateral acceleration stays near 0.6 m/s^2, so the tyres
(which identify's kinematic model does not have) add little, and the shipped YAML's MPC
stayed on the path on all 12 samples measured (docs/plant_family.md, "The shipped lags"). A
sample on which it leaves the path anyway still gives a bag, which identify judges like any
other (it leaves out what turns harder than its kinematic limit).

Each identification is a Dask cell like compare's (kept in ``OUT/identification/cells``,
keyed by its parameters and the code): a rerun identifies only the samples not done yet.
"""

from __future__ import annotations

import dataclasses
import shutil
import tempfile
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from mpc_tracker.analysis.fleet import Cell, CellResult, ProgressLine, run_grid
from mpc_tracker.analysis.identification import (
    PARAMETERS,
    NotIdentifiableError,
    identify,
    read_bag_series,
)
from mpc_tracker.commands.common import CommandError
from mpc_tracker.commands.identify import (
    CONTROLLER_PARAMETERS,
    parameter_file_text,
    report_document,
    report_path,
    write_outputs,
)
from mpc_tracker.control.model import VehicleGeometry
from mpc_tracker.params import ParameterError, resolve
from mpc_tracker.sim.experiment import run_track
from mpc_tracker.sim.family import PlantSample
from mpc_tracker.sim.offline_bag import write_offline_bag
from mpc_tracker.sim.plants import plant_options_from

IDENTIFICATION_TRACK = "lane_change"
IDENTIFICATION_SPEED = 4.0  # m/s path speed of the identification drive
IDENTIFIED_DIRECTORY = "identified"  # OUT/identified/vehicle_V/sample_I.yaml
RUNS_DIRECTORY = "identification"  # OUT/identification/{cells,vehicle_V/sample_I/bag}
BAG_FILE_PREFIX = "bag_file_"  # a cell's arrays: the bag's files, byte for byte
# The sample's true values of what the controller's constants estimate.
TRUTH = {"speed_time_constant": "plant_speed_time_constant",
         "steering_time_constant": "plant_steering_time_constant",
         "delay_compensation": "plant_actuation_delay"}


def bag_directory(vehicle: int, index: int) -> Path:
    """Where a sample's identification bag is kept, relative to the output directory."""
    return Path(RUNS_DIRECTORY) / f"vehicle_{vehicle}" / f"sample_{index}" / "bag"


def identification_cells(samples: Sequence[PlantSample],
                         shipped: Mapping[int, Mapping[str, Any]], track_digest: str
                         ) -> list[Cell]:
    """One cell per sample: its plant, driven by the MPC with the shipped YAML alone.

    ``track_digest``: the identification track's waypoints (a changed track is a new cell).
    Raises CommandError for values that cannot run.
    """
    cells = []
    for sample in samples:
        try:
            values = resolve({**shipped[sample.vehicle], **sample.plant_values()})
        except ParameterError as error:
            raise CommandError(f"vehicle {sample.vehicle} sample {sample.index}: "
                               f"{error}") from None
        cells.append(Cell({
            "identification": True, "plant": sample.model, "vehicle": str(sample.vehicle),
            "plant_sample": sample.index, "track": IDENTIFICATION_TRACK,
            "speed": IDENTIFICATION_SPEED, "values": values, "track_digest": track_digest,
            "sample": sample.record(),
        }))
    return cells


def identification_cell(params: Mapping[str, Any]) -> dict[str, Any]:
    """On a worker: the drive, its bag and identify's answer (values, or why it refused).

    The record holds the parameter file's text and JSON report (when identified) and the
    drive's metrics; the arrays hold the bag's files.
    """
    values = params["values"]
    vehicle, index = int(params["vehicle"]), int(params["plant_sample"])
    run = run_track(params["track"], values, "mpc", params["speed"], compensate_delay=False,
                    record_twist=True)
    geometry = VehicleGeometry.from_parameters(values)
    source = bag_directory(vehicle, index)
    with tempfile.TemporaryDirectory() as scratch:
        bag = Path(scratch) / "bag"
        write_offline_bag(bag, run, run.values, plant_options_from(run.values),
                          sensor_twist=True)
        series = read_bag_series(bag, geometry,
                                 odometry_point=str(values["odometry_point"]))
        names = sorted(path.name for path in bag.iterdir())
        arrays = {f"{BAG_FILE_PREFIX}{k}": np.frombuffer((bag / name).read_bytes(), np.uint8)
                  for k, name in enumerate(names)}
    series = dataclasses.replace(series, source=str(source))
    record: dict[str, Any] = {
        "vehicle": params["vehicle"], "plant_sample": index, "plant": params["plant"],
        "track": params["track"], "speed": params["speed"], "bag": str(source),
        "bag_files": names, "true": {name: float(values[truth]) for name, truth in TRUTH.items()},
        "drive_cross_track_rms_m": float(run.metrics["cross_track_rms_m"]),
        "drive_cross_track_max_m": float(run.metrics["cross_track_max_m"]),
        "drive_goal_reached": bool(run.metrics["goal_reached"]),
        "drive_duration_s": float(run.metrics["duration_s"]),
    }
    held = {name: float(values[name]) for name in CONTROLLER_PARAMETERS}
    try:
        result = identify([series], geometry.wheelbase, PARAMETERS, held,
                          acceleration_limit=float(values["acceleration_limit"]),
                          steering_rate_limit=float(values["steering_rate_limit"]))
    except NotIdentifiableError as error:
        record.update(status="refused", reason=str(error))
        return {"record": record, "arrays": arrays}
    document = report_document(result, [series], values,
                               f"the shipped config/vehicle_{vehicle}.yaml")
    record.update(status="identified", reason="",
                  identified={name: e.value for name, e in result.estimates.items()},
                  std={name: e.std for name, e in result.estimates.items()},
                  speed_rms=result.speed_rms, yaw_rate_rms=result.yaw_rate_rms,
                  parameter_file=parameter_file_text(result, document), report=document)
    return {"record": record, "arrays": arrays}


def sample_files(out: Path, vehicle: int, index: int) -> tuple[Path, Path]:
    """A sample's identified parameter file and its JSON report."""
    from mpc_tracker.commands.compare import sample_parameter_file

    path = sample_parameter_file(out / IDENTIFIED_DIRECTORY, vehicle, index)
    return path, report_path(path)


def identify_samples(client: Any, cells: Sequence[Cell], out: Path, stream: Any
                     ) -> list[dict[str, Any]]:
    """Run the identification cells; write each sample's bag and file (or remove a stale one).

    Returns one entry per sample: its status (identified, refused, failed), the reason, the
    true and identified constants, the drive's metrics and where its bag and file are.
    """
    progress = ProgressLine(stream)

    def show(result: CellResult, done: int, total: int) -> None:
        p = result.cell.params
        progress.show(done, total, f"identify {p['plant']} {p['vehicle']}#{p['plant_sample']}"
                      + ("" if result.ok else " FAILED"))

    progress.show(0, len(cells), "identification drives")
    results = run_grid(client, identification_cell, cells, out / RUNS_DIRECTORY / "cells", show)
    progress.close()
    entries = []
    for cell in cells:
        result = results[cell.key]
        vehicle, index = int(cell.params["vehicle"]), int(cell.params["plant_sample"])
        parameters, report = sample_files(out, vehicle, index)
        for stale in (parameters, report):
            stale.unlink(missing_ok=True)
        if not result.ok:
            entries.append({"vehicle": str(vehicle), "plant_sample": index,
                            "plant": cell.params["plant"], "status": "failed",
                            "reason": result.error})
            continue
        record = result.record
        write_bag(out / record["bag"], record["bag_files"], result.arrays)
        if record["status"] == "identified":
            parameters.parent.mkdir(parents=True, exist_ok=True)
            write_outputs(parameters, record["parameter_file"], record["report"])
        entry = {key: value for key, value in record.items()
                 if key not in ("parameter_file", "report", "bag_files")}
        if record["status"] == "identified":
            entry["file"] = str(parameters.relative_to(out))
        entries.append(entry)
    return entries


def write_bag(path: Path, names: Sequence[str], arrays: Mapping[str, np.ndarray]) -> None:
    """A cell's bag, file by file, replacing the one an earlier run left there."""
    staging = path.with_name(f".{path.name}.new")
    shutil.rmtree(staging, ignore_errors=True)
    staging.mkdir(parents=True)
    for k, name in enumerate(names):
        (staging / name).write_bytes(arrays[f"{BAG_FILE_PREFIX}{k}"].tobytes())
    shutil.rmtree(path, ignore_errors=True)
    staging.rename(path)


def identification_table(entries: Sequence[Mapping[str, Any]]) -> str:
    """Markdown, a row per sample: the drive, true and identified constants, or the refusal."""
    header = ["vehicle", "sample", "plant", "drive rms (m)", "status"]
    header += [f"{name} true / identified (s)" for name in CONTROLLER_PARAMETERS]
    header.append("reason")
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for entry in entries:
        cells = [entry["vehicle"], str(entry["plant_sample"]), entry["plant"]]
        rms = entry.get("drive_cross_track_rms_m")
        cells.append("—" if rms is None else f"{rms:.4f}")
        cells.append(entry["status"])
        for name in CONTROLLER_PARAMETERS:
            true = entry.get("true", {}).get(name)
            found = entry.get("identified", {}).get(name)
            cells.append("—" if true is None else f"{true:.3f} / "
                         + ("—" if found is None else
                            f"{found:.3f} ± {entry['std'][name]:.3f}"))
        cells.append(" ".join(str(entry.get("reason", "")).split()).replace("|", "/"))
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"
