# SPDX-License-Identifier: Apache-2.0
"""`mpc-tracker identify`: the actuators of known plants recovered from their bags.

The bags are the project's own offline runs (the MPC on a track from rest, CommonRoad KS and
ST plants with a speed loop, a steering servo and an actuation delay), written as a ROS run's
bag. Each plant's bag is made once per module.
"""

from __future__ import annotations

import dataclasses
import json
import math
import shutil
from pathlib import Path

import numpy as np
import pytest
import yaml
from bag_helpers import REPO

from mpc_tracker.analysis.evaluation import steering_from_commands
from mpc_tracker.analysis.identification import (
    KINEMATIC_LATERAL_ACCELERATION,
    NotIdentifiableError,
    identify,
    read_bag_series,
)
from mpc_tracker.bag import BagError, BagReader, BagWriter
from mpc_tracker.bag.metadata import qos_from_spec
from mpc_tracker.bag.serialization import BAG_MESSAGES, definition, serialize, typestore
from mpc_tracker.cli import main
from mpc_tracker.commands.common import load_values
from mpc_tracker.control.model import VehicleGeometry
from mpc_tracker.params import load_parameter_file, resolve
from mpc_tracker.sim.experiment import run_track
from mpc_tracker.sim.offline_bag import write_offline_bag
from mpc_tracker.sim.plants import plant_options_from
from mpc_tracker.topics import ACKERMANN_COMMAND, ANTENNA_FRAME, COMMAND_VELOCITY, ODOMETRY

CONSTANTS = ("speed_time_constant", "steering_time_constant", "delay_compensation")


@dataclasses.dataclass(frozen=True)
class KnownPlant:
    """A CommonRoad plant with known actuators, driven by the MPC along a track from rest."""

    model: str
    vehicle: int
    track: str
    speed: float  # m/s path speed
    speed_time_constant: float  # s
    steering_time_constant: float  # s
    delay: float  # s
    speed_scale: float = 1.0

    @property
    def params(self) -> Path:
        return REPO / "config" / f"vehicle_{self.vehicle}.yaml"

    def values(self) -> dict:
        values = load_values(self.params)
        values.update(plant_model=self.model, plant_speed_time_constant=self.speed_time_constant,
                      plant_steering_time_constant=self.steering_time_constant,
                      plant_actuation_delay=self.delay, plant_speed_scale=self.speed_scale)
        return values

    def true_constants(self) -> dict[str, float]:
        return {"speed_time_constant": self.speed_time_constant,
                "steering_time_constant": self.steering_time_constant,
                "delay_compensation": self.delay}


PLANTS = {
    "ks_s_curve": KnownPlant("ks", 2, "s_curve", 5.0, 0.3, 0.15, 0.1),
    "st_lane_change": KnownPlant("st", 2, "lane_change", 6.0, 0.5, 0.1, 0.2),
    "st_vehicle1_slow_servo": KnownPlant("st", 1, "s_curve", 4.0, 0.1, 0.4, 0.0,
                                         speed_scale=0.95),
    "ks_vehicle3_rate_limited": KnownPlant("ks", 3, "lane_change", 8.0, 0.2, 0.25, 0.05),
}


def straight_track(directory: Path) -> str:
    path = directory / "straight.csv"
    path.write_text("x,y\n" + "".join(f"{x:.1f},0.0\n" for x in np.arange(0.0, 60.01, 0.5)))
    return f"file:{path}"


@pytest.fixture(scope="module")
def plant_bag(tmp_path_factory):
    """``plant_bag(name)``: the bag of PLANTS[name]'s run (or "straight"), made once."""
    made: dict[str, Path] = {}

    def make(name: str) -> Path:
        if name not in made:
            directory = tmp_path_factory.mktemp(name)
            if name == "straight":
                plant, track = PLANTS["ks_s_curve"], straight_track(directory)
            else:
                plant, track = PLANTS[name], PLANTS[name].track
            run = run_track(track, plant.values(), "mpc", plant.speed)
            write_offline_bag(directory / "bag", run, run.values, plant_options_from(run.values))
            made[name] = directory / "bag"
        return made[name]

    return make


