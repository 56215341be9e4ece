# SPDX-License-Identifier: Apache-2.0
"""command_type: twist_stamped (the default, TwistStamped), twist (unstamped Twist), offline.

Jazzy's Nav2 (velocity_smoother, twist_mux) takes unstamped geometry_msgs/Twist on cmd_vel;
``twist`` sends that, ``twist_stamped`` what ``twist`` meant before. Here: the schema, the
refusals before anything starts (lockstep needs stamps), and a bag whose cmd_vel is Twist read
back by evaluate, plot, bag info and identify (replay-check refuses it in one line). The DDS
side is test_nodes_twist_commands.py.
"""

from __future__ import annotations

import math
import shutil
from pathlib import Path

import numpy as np
import pytest
from bag_helpers import DATA
from cli_helpers import cli, one_line_error, parameter_file

from mpc_tracker.analysis.evaluation import (
    OdometrySample,
    commands_by_arrival,
    commands_by_send_time,
)
from mpc_tracker.bag import BagReader, BagWriter
from mpc_tracker.bag.metadata import qos_from_spec
from mpc_tracker.bag.serialization import BAG_MESSAGES, serialize
from mpc_tracker.cli import main
from mpc_tracker.params import SCHEMA_BY_NAME, ParameterError, defaults, validate
from mpc_tracker.topics import (
    ACKERMANN_COMMAND,
    COMMAND_VELOCITY,
    COMMAND_VELOCITY_UNSTAMPED,
    ODOMETRY,
    command_specs,
    lockstep_refusal,
)

LOCKSTEP_REFUSAL = ("lockstep needs stamped commands: command_type twist_stamped, ackermann "
                    "or both")








# -- the schema ------------------------------------------------------------------------------
def test_twist_stamped_is_the_default_and_the_simulator_has_the_parameter_too():
    spec = SCHEMA_BY_NAME["command_type"]
    assert defaults()["command_type"] == "twist_stamped"
    assert spec.choices == ("twist_stamped", "twist", "ackermann", "both")
    assert set(spec.nodes) == {"controller", "simulator"}
    assert defaults("simulator")["command_type"] == "twist_stamped"
    with pytest.raises(ParameterError, match="not one of"):
        validate({"command_type": "twiststamped"})


def test_each_command_type_names_its_topics_and_types():
    assert command_specs("twist_stamped") == (COMMAND_VELOCITY,)
    assert command_specs("twist") == (COMMAND_VELOCITY_UNSTAMPED,)
    assert COMMAND_VELOCITY_UNSTAMPED.message_type == "geometry_msgs/msg/Twist"
    assert COMMAND_VELOCITY_UNSTAMPED.name == COMMAND_VELOCITY.name == "cmd_vel"
    assert command_specs("ackermann") == (ACKERMANN_COMMAND,)
    assert command_specs("both") == (COMMAND_VELOCITY, ACKERMANN_COMMAND)  # stamped, as before


def test_only_unstamped_commands_in_lockstep_are_refused():
    assert lockstep_refusal("lockstep", "twist").startswith(LOCKSTEP_REFUSAL)
    assert lockstep_refusal("realtime", "twist") == ""
    for kind in ("twist_stamped", "ackermann", "both"):
        assert lockstep_refusal("lockstep", kind) == ""


# -- mpc-tracker run refuses before anything starts ------------------------------------------
def test_run_in_lockstep_with_unstamped_twist_is_one_line_exit_2(tmp_path, capsys):
    params = parameter_file(tmp_path / "twist.yaml", command_type="twist")
    code, out, err = cli(capsys, "run", "--scenario", "study3", "--params", params,
                         "--out", tmp_path / "out")
    line = one_line_error(code, err)
    assert LOCKSTEP_REFUSAL in line and "--mode realtime" in line
    assert not (tmp_path / "out").exists()  # nothing started, nothing written


def test_run_whose_simulator_listens_for_another_type_is_one_line_exit_2(tmp_path, capsys):
    params = parameter_file(tmp_path / "split.yaml", {
        "controller": {"ros__parameters": {"command_type": "twist"}},
        "simulator": {"ros__parameters": {"command_type": "twist_stamped"}}})
    code, out, err = cli(capsys, "run", "--scenario", "study3", "--mode", "realtime",
                         "--params", params, "--out", tmp_path / "out")
    line = one_line_error(code, err)
    assert "command_type twist for the controller but twist_stamped for the simulator" in line
    assert not (tmp_path / "out").exists()


