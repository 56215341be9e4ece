# SPDX-License-Identifier: Apache-2.0
"""Simulation without ROS: plants, named scenarios and tracks, baselines and offline runs."""