def run_cli(capsys, *args) -> tuple[int, str, str]:
    code = main([str(a) for a in args])
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def assert_one_line_error(code: int, err: str, expected: str) -> None:
    assert code == 2, err
    assert "Traceback" not in err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("mpc-tracker identify: error: "), err
    assert expected in lines[0], err


def assert_close(value: float, true: float, name: str) -> None:
    """Within 10 %; a true value of 0 within 0.01 (s, the delay)."""
    if true == 0.0:
        assert abs(value) <= 0.01, f"{name}: {value} for 0"
    else:
        assert value == pytest.approx(true, rel=0.10), f"{name}: {value} for {true}"


# -- recovery ----------------------------------------------------------------------------------
@pytest.mark.parametrize("name", list(PLANTS))
def test_known_plants_are_recovered_within_ten_percent(plant_bag, tmp_path, capsys, name):
    plant = PLANTS[name]
    out = tmp_path / "vehicle.yaml"
    code, printed, err = run_cli(capsys, "identify", plant_bag(name), "--params", plant.params,
                                 "--out", out)
    assert code == 0, err
    report = json.loads((tmp_path / "vehicle.identify.json").read_text())
    fitted = {name: entry["value"] for name, entry in report["parameters"].items()}
    print(name, {k: round(v, 4) for k, v in fitted.items()}, report["residual"])
    for constant, true in plant.true_constants().items():
        assert_close(fitted[constant], true, constant)
        assert 0.0 < report["parameters"][constant]["std"] < 0.1 * max(true, 0.1)
    assert fitted["speed_scale"] == pytest.approx(plant.speed_scale, rel=0.01)
    assert abs(fitted["steering_offset"]) < 0.002
    # The report names each value with its confidence and the residual.
    for constant in CONSTANTS:
        assert any(line.split()[0] == constant and "+-" in line for line in printed.splitlines())
    assert "fit residual: speed rms" in printed
    # The file is a parameter file the controller takes, with the values rounded.
    loaded = load_parameter_file(out, "controller")
    assert sorted(loaded) == sorted(CONSTANTS)
    for constant in CONSTANTS:
        assert loaded[constant] == round(fitted[constant], 3)
    assert "speed_scale" in out.read_text() and "steering_offset" in out.read_text()
    resolve({**load_values(plant.params), **loaded})


def test_the_confidence_covers_the_true_values_on_noisy_twist(plant_bag):
    """With wheel-speed and yaw-rate noise the values move, within their standard deviations.

    (One 24 s lane change with 0.01 rad/s of yaw-rate noise pins the 0.1 s servo only to about
    +- 0.01 s: longer or more bags narrow it.)
    """
    plant = PLANTS["st_lane_change"]
    values = plant.values()
    geometry = VehicleGeometry.from_parameters(values)
    series = read_bag_series(plant_bag("st_lane_change"), geometry)
    rng = np.random.default_rng(3)
    noisy = dataclasses.replace(
        series, speeds=series.speeds + rng.normal(0.0, 0.05, len(series.times)),
        yaw_rates=series.yaw_rates + rng.normal(0.0, 0.01, len(series.times)))
    result = identify([noisy], geometry.wheelbase,
                      acceleration_limit=values["acceleration_limit"],
                      steering_rate_limit=values["steering_rate_limit"])
    assert result.speed_rms == pytest.approx(0.05, rel=0.2)
    assert result.yaw_rate_rms == pytest.approx(0.01, rel=0.2)
    for constant, true in plant.true_constants().items():
        estimate = result.estimates[constant]
        assert estimate.std > 0.0
        print(constant, f"{estimate.value:.4f} +- {estimate.std:.4f} (true {true})")
        assert abs(estimate.value - true) <= 4.0 * estimate.std, (constant, estimate)
        assert estimate.std < 0.25 * max(true, 0.1)


