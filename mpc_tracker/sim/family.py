# SPDX-License-Identifier: Apache-2.0
"""A plant family: cars sampled over realistic ranges, the yardstick of ``compare``.

A family file (``config/plant_family.yaml``) gives ranges of the simulator's ``plant_*``
parameters (actuator lags, delay, yaw inertia and cornering stiffness of the car, sensor
noise and bias), the plant models, which controller parameters are the user's estimates of
which plant parameters and how far off such an estimate may be, the vehicles and the tracks
with their speeds. :func:`sample_plant` draws sample ``index`` of a vehicle:

- every value is uniform in its range, drawn from a generator seeded by ``(seed, vehicle,
  index, the parameter's name)`` alone, so a sample is the same whatever the family's size,
  the order of the file or the other parameters (growing ``--family-size`` keeps the earlier
  samples and their results);
- the model is ``models[index % len(models)]`` (ST, MB, ST, ...): equal shares at any size;
- each estimated controller parameter (``speed_time_constant``, ``steering_time_constant``,
  ``delay_compensation``) is the plant's true value times its own factor, uniform in
  ``told_error`` (0.7-1.3: a user's estimate), over the vehicle's shipped YAML;
- the sensor-noise seed ``plant_seed`` is drawn too (every sample its own noise).

No ROS and no Dask here: ``mpc-tracker compare --plant-family`` runs the samples.
"""

from __future__ import annotations

import math
import zlib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from mpc_tracker.params import SCHEMA_BY_NAME, ParameterError, validate

PLANT_SEED_LIMIT = 2**31 - 1  # plant_seed's schema maximum
FAMILY_MODELS = ("ks", "st", "mb")  # CommonRoad models a family may sample


class FamilyError(ValueError):
    """A family file that cannot be used: one line naming the file and the entry."""


@dataclass(frozen=True)
class PlantFamily:
    """What a family file says; see the module docstring."""

    ranges: dict[str, tuple[float, float]]  # plant_* parameter -> (low, high)
    models: tuple[str, ...]
    estimates: dict[str, str]  # controller parameter -> the plant parameter it estimates
    told_error: tuple[float, float]  # range of the factor estimate / true value
    vehicles: tuple[int, ...]
    tracks: dict[str, tuple[float, ...]]  # track -> path speeds (m/s)
    size: int = 30  # samples per vehicle unless --family-size says otherwise
    params: dict[str, Any] = field(default_factory=dict)  # parameters of every run


@dataclass(frozen=True)
class PlantSample:
    """Sample ``index`` of ``vehicle``: its plant's values and what its controller is told."""

    vehicle: int
    index: int
    model: str
    plant: dict[str, float | int]  # plant_* values, plant_seed included
    told: dict[str, float]  # controller parameters: the estimates
    told_factors: dict[str, float]  # estimate / true value of each

    def plant_values(self) -> dict[str, Any]:
        """The simulator's values of this sample (``plant_model`` and ``plant_*``)."""
        return {"plant_model": self.model, **self.plant}

    def values(self, shipped: Mapping[str, Any]) -> dict[str, Any]:
        """Controller and plant values of a run: ``shipped`` (the vehicle's), then the sample.

        The controller is told the estimates; everything else is the shipped YAML's.
        """
        return {**shipped, **self.plant_values(), **self.told}

    def shipped_values(self, shipped: Mapping[str, Any]) -> dict[str, Any]:
        """As :meth:`values`, but the controller keeps the shipped YAML's lags (not told)."""
        return {**shipped, **self.plant_values()}

    def identified_values(self, shipped: Mapping[str, Any], identified: Mapping[str, Any]
                          ) -> dict[str, Any]:
        """As :meth:`values`, but the controller runs with ``identified`` over ``shipped``.

        ``identified``: what ``mpc-tracker identify`` found from a bag of this plant (its
        YAML's values); the sample's estimates are not used.
        """
        return {**shipped, **self.plant_values(), **identified}

    def record(self) -> dict[str, Any]:
        """The sample's fields in a compare.json row: index, plant values, estimates."""
        return {"plant_sample": self.index, **self.plant, **self.told,
                **{f"{name}_factor": factor for name, factor in self.told_factors.items()}}


def _generator(seed: int, vehicle: int, index: int, name: str) -> np.random.Generator:
    """The generator of one value of one sample, independent of every other."""
    return np.random.default_rng([int(seed), int(vehicle), int(index),
                                  zlib.crc32(name.encode())])


def sample_plant(family: PlantFamily, vehicle: int, index: int, seed: int = 0) -> PlantSample:
    """Sample ``index`` (0, 1, ...) of ``vehicle``; the same for the same arguments, always."""
    if index < 0:
        raise ValueError(f"sample index must be zero or positive, got {index}")
    plant: dict[str, float | int] = {}
    for name, (low, high) in family.ranges.items():
        plant[name] = float(_generator(seed, vehicle, index, name).uniform(low, high))
    plant["plant_seed"] = int(_generator(seed, vehicle, index, "plant_seed")
                              .integers(0, PLANT_SEED_LIMIT))
    told: dict[str, float] = {}
    factors: dict[str, float] = {}
    low, high = family.told_error
    for name, truth in family.estimates.items():
        factor = float(_generator(seed, vehicle, index, f"told:{name}").uniform(low, high))
        factors[name] = factor
        told[name] = factor * float(plant[truth])
    model = family.models[index % len(family.models)]
    return PlantSample(vehicle, index, model, plant, told, factors)


