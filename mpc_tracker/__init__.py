# SPDX-License-Identifier: Apache-2.0
"""LTV-MPC path tracking for car-like robots: a ROS-free core and thin ROS 2 Jazzy nodes."""

__version__ = "0.1.0"