# -- refusals ----------------------------------------------------------------------------------
def test_a_straight_line_gives_no_servo_constant(plant_bag, tmp_path, capsys):
    plant = PLANTS["ks_s_curve"]
    bag = plant_bag("straight")
    out = tmp_path / "vehicle.yaml"
    code, _, err = run_cli(capsys, "identify", bag, "--params", plant.params, "--out", out)
    assert_one_line_error(code, err, "cannot identify steering_time_constant: the bag is a "
                                     "straight line")
    assert "record turns" in err and "--only" in err
    assert list(tmp_path.iterdir()) == []
    # Asked for the rest only, it fits them (the start from rest excites the speed loop).
    only = "speed_time_constant,delay_compensation,speed_scale,steering_offset"
    code, printed, err = run_cli(capsys, "identify", bag, "--params", plant.params, "--out",
                                 out, "--only", only)
    assert code == 0, err
    loaded = load_parameter_file(out, "controller")
    assert sorted(loaded) == ["delay_compensation", "speed_time_constant"]
    assert_close(loaded["speed_time_constant"], plant.speed_time_constant, "speed")
    assert_close(loaded["delay_compensation"], plant.delay, "delay")
    assert "steering_time_constant" in printed and "held, not fitted" in printed


def test_a_constant_speed_gives_no_speed_constant(plant_bag):
    """The part of a bag after the start (the speed held) refuses the speed constant."""
    plant = PLANTS["st_lane_change"]
    geometry = VehicleGeometry.from_parameters(plant.values())
    series = read_bag_series(plant_bag("st_lane_change"), geometry)
    # The lane changes at the cruise speed: after the start, before the stop at the end.
    cruising = series.command_times[np.abs(series.commands[:, 0] - plant.speed) < 0.01]
    start, end = cruising[0] + 2.0, cruising[-1]
    keep = (series.times >= start) & (series.times <= end)
    commands = (series.command_times >= start - 1.0) & (series.command_times <= end)
    cruise = dataclasses.replace(
        series, times=series.times[keep], speeds=series.speeds[keep],
        yaw_rates=series.yaw_rates[keep], poses=series.poses[keep],
        command_times=series.command_times[commands], commands=series.commands[commands])
    assert np.ptp(cruise.commands[:, 0]) < 0.5
    with pytest.raises(NotIdentifiableError) as refused:
        identify([cruise], geometry.wheelbase)
    assert list(refused.value.reasons) == ["speed_time_constant"]
    assert "start from rest" in refused.value.reasons["speed_time_constant"]
    result = identify([cruise], geometry.wheelbase,
                      fit=("steering_time_constant", "delay_compensation", "steering_offset"),
                      held={"speed_time_constant": plant.speed_time_constant})
    assert_close(result.value("steering_time_constant"), plant.steering_time_constant, "servo")
    assert_close(result.value("delay_compensation"), plant.delay, "delay")


def test_a_bag_of_a_car_at_rest_identifies_nothing(plant_bag):
    plant = PLANTS["ks_s_curve"]
    geometry = VehicleGeometry.from_parameters(plant.values())
    series = read_bag_series(plant_bag("ks_s_curve"), geometry)
    first = series.times < 1.0
    still = dataclasses.replace(series, times=series.times[first],
                                speeds=series.speeds[first], yaw_rates=series.yaw_rates[first],
                                poses=series.poses[first])
    with pytest.raises(NotIdentifiableError) as refused:
        identify([still], geometry.wheelbase)
    assert sorted(refused.value.reasons) == sorted(
        ("speed_time_constant", "steering_time_constant", "delay_compensation",
         "steering_offset", "speed_scale"))
    message = str(refused.value)
    assert message.count("cannot identify") == 1 and "record it driving" in message


# -- Ackermann commands -----------------------------------------------------------------------
def ackermann_types() -> None:
    """ackermann_msgs in the typestore: installed (make test sources it), else from interfaces/."""
    try:
        definition(ACKERMANN_COMMAND.message_type)
    except BagError:
        from rosbags.typesys import get_types_from_msg

        types = {}
        for name in ("AckermannDrive", "AckermannDriveStamped"):
            text = (REPO / "interfaces" / "ackermann_msgs" / "msg" / f"{name}.msg").read_text()
            types.update(get_types_from_msg(text, f"ackermann_msgs/msg/{name}"))
        typestore().register(types)


