# SPDX-License-Identifier: Apache-2.0
"""Every step's latency in a fixed histogram: percentiles to one bin, the maximum exact."""

from __future__ import annotations

import math

import numpy as np

from mpc_tracker.analysis.latency_histogram import BIN_MS, RANGE_MS, LatencyHistogram


def test_percentiles_match_numpy_to_one_bin_and_the_maximum_is_exact() -> None:
    rng = np.random.default_rng(3)
    latencies = rng.lognormal(mean=0.3, sigma=0.5, size=20_000)  # ms
    histogram = LatencyHistogram()
    for value in latencies:
        histogram.add(float(value))
    assert histogram.count == latencies.size
    for percent in (50, 90, 99):
        expected = np.percentile(latencies, percent)
        assert abs(histogram.percentile(percent) - expected) <= BIN_MS + 1e-12
    assert histogram.maximum_ms == latencies.max()
    assert "20000 steps: median" in histogram.summary()


def test_values_beyond_the_range_count_in_the_last_bin_and_bad_values_are_dropped() -> None:
    histogram = LatencyHistogram()
    for value in (1.0, 2.0 * RANGE_MS, math.nan, -1.0):
        histogram.add(value)
    assert histogram.count == 2
    assert histogram.maximum_ms == 2.0 * RANGE_MS
    assert histogram.percentile(100) == 2.0 * RANGE_MS  # capped by the exact maximum
    assert LatencyHistogram().summary() == "no steps"
    assert math.isnan(LatencyHistogram().percentile(50))