# -- a bag whose cmd_vel is unstamped Twist --------------------------------------------------
@pytest.fixture(scope="module")
def simulated(tmp_path_factory) -> dict[str, Path]:
    """``simulate`` of study run 3 with twist_stamped and with twist: the bags."""
    root = tmp_path_factory.mktemp("twist_simulate")
    bags = {}
    for kind in ("twist_stamped", "twist"):
        params = parameter_file(root / f"{kind}.yaml", command_type=kind)
        assert main(["simulate", "--scenario", "study3", "--duration", "8", "--params",
                     str(params), "--out", str(root / kind)]) == 0
        bags[kind] = root / kind / "bag"
    return bags


def test_simulate_writes_unstamped_twist_on_cmd_vel(simulated):
    with BagReader(simulated["twist"]) as reader:
        assert reader.topics["/cmd_vel"].message_type == "geometry_msgs/msg/Twist"
        sent = [msg for _, msg in reader.decoded(["/cmd_vel"])]
    assert len(sent) == 80
    assert not hasattr(sent[0], "header")
    assert max(msg.linear.x for msg in sent) > 0.4


def test_evaluate_reads_unstamped_commands_as_the_stamped_ones(simulated, capsys):
    metrics = {}
    for kind, bag in simulated.items():
        code, out, err = cli(capsys, "evaluate", bag)
        assert code == 0, err
        metrics[kind] = [line for line in out.splitlines()
                         if not line.startswith("solve_time_ms")]  # timed anew
    assert len(metrics["twist"]) >= 6
    assert metrics["twist"] == metrics["twist_stamped"]
    assert any(line.startswith("constraint_violations: 0") for line in metrics["twist"])


def test_plot_writes_the_figure_of_an_unstamped_bag(simulated, tmp_path, capsys):
    code, out, err = cli(capsys, "plot", simulated["twist"], "--out", tmp_path / "p.png")
    assert code == 0, err
    assert (tmp_path / "p.png").stat().st_size > 10_000


def test_bag_info_says_the_commands_are_unstamped(simulated, capsys):
    code, out, err = cli(capsys, "bag", "info", simulated["twist"])
    assert code == 0, err
    assert ("Commands:     /cmd_vel (geometry_msgs/msg/Twist: command_type twist in the run's "
            "parameters, unstamped: matched to steps by send or receive time)") in out


def test_replay_check_refuses_unstamped_commands_in_one_line(simulated, capsys):
    code, out, err = cli(capsys, "replay-check", simulated["twist"], "--tolerance", "0")
    line = one_line_error(code, err)
    assert "unstamped geometry_msgs/msg/Twist" in line
    assert "no controller step records with send times" in line  # simulate writes none
    assert "command_type twist_stamped, ackermann or both" in line


def test_a_bag_from_before_twist_stamped_still_reads_as_stamped(capsys, tmp_path):
    """Bags from before twist_stamped store ``command_type: twist``, which then meant
    TwistStamped: the golden bag as such a bag recorded it (the parameter as it was then)."""
    bag = tmp_path / "bag"
    shutil.copytree(DATA / "study3_lockstep" / "bag", bag)
    metadata = bag / "metadata.yaml"
    text = metadata.read_text()
    assert text.count('"command_type": "twist_stamped"') == 1
    metadata.write_text(text.replace('"command_type": "twist_stamped"', '"command_type": "twist"'))
    code, out, err = cli(capsys, "bag", "info", bag)
    assert code == 0, err
    assert ("Commands:     /cmd_vel (geometry_msgs/msg/TwistStamped: command_type twist in the "
            "run's parameters)") in out
    # The default tolerance (1e-6), as the golden bags' own replay test: the bag was recorded
    # on another machine, and OSQP's and numpy's last bits follow the CPU's vector units
    # (6.6e-10 m/s on an AVX-512 machine). A misread command type is off by a whole step.
    code, out, err = cli(capsys, "replay-check", bag)
    assert code == 0, out + err
    assert "ok: largest" in out and "compared 150 commands" in out


def test_unstamped_commands_answer_the_odometry_logged_before_them():
    def odometry(log_time: int, stamp: int) -> OdometrySample:
        return OdometrySample(log_time, stamp, "map", "gps_link", np.zeros(3), np.zeros(3))

    steps = [odometry(100, 1000), odometry(200, 2000), odometry(300, 3000)]
    commands = [(50, np.array([9.0, 9.0])),  # before any odometry: answers none
                (100, np.array([1.0, 0.0])),  # logged with its odometry
                (250, np.array([2.0, 0.0])),
                (260, np.array([2.5, 0.0])),  # a second one for that step: the first counts
                (310, np.array([3.0, 0.0]))]
    keyed = commands_by_arrival(steps, commands)
    assert sorted(keyed) == [1000, 2000, 3000]
    assert [float(keyed[s][0]) for s in (1000, 2000, 3000)] == [1.0, 2.0, 3.0]