def ackermann_copy(source: Path, target: Path, wheelbase: float, offset: float) -> Path:
    """The run's odometry, and its commands as AckermannDriveStamped on ackermann_cmd only.

    The recorded steering is ``offset`` less than the wheels were told: a car whose wheels
    point ``offset`` rad more to the left than commanded.
    """
    ackermann_types()
    with BagReader(source) as reader:
        stamps, twists, odometry = [], [], []
        for message, msg in reader.decoded(["/cmd_vel", "/odom"]):
            if message.topic == "/cmd_vel":
                stamps.append(message.log_time_ns)
                twists.append([msg.twist.linear.x, msg.twist.angular.z])
            else:
                odometry.append(message)
    commands = steering_from_commands(np.array(twists), wheelbase, math.nan)
    commands[:, 1] = np.where(np.isnan(commands[:, 1]), commands[~np.isnan(commands[:, 1]), 1][0],
                              commands[:, 1])
    with BagWriter(target, flush_period=None) as writer:
        writer.add_topic("/odom", ODOMETRY.message_type, [qos_from_spec(ODOMETRY.qos)])
        writer.add_topic("/ackermann_cmd", ACKERMANN_COMMAND.message_type,
                         [qos_from_spec(ACKERMANN_COMMAND.qos)])
        queue = sorted([(m.log_time_ns, 0, "/odom", m.data) for m in odometry]
                       + [(stamp, 1, "/ackermann_cmd", serialize(BAG_MESSAGES.ackermann(
                           stamp, ANTENNA_FRAME, np.array([v, steering - offset]))))
                          for stamp, (v, steering) in zip(stamps, commands, strict=True)])
        for stamp, _, topic, data in queue:
            writer.write(topic, stamp, data)
    return target


def test_ackermann_command_bags_are_identified_with_their_steering_offset(plant_bag, tmp_path,
                                                                          capsys):
    plant = PLANTS["ks_s_curve"]
    geometry = VehicleGeometry.from_parameters(plant.values())
    bag = ackermann_copy(plant_bag("ks_s_curve"), tmp_path / "ackermann", geometry.wheelbase,
                         offset=0.02)
    assert COMMAND_VELOCITY.name not in {t.rsplit("/", 1)[-1] for t in BagReader(bag).topics}
    out = tmp_path / "out" / "vehicle.yaml"
    out.parent.mkdir()
    code, printed, err = run_cli(capsys, "identify", bag, "--params", plant.params, "--out", out)
    assert code == 0, err
    assert "/ackermann_cmd (AckermannDriveStamped)" in printed
    report = json.loads((out.parent / "vehicle.identify.json").read_text())
    fitted = {name: entry["value"] for name, entry in report["parameters"].items()}
    for constant, true in plant.true_constants().items():
        assert_close(fitted[constant], true, constant)
    assert fitted["steering_offset"] == pytest.approx(0.02, rel=0.10)
    assert "steering_offset: 0.0200" in out.read_text()


def bag_without_twist(source: Path, target: Path) -> Path:
    """The run's commands, and its odometry with the twist zeroed (a GPS-only odometry)."""
    with BagReader(source) as reader:
        with BagWriter(target, flush_period=None) as writer:
            for topic in (COMMAND_VELOCITY, ODOMETRY):
                writer.add_topic(f"/{topic.name}", topic.message_type, [qos_from_spec(topic.qos)])
            for message, msg in reader.decoded(["/cmd_vel", "/odom"]):
                data = message.data
                if message.topic == "/odom":
                    pose = msg.pose.pose
                    data = serialize(BAG_MESSAGES.odometry(
                        message.log_time_ns, msg.header.frame_id, msg.child_frame_id,
                        (pose.position.x, pose.position.y, 2.0 * math.atan2(pose.orientation.z,
                                                                             pose.orientation.w)),
                        (0.0, 0.0, 0.0)))
                writer.write(message.topic, message.log_time_ns, data)
    return target


def test_odometry_without_a_twist_is_identified_from_its_poses(plant_bag, tmp_path, capsys):
    """Speed and yaw rate differentiated from the poses, the model averaged the same way."""
    plant = PLANTS["ks_s_curve"]
    bag = bag_without_twist(plant_bag("ks_s_curve"), tmp_path / "bag")
    out = tmp_path / "vehicle.yaml"
    code, printed, err = run_cli(capsys, "identify", bag, "--params", plant.params, "--out", out)
    assert code == 0, err
    assert "differentiated from poses" in printed
    loaded = load_parameter_file(out, "controller")
    for constant, true in plant.true_constants().items():
        assert_close(loaded[constant], true, constant)


