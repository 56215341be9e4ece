# SPDX-License-Identifier: Apache-2.0
"""The control core: model, MPC, path reference, estimator, tracker and the control loop.

No ROS here: every decision about a message lives in
:mod:`mpc_tracker.control.control_loop`, and the nodes only translate messages to and from it.
"""