def sample_family(family: PlantFamily, vehicles: Sequence[int], size: int, seed: int = 0,
                  indices: Sequence[int] | None = None) -> list[PlantSample]:
    """Samples 0 .. ``size`` - 1 (or ``indices`` only) of each vehicle, vehicle by vehicle."""
    return [sample_plant(family, vehicle, index, seed)
            for vehicle in vehicles for index in (range(size) if indices is None else indices)]


def load_family(path: str | Path) -> PlantFamily:
    """A family file; see ``config/plant_family.yaml``.

    Raises:
        FamilyError: unreadable file, unknown parameter or model, a range outside the
            parameter's schema range or the wrong way round, no tracks or speeds.
    """
    path = Path(path)
    try:
        document = yaml.safe_load(path.read_text())
    except OSError as error:
        raise FamilyError(f"cannot read plant family {path}: {error.strerror}") from None
    except yaml.YAMLError as error:
        raise FamilyError(f"plant family {path} is not valid YAML: "
                          f"{' '.join(str(error).split())}") from None
    if not isinstance(document, dict):
        raise FamilyError(f"plant family {path}: expected a mapping with 'ranges', 'models', "
                          "'vehicles' and 'tracks'")
    known = {"ranges", "models", "estimates", "told_error", "vehicles", "tracks", "size",
             "params"}
    unknown = sorted(set(document) - known)
    if unknown:
        raise FamilyError(f"plant family {path}: unknown entries {unknown} "
                          f"(expected {', '.join(sorted(known))})")

    def fail(what: str) -> FamilyError:
        return FamilyError(f"plant family {path}: {what}")

    ranges: dict[str, tuple[float, float]] = {}
    for name, bounds in (document.get("ranges") or {}).items():
        spec = SCHEMA_BY_NAME.get(name)
        if spec is None or not name.startswith("plant_"):
            raise fail(f"ranges: {name!r} is not a plant_* parameter")
        low, high = _pair(bounds, fail, f"ranges: {name}")
        if low > high:
            raise fail(f"ranges: {name} [{low:g}, {high:g}] is the wrong way round")
        for value in (low, high):
            try:
                validate({name: value})
            except ParameterError as error:
                raise fail(f"ranges: {error}") from None
        ranges[name] = (low, high)
    models = tuple(str(m) for m in document.get("models") or ())
    if not models or any(m not in FAMILY_MODELS for m in models):
        raise fail(f"models: expected some of {', '.join(FAMILY_MODELS)}, got {list(models)}")
    estimates: dict[str, str] = {}
    for name, truth in (document.get("estimates") or {}).items():
        if name not in SCHEMA_BY_NAME or name.startswith("plant_"):
            raise fail(f"estimates: {name!r} is not a controller parameter")
        if truth not in ranges:
            raise fail(f"estimates: {name} estimates {truth!r}, which has no range")
        estimates[name] = str(truth)
    told_error = _pair(document.get("told_error", [1.0, 1.0]), fail, "told_error")
    if not 0.0 < told_error[0] <= told_error[1]:
        raise fail(f"told_error: expected 0 < low <= high, got {list(told_error)}")
    try:
        vehicles = tuple(int(v) for v in document.get("vehicles") or ())
    except (TypeError, ValueError):
        raise fail("vehicles: expected CommonRoad vehicle numbers") from None
    if not vehicles:
        raise fail("vehicles: none given")
    tracks: dict[str, tuple[float, ...]] = {}
    for name, speeds in (document.get("tracks") or {}).items():
        try:
            values = tuple(float(s) for s in (speeds if isinstance(speeds, list) else [speeds]))
        except (TypeError, ValueError):
            raise fail(f"tracks: {name}: expected a list of speeds (m/s)") from None
        if not values or not all(s > 0.0 and math.isfinite(s) for s in values):
            raise fail(f"tracks: {name}: expected positive speeds, got {speeds!r}")
        tracks[str(name)] = values
    if not tracks:
        raise fail("tracks: none given")
    size = document.get("size", 30)
    if not isinstance(size, int) or size < 1:
        raise fail(f"size: expected a positive number of samples, got {size!r}")
    params = dict(document.get("params") or {})
    try:
        validate(params)
    except ParameterError as error:
        raise fail(f"params: {error}") from None
    return PlantFamily(ranges, models, estimates, told_error, vehicles, tracks, size, params)


def _pair(bounds: Any, fail: Any, what: str) -> tuple[float, float]:
    """``[low, high]`` as floats."""
    try:
        low, high = (float(b) for b in bounds)
    except (TypeError, ValueError):
        raise fail(f"{what}: expected [low, high], got {bounds!r}") from None
    if not (math.isfinite(low) and math.isfinite(high)):
        raise fail(f"{what}: expected finite bounds, got {bounds!r}")
    return low, high