# -- closed loop -------------------------------------------------------------------------------
def test_a_run_with_the_identified_yaml_is_as_accurate_as_with_the_true_values(
        plant_bag, tmp_path, capsys):
    """Identified on the lane change; driven on the S-curve with either set of constants."""
    plant = PLANTS["st_lane_change"]
    out = tmp_path / "identified.yaml"
    code, _, err = run_cli(capsys, "identify", plant_bag("st_lane_change"), "--params",
                           plant.params, "--out", out)
    assert code == 0, err
    identified = load_parameter_file(out, "controller")

    def drive(constants: dict, duration: float | None = None) -> dict:
        values = {**plant.values(), **constants}
        return run_track("s_curve", values, "mpc", 6.0, compensate_delay=False,
                         duration=duration).metrics

    true_run, identified_run = drive(plant.true_constants()), drive(identified)
    assert true_run["goal_reached"] and identified_run["goal_reached"]
    with_true, with_identified = true_run["cross_track_rms_m"], identified_run["cross_track_rms_m"]
    shipped = {name: load_values(plant.params)[name] for name in CONSTANTS}
    shipped_run = drive(shipped, true_run["duration_s"])  # for comparison, as long
    print(f"cross-track rms: true constants {with_true:.5f} m, identified {with_identified:.5f} "
          f"m; {plant.params.name}'s {shipped}: {shipped_run['cross_track_rms_m']:.5f} m over "
          "the same time")
    assert with_identified == pytest.approx(with_true, rel=0.10)


# -- bad input ---------------------------------------------------------------------------------
def bag_without(source: Path, target: Path, skipped: str) -> Path:
    with BagReader(source) as reader:
        with BagWriter(target, flush_period=None) as writer:
            kept = [t for t in reader.metadata.topics if t.name != skipped]
            for topic in kept:
                writer.add_topic(topic.name, topic.message_type,
                                 list(topic.offered_qos_profiles), definition(topic.message_type))
            for message in reader.messages([t.name for t in kept]):
                writer.write(message.topic, message.log_time_ns, message.data)
    return target


