# SPDX-License-Identifier: Apache-2.0
"""Named scenarios: the study's three runs (and, later, the standard tracks)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from mpc_tracker.model import VehicleGeometry
from mpc_tracker.reference import ReferenceRobot


@dataclass(frozen=True)
class StudyRun:
    """One run of the study's Table of simulations (angles in radians, as printed)."""

    reference_initial_state: tuple[float, float, float]
    reference_input: tuple[float, float]
    initial_state: tuple[float, float, float]
    duration: float = 60.0

    def reference(self, geometry: VehicleGeometry) -> ReferenceRobot:
        """The reference robot of this run for the given antenna geometry."""
        return ReferenceRobot(
            np.array(self.reference_initial_state, dtype=float),
            np.array(self.reference_input, dtype=float),
            geometry,
        )


STUDY_RUNS: dict[str, StudyRun] = {
    "study1": StudyRun((0.0, 0.0, 0.0), (0.5, 0.0), (0.0, 0.0, 0.0)),
    "study2": StudyRun((0.0, 0.0, 10.0), (0.5, math.pi / 12.0), (0.0, 0.0, 10.0)),
    "study3": StudyRun((-1.0, -1.0, 5.0), (0.5, math.pi / 9.0), (0.0, 0.0, 5.0)),
}
