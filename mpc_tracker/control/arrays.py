# SPDX-License-Identifier: Apache-2.0
"""The array types of the core and the bag code: what each array holds, checked by mypy.

A bare ``np.ndarray`` is ``ndarray[Any, dtype[Any]]``, which mypy checks no dtype of; these
say it (test_lint.py fails on a bare one in control/ or bag/). Other dtypes are spelled out
where they occur (``NDArray[np.int8]``: a costmap's cells). Shapes stay in the docstrings and
comments, as ``(N, 3)``.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]  # states, inputs, arc lengths, ... (m, rad, m/s, s)
ComplexArray = NDArray[np.complex128]  # positions and velocities as x + i y (the RK4 stages)
BoolArray = NDArray[np.bool_]  # masks
IntArray = NDArray[np.intp]  # indices (np.arange, np.flatnonzero, ...), counts, +-1 signs

__all__ = ["BoolArray", "ComplexArray", "FloatArray", "IntArray"]