def corrupt_copy(source: Path, target: Path, truncate: bool) -> Path:
    shutil.copytree(source, target)
    mcap_file = next(target.glob("*.mcap"))
    data = bytearray(mcap_file.read_bytes())
    if truncate:
        data = data[: len(data) // 2]
    else:
        for i in range(len(data) // 3, len(data) // 3 + 64):
            data[i] ^= 0xFF
    mcap_file.write_bytes(bytes(data))
    return target


@pytest.mark.parametrize("case, expected", [
    ("missing", "does not exist"),
    ("no_commands", "has no command"),
    ("no_odometry", "has no odometry"),
    ("corrupt", "cannot read bag"),
    ("truncated", "truncated"),
    ("not_a_bag", "not a rosbag2 bag"),
    ("out_directory_missing", "does not exist"),
    ("out_is_a_directory", "is a directory"),
    ("dynamic", "--dynamic (cornering stiffnesses) is not supported"),
    ("bad_only", "--only takes names among"),
])
def test_bad_input_is_one_line_exit_2_and_writes_nothing(plant_bag, tmp_path, capsys, case,
                                                         expected):
    source = plant_bag("ks_s_curve")
    inputs = tmp_path / "inputs"
    inputs.mkdir()
    outputs = tmp_path / "outputs"
    outputs.mkdir()
    out, extra, bag = outputs / "vehicle.yaml", [], source
    if case == "missing":
        bag = inputs / "nope"
    elif case == "no_commands":
        bag = bag_without(source, inputs / "bag", "/cmd_vel")
    elif case == "no_odometry":
        bag = bag_without(bag_without(source, inputs / "a", "/odom"), inputs / "bag",
                          "/simulator/ground_truth")
    elif case in ("corrupt", "truncated"):
        bag = corrupt_copy(source, inputs / "bag", truncate=case == "truncated")
    elif case == "not_a_bag":
        bag = inputs / "notes.mcap"
        bag.write_text("hello")
    elif case == "out_directory_missing":
        out = outputs / "missing" / "vehicle.yaml"
    elif case == "out_is_a_directory":
        out = outputs
    elif case == "dynamic":
        extra = ["--dynamic"]
    elif case == "bad_only":
        extra = ["--only", "speed_time_constant,wheelbase"]
    code, _, err = run_cli(capsys, "identify", bag, "--params", PLANTS["ks_s_curve"].params,
                           "--out", out, *extra)
    assert_one_line_error(code, err, expected)
    assert list(outputs.iterdir()) == []


def test_a_failed_write_leaves_neither_file(plant_bag, tmp_path, capsys, monkeypatch):
    import mpc_tracker.commands.identify as command

    real = command.os.replace
    calls = []

    def failing_replace(source, target):
        calls.append(target)
        if len(calls) == 1:
            raise OSError(28, "No space left on device")
        real(source, target)

    monkeypatch.setattr(command.os, "replace", failing_replace)
    code, _, err = run_cli(capsys, "identify", plant_bag("ks_s_curve"), "--params",
                           PLANTS["ks_s_curve"].params, "--out", tmp_path / "vehicle.yaml")
    assert_one_line_error(code, err, "No space left on device")
    assert list(tmp_path.iterdir()) == []


def test_the_parameter_file_is_yaml_with_one_wildcard_section(plant_bag, tmp_path, capsys):
    out = tmp_path / "vehicle.yaml"
    code, _, err = run_cli(capsys, "identify", plant_bag("ks_s_curve"), "--out", out)
    assert code == 0, err  # the geometry from the parameters recorded in the bag
    document = yaml.safe_load(out.read_text())
    assert list(document) == ["/**"]
    assert sorted(document["/**"]["ros__parameters"]) == sorted(CONSTANTS)


def test_hard_turns_where_the_tyres_slip_are_left_out_of_the_fit(plant_bag):
    """Beyond KINEMATIC_LATERAL_ACCELERATION a car's yaw rate lags its kinematic one.

    A tyre turns only by slipping: as on CommonRoad's MB plants (docs/identify.md), the yaw
    rate falls short of v tan(delta) / L, the more the harder it turns (understeer). Here the
    KS drive's yaw rate beyond the limit is so reduced, by 1 / (1 + 0.5 (|v w| - limit)), which
    keeps the samples beyond it beyond it (the fit would read it as a servo that lags);
    left out, the constants are still those of the plant.
    """
    plant = PLANTS["ks_vehicle3_rate_limited"]
    geometry = VehicleGeometry.from_parameters(plant.values())
    series = read_bag_series(plant_bag("ks_vehicle3_rate_limited"), geometry)
    hard = ~series.kinematic
    assert 0.05 < np.mean(hard[series.moving]) < 0.5  # the lane change at 8 m/s turns hard
    beyond = np.abs(series.speeds * series.yaw_rates) - KINEMATIC_LATERAL_ACCELERATION
    slid = dataclasses.replace(
        series, yaw_rates=series.yaw_rates / (1.0 + 0.5 * np.clip(beyond, 0.0, None)))
    assert np.array_equal(~slid.kinematic, hard)
    result = identify([slid], geometry.wheelbase,
                      acceleration_limit=float(plant.values()["acceleration_limit"]),
                      steering_rate_limit=float(plant.values()["steering_rate_limit"]))
    assert result.turning == int(np.count_nonzero(hard))
    for constant, true in plant.true_constants().items():
        assert_close(result.value(constant), true, constant)


def test_a_bag_that_only_turns_hard_is_refused(plant_bag):
    """All motion beyond the kinematic limit: nothing left to fit, said so (not a wrong fit)."""
    plant = PLANTS["ks_s_curve"]
    geometry = VehicleGeometry.from_parameters(plant.values())
    series = read_bag_series(plant_bag("ks_s_curve"), geometry)
    hard = 1.5 * KINEMATIC_LATERAL_ACCELERATION / np.maximum(np.abs(series.speeds), 0.1)
    turning = dataclasses.replace(series, yaw_rates=hard)
    with pytest.raises(NotIdentifiableError) as refused:
        identify([turning], geometry.wheelbase)
    message = str(refused.value)
    assert message.count("cannot identify") == 1 and "turns harder than 1 m/s^2" in message
    assert "record gentler turns" in message