def test_with_step_records_each_command_is_matched_to_the_step_that_sent_it():
    """By send times: a command logged after the next odometry still counts for its own step."""
    from mpc_tracker.control.control_loop import Fix
    from mpc_tracker.control.step_record import SILENCE, StepRecord

    def record(stamp: int | None) -> StepRecord:
        fix = None if stamp is None else Fix(stamp, "map", "gps_link", np.zeros(3), (0, 0, 0))
        return StepRecord(0, fix, None, "odometry" if fix is not None else SILENCE)

    # (log time, send time, record): each record sent just after its step's command.
    records = [(900, 110, record(1000)), (901, 210, record(2000)), (902, 260, record(None)),
               (903, 310, record(3000)), (904, 410, record(4000))]
    commands = [(950, 100, np.array([1.0, 0.0])),
                (850, 205, np.array([2.0, 0.0])),  # logged before step 1's odometry even
                (960, 250, np.array([0.0, 0.0])),  # the watchdog's stop (SILENCE): no step
                (970, 290, np.array([9.0, 0.0])),  # a stop sent between two steps ...
                (980, 300, np.array([3.0, 0.0]))]  # ... before step 3's own command
    keyed = commands_by_send_time(records, commands)
    assert sorted(keyed) == [1000, 2000, 3000]  # step 4 sent no command (no path)
    assert [float(keyed[s][0]) for s in (1000, 2000, 3000)] == [1.0, 2.0, 3.0]


def test_identify_reads_unstamped_commands_by_their_log_time(simulated, tmp_path):
    """The same commands, stamped or not, give the same series (log time = stamp offline)."""
    from mpc_tracker.analysis.identification import read_bag_series
    from mpc_tracker.control.model import VehicleGeometry

    geometry = VehicleGeometry.from_parameters(defaults())
    stamped = read_bag_series(simulated["twist_stamped"], geometry)
    unstamped = read_bag_series(simulated["twist"], geometry)
    assert unstamped.command_type == "geometry_msgs/msg/Twist"
    assert stamped.command_type == "geometry_msgs/msg/TwistStamped"
    np.testing.assert_array_equal(unstamped.command_times, stamped.command_times)
    np.testing.assert_array_equal(unstamped.commands, stamped.commands)
    np.testing.assert_array_equal(unstamped.times, stamped.times)


def test_a_robot_bag_of_unstamped_twist_times_commands_by_arrival(tmp_path):
    """As ``ros2 bag record`` of a Jazzy robot leaves it: no parameters, Twist on cmd_vel."""
    from mpc_tracker.analysis.identification import read_bag_series
    from mpc_tracker.control.model import VehicleGeometry

    geometry = VehicleGeometry.from_parameters(defaults())
    bag = tmp_path / "robot"
    with BagWriter(bag, flush_period=None) as writer:
        writer.add_topic("/odom", ODOMETRY.message_type, [qos_from_spec(ODOMETRY.qos)])
        writer.add_topic("/cmd_vel", COMMAND_VELOCITY_UNSTAMPED.message_type,
                         [qos_from_spec(COMMAND_VELOCITY_UNSTAMPED.qos)])
        start = 1_700_000_000 * 10**9
        for k in range(20):
            log_time = start + k * 50_000_000
            writer.write("/odom", log_time, serialize(BAG_MESSAGES.odometry(
                log_time - 3_000_000, "map", "gps_link", (0.5 * k * 0.05, 0.0, 0.0),
                (0.5, 0.0, 0.0))))
            writer.write("/cmd_vel", log_time + 1_000_000, serialize(
                BAG_MESSAGES.unstamped_command(np.array([0.5, 0.1]), geometry.wheelbase)))
    series = read_bag_series(bag, geometry)
    # One clock for both, the recorder's: the commands 1 ms after their odometry (whose
    # stamps are 3 ms before it reached the recorder).
    np.testing.assert_allclose(series.command_times - series.times, 1e-3, atol=1e-6)
    np.testing.assert_allclose(series.commands[:, 1], 0.1, atol=1e-12)
    assert math.isclose(series.times[1] - series.times[0], 0.05, abs_tol=1e-6)
    assert series.command_topic == "/cmd_vel"
