# SPDX-License-Identifier: Apache-2.0
"""Every step's latency in bounded memory: a fixed histogram, for a node that runs for days.

/diagnostics goes out at most every ``diagnostics_period``, so it carries a sample of the
steps; a p99 or a maximum needs all of them. Bins of ``BIN_MS`` up to ``RANGE_MS`` (beyond:
the last bin, the maximum kept exactly) make the percentiles exact to one bin.
"""

from __future__ import annotations

import math

import numpy as np

BIN_MS = 0.01
RANGE_MS = 200.0


class LatencyHistogram:
    """Counts of latencies (ms); percentiles to ``BIN_MS``, the maximum exact."""

    def __init__(self) -> None:
        self._counts = np.zeros(int(round(RANGE_MS / BIN_MS)) + 1, dtype=np.int64)
        self.count = 0
        self.maximum_ms = -math.inf

    def add(self, latency_ms: float) -> None:
        """Count one latency (ms); NaN or negative values are not latencies and are dropped."""
        if not latency_ms >= 0.0:
            return
        self._counts[min(int(latency_ms / BIN_MS), len(self._counts) - 1)] += 1
        self.count += 1
        self.maximum_ms = max(self.maximum_ms, latency_ms)

    def percentile(self, percent: float) -> float:
        """The upper edge (ms) of the bin holding the ``percent``-th percentile (NaN: empty)."""
        if self.count == 0:
            return math.nan
        rank = max(1, math.ceil(self.count * percent / 100.0))
        index = int(np.searchsorted(np.cumsum(self._counts), rank))
        if index == len(self._counts) - 1:  # beyond RANGE_MS: all that is known is the maximum
            return self.maximum_ms
        return min((index + 1) * BIN_MS, self.maximum_ms)

    def summary(self) -> str:
        """One line: count, median, p99, maximum."""
        if self.count == 0:
            return "no steps"
        return (f"{self.count} steps: median {self.percentile(50):.2f} ms, "
                f"p99 {self.percentile(99):.2f} ms, max {self.maximum_ms:.2f} ms")
