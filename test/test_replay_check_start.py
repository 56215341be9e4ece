# SPDX-License-Identifier: Apache-2.0
"""replay-check reproduces a lockstep run whose robot starts slow and steered.

A robot that starts at 0.03 m/s with 0.3 rad steering is below the start rule's standstill
speed: the controller node starts its rate limits with the steering at 0, and replay-check,
driving the same control loop, must make the same decision (it used to start from 0.3 rad
and fail by 0.3).
"""

from __future__ import annotations

from pathlib import Path

import pytest
from ros_processes import ros_environment

from mpc_tracker.analysis.evaluation import load_run
from mpc_tracker.analysis.replay_check import replay_check
from mpc_tracker.commands.common import load_values
from mpc_tracker.commands.ros_domain import acquire_domain_id
from mpc_tracker.commands.run import (
    installed_prefix,
    node_overrides,
    start_nodes,
    start_run_recorder,
    stop_nodes,
    wait_for_recorder,
    wait_for_simulator,
)
from mpc_tracker.control.control_loop import START_SPEED
from mpc_tracker.params import load_parameter_file, resolve

DURATION = 8.0  # s of simulated time
START = {"initial_speed": 0.03, "initial_steering": 0.3}


@pytest.fixture(scope="module")
def slow_steered_bag(tmp_path_factory) -> Path:
    assert START["initial_speed"] < START_SPEED
    out = tmp_path_factory.mktemp("slow_start")
    prefix = installed_prefix()
    params = prefix / "share" / "mpc_tracker" / "config" / "params.yaml"
    values = load_values(params, "controller")
    overrides, _ = node_overrides("study3", "lockstep", DURATION, 1.0 / values["step_time"],
                                  out, values)
    overrides["simulator"].update(START, lockstep_timeout=60.0)
    lease = acquire_domain_id()
    env = ros_environment(lease.domain_id)
    nodes = []
    try:
        nodes = [start_run_recorder(prefix, out, "lockstep", values, "study3", env,
                                    out / "logs")]
        nodes += start_nodes(prefix, params, overrides, env, out / "logs",
                             ("controller", "simulator"))
        wait_for_recorder(nodes)
        nodes += start_nodes(prefix, params, overrides, env, out / "logs", ("path_publisher",))
        wait_for_simulator(nodes, 120.0)
        wait_for_recorder(nodes, ("path",))
    finally:
        stop_nodes(nodes)
        lease.release()
    return out / "bag"


def test_replay_check_of_a_slow_steered_lockstep_start_passes(slow_steered_bag):
    run = load_run(slow_steered_bag)
    values = resolve(load_parameter_file(
        installed_prefix() / "share" / "mpc_tracker" / "config" / "params.yaml", "controller"))
    result = replay_check(run, values, 1e-6)
    assert result.compared >= int(0.9 * DURATION / values["step_time"])
    assert result.passed, (result.speed.describe("m/s"), result.steering.describe("rad"))
