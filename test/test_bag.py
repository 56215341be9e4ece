# SPDX-License-Identifier: Apache-2.0
"""Bags without ROS: what `simulate` writes, what readers see, repair, and bad input."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest
import yaml
from bag_helpers import DATA, REPO, mcap_summary, normalized, read_with_mcap, read_with_rosbags

from mpc_tracker.bag import (
    BagError,
    BagExistsError,
    BagReader,
    BagWriter,
    IncompleteBagError,
    qos_profile,
    repair_bag,
)
from mpc_tracker.bag import serialization as m
from mpc_tracker.bag.metadata import normalize_qos_profiles
from mpc_tracker.bag.repair import scan_mcap
from mpc_tracker.bag.run_bag import RUN_TOPICS
from mpc_tracker.params import load_parameter_file, resolve
from mpc_tracker.sim.experiment import run_study
from mpc_tracker.sim.offline_bag import offline_recording, write_offline_bag
from mpc_tracker.sim.scenarios import STUDY_RUNS

DURATION = 5.0  # s of study run 3: 50 steps


def params() -> dict:
    return resolve(load_parameter_file(REPO / "config" / "params.yaml", "controller"))


@pytest.fixture(scope="module")
def simulate_bag(tmp_path_factory) -> Path:
    """The bag `simulate` writes for 5 s of study run 3."""
    values = params()
    run = run_study("study3", values, DURATION)
    bag = tmp_path_factory.mktemp("simulate") / "study3"
    write_offline_bag(bag, run, values)
    return bag


def string_bag(path: Path, count: int, flush_every: int | None = None, **options) -> BagWriter:
    """An open writer with ``count`` std_msgs/String 'msg i' on /chatter (not closed)."""
    writer = BagWriter(path, flush_period=None, **options).open()
    topic = writer.add_topic("/chatter", "std_msgs/msg/String", [qos_profile()])
    string = m.typestore().types["std_msgs/msg/String"]
    for i in range(count):
        writer.write(topic, 1_000_000 * (i + 1), m.serialize(string(data=f"msg {i}")))
        if flush_every and (i + 1) % flush_every == 0:
            writer.flush()
    return writer


def strings(bag: Path) -> list[str]:
    with BagReader(bag) as reader:
        return [msg.data for _, msg in reader.decoded(["/chatter"])]


# -- what simulate writes --------------------------------------------------------------------
def test_simulate_bag_has_the_topics_types_and_qos_of_a_ros_run(simulate_bag):
    with BagReader(simulate_bag) as reader:
        topics = reader.topics
    for topic in RUN_TOPICS:
        entry = topics[topic.name()]
        assert entry.message_type == topic.spec.message_type
        (profile,) = entry.offered_qos_profiles
        assert profile["reliability"] == ("reliable" if topic.spec.qos.reliable else "best_effort")
        assert profile["durability"] == (
            "transient_local" if topic.spec.qos.transient_local else "volatile")
        assert profile["depth"] == topic.spec.qos.depth
    steps = int(DURATION / 0.1)
    assert topics["/odom"].message_count == steps
    assert topics["/cmd_vel"].message_count == steps
    assert topics["/reference_path"].message_count == 1


def test_rosbags_and_mcap_ros2_decode_the_same_content(any_bag):
    with_rosbags = normalized(read_with_rosbags(any_bag))
    with_mcap = normalized(read_with_mcap(next(any_bag.glob("*.mcap"))))
    assert len(with_rosbags) == len(with_mcap) > 0
    assert with_rosbags == with_mcap


@pytest.fixture(params=["simulate", "study3_lockstep", "figure_eight_lockstep"])
def any_bag(request, simulate_bag) -> Path:
    """A bag from simulate, and the golden bags (written by the recorder)."""
    if request.param == "simulate":
        return simulate_bag
    return DATA / request.param / "bag"


def test_metadata_yaml_matches_the_mcap_contents(any_bag):
    document = yaml.safe_load((any_bag / "metadata.yaml").read_text())
    info = document["rosbag2_bagfile_information"]
    assert info["version"] == 9
    assert info["storage_identifier"] == "mcap"
    (storage,) = info["relative_file_paths"]
    summary = mcap_summary(any_bag / storage)
    stats = summary.statistics
    assert info["message_count"] == stats.message_count
    assert info["starting_time"]["nanoseconds_since_epoch"] == stats.message_start_time
    assert info["duration"]["nanoseconds"] == stats.message_end_time - stats.message_start_time
    assert info["files"][0]["message_count"] == stats.message_count
    channels = {c.topic: c for c in summary.channels.values()}
    assert len(channels) == len(info["topics_with_message_count"])
    for entry in info["topics_with_message_count"]:
        topic = entry["topic_metadata"]
        channel = channels[topic["name"]]
        assert entry["message_count"] == stats.channel_message_counts.get(channel.id, 0)
        schema = summary.schemas[channel.schema_id]
        assert (schema.name, schema.encoding) == (topic["type"], "ros2msg")
        assert channel.message_encoding == topic["serialization_format"] == "cdr"
        assert normalize_qos_profiles(channel.metadata["offered_qos_profiles"]) == (
            topic["offered_qos_profiles"])
        assert channel.metadata["topic_type_hash"] == topic["type_description_hash"]
        assert topic["type_description_hash"] == m.definition(topic["type"]).type_hash
    # The rosbag2 metadata record inside the MCAP file says the same.
    from mcap.reader import make_reader

    with (any_bag / storage).open("rb") as stream:
        reader = make_reader(stream)
        assert reader.get_header().profile == "ros2"
        records = {r.name: r.metadata for r in reader.iter_metadata()}
    assert yaml.safe_load(records["rosbag2"]["serialized_metadata"]) == info


def test_simulate_bag_messages_hold_the_runs_steps_as_the_nodes_read_them(simulate_bag):
    """Decoded with rclpy: each step's stamp, measured state, wheel motion and command."""
    from geometry_msgs.msg import TwistStamped
    from nav_msgs.msg import Odometry
    from rclpy.serialization import deserialize_message

    from mpc_tracker.control.model import wrap_angle
    from mpc_tracker.control.vehicle_frame import antenna_motion
    from mpc_tracker.messages import command_input, pose_state, stamp_nanoseconds

    values = params()
    run, _ = offline_recording(run_study("study3", values, DURATION), values)
    geometry = run.settings.geometry
    with BagReader(simulate_bag) as reader:
        odometry = [x for x in reader.messages(["/odom"])]
        commands = [x for x in reader.messages(["/cmd_vel"])]
    assert len(odometry) == len(commands) == len(run.log.times)
    motion = run.initial_motion
    for k, seconds in enumerate(run.log.times):
        msg = deserialize_message(odometry[k].data, Odometry)
        assert stamp_nanoseconds(msg.header.stamp) == odometry[k].log_time_ns
        assert msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec == pytest.approx(seconds)
        assert (msg.header.frame_id, msg.child_frame_id) == ("map", "gps_link")
        measured = pose_state(msg.pose.pose)
        np.testing.assert_allclose(measured[:2], run.log.measured[k][:2], atol=1e-12)
        assert abs(wrap_angle(measured[2] - run.log.measured[k][2])) < 1e-12  # a quaternion's yaw
        twist = msg.twist.twist
        np.testing.assert_allclose(antenna_motion(twist.linear.x, twist.angular.z, geometry),
                                   motion, atol=1e-9)
        sent = deserialize_message(commands[k].data, TwistStamped)
        assert sent.header.stamp == msg.header.stamp
        np.testing.assert_allclose(
            command_input(sent.twist, geometry.wheelbase, run.log.commands[k - 1][1] if k else 0.0),
            run.log.commands[k], atol=1e-12)
        motion = run.log.applied[k]


def test_offline_bag_stores_its_parameters_and_reference(simulate_bag):
    with BagReader(simulate_bag) as reader:
        custom = reader.metadata.custom_data
    stored = json.loads(custom["mpc_tracker.parameters"])
    # The values the run used: study runs compensate and filter as their parameters say.
    assert stored == params()
    assert json.loads(custom["mpc_tracker.reference"])["kind"] == "reference_robot"
    assert custom["mpc_tracker.tracked"] == "reference"
    assert json.loads(custom["mpc_tracker.initial_command"]) == list(
        STUDY_RUNS["study3"].reference_input)


# -- writing ---------------------------------------------------------------------------------
def test_an_existing_bag_is_never_overwritten(tmp_path):
    bag = tmp_path / "bag"
    string_bag(bag, 3).close()
    before = {p.name: p.read_bytes() for p in bag.iterdir()}
    with pytest.raises(BagExistsError, match="exists already"):
        BagWriter(bag).open()
    with pytest.raises(BagExistsError):
        BagWriter(tmp_path).open()  # an existing (non-bag) directory too
    assert {p.name: p.read_bytes() for p in bag.iterdir()} == before


def test_an_unwritable_path_is_a_clear_error(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("not a directory")
    with pytest.raises(BagError, match="cannot create bag directory .*Not a directory"):
        BagWriter(blocker / "bag").open()


FULL_DISK = textwrap.dedent("""
    import sys
    sys.path.insert(0, sys.argv[1])
    from mpc_tracker.bag import BagError, BagWriter, qos_profile
    writer = BagWriter(sys.argv[2] + "/bag", flush_period=None).open()
    topic = writer.add_topic("/chatter", "std_msgs/msg/String", [qos_profile()])
    try:
        for i in range(100000):
            writer.write(topic, i, bytes(1000))
            writer.flush()
    except BagError as error:
        print(error)
        sys.exit(3)
""")


def test_a_full_disk_is_a_clear_error(tmp_path):
    """A real ENOSPC: a 64 KiB tmpfs mounted in a private mount namespace (unshare)."""
    mount = tmp_path / "small"
    mount.mkdir()
    unshare = shutil.which("unshare")
    probe = subprocess.run([unshare or "unshare", "-rm", "true"], capture_output=True,
                           check=False) if unshare else None
    if probe is None or probe.returncode != 0:
        pytest.skip("unshare -rm (private mount namespace) is not permitted here")
    script = tmp_path / "fill.py"
    script.write_text(FULL_DISK)
    result = subprocess.run(
        [unshare, "-rm", "sh", "-c",
         f"mount -t tmpfs -o size=64k tmpfs {mount} && "
         f"exec {sys.executable} {script} {REPO} {mount}"],
        capture_output=True, text=True, timeout=60, check=False,
    )
    assert result.returncode == 3, result.stderr
    assert "No space left on device" in result.stdout
    assert "Traceback" not in result.stdout + result.stderr


def test_chunks_reach_the_file_within_the_flush_period(tmp_path):
    writer = BagWriter(tmp_path / "bag", flush_period=0.05).open()
    topic = writer.add_topic("/chatter", "std_msgs/msg/String", [qos_profile()])
    string = m.typestore().types["std_msgs/msg/String"]
    writer.write(topic, 1, m.serialize(string(data="first")))
    mcap_file = tmp_path / "bag" / "bag_0.mcap"
    assert scan_mcap(mcap_file).messages == []  # still in the open chunk
    time.sleep(0.06)
    writer.flush_if_due()  # what the recorder's timer calls
    assert len(scan_mcap(mcap_file).messages) == 1
    writer.close()


# -- repair ----------------------------------------------------------------------------------
def test_repair_recovers_every_message_of_the_flushed_chunks(tmp_path):
    bag = tmp_path / "bag"
    writer = string_bag(bag, 250, flush_every=50)  # 5 flushed chunks...
    string = m.typestore().types["std_msgs/msg/String"]
    for i in range(250, 260):  # ...and 10 messages only in memory, as a killed recorder has
        writer.write("/chatter", 1_000_000 * (i + 1), m.serialize(string(data=f"msg {i}")))
    writer.abort()
    assert not (bag / "metadata.yaml").exists()
    with pytest.raises(IncompleteBagError, match="bag repair"):
        BagReader(bag)
    report = repair_bag(bag)
    assert report.repaired and report.recovered_messages == 250
    assert report.topics == {"/chatter": 250}
    assert strings(bag) == [f"msg {i}" for i in range(250)]
    assert (bag / "bag_0.mcap.orig").is_file()
    assert len(normalized(read_with_mcap(bag / "bag_0.mcap"))) == 250
    assert len(read_with_rosbags(bag)) == 250
    # A complete bag is left alone.
    again = repair_bag(bag)
    assert not again.repaired and again.recovered_messages == 250


@pytest.mark.parametrize("cut_in_chunk", [1, 2, 3])
def test_repair_of_a_file_cut_inside_a_chunk_keeps_the_chunks_before(tmp_path, cut_in_chunk):
    bag = tmp_path / "bag"
    string_bag(bag, 100, flush_every=20).close()  # 5 chunks of 20
    chunks = sorted(mcap_summary(bag / "bag_0.mcap").chunk_indexes,
                    key=lambda c: c.chunk_start_offset)
    chunk = chunks[cut_in_chunk]
    cut = chunk.chunk_start_offset + chunk.chunk_length // 2
    data = (bag / "bag_0.mcap").read_bytes()[:cut]
    (bag / "bag_0.mcap").write_bytes(data)
    (bag / "metadata.yaml").unlink()
    report = repair_bag(bag)
    assert report.recovered_messages == 20 * cut_in_chunk
    assert strings(bag) == [f"msg {i}" for i in range(20 * cut_in_chunk)]
    assert report.dropped_bytes > 0 and "truncated" in report.problem


def test_repair_keeps_qos_types_and_timestamps(tmp_path, simulate_bag):
    bag = tmp_path / "copy"
    shutil.copytree(simulate_bag, bag)
    (bag / "metadata.yaml").unlink()
    report = repair_bag(bag)
    assert report.repaired
    with BagReader(simulate_bag) as original, BagReader(bag) as repaired:
        assert repaired.topics == original.topics
        assert repaired.metadata.starting_time_ns == original.metadata.starting_time_ns
        assert repaired.metadata.duration_ns == original.metadata.duration_ns
        assert [(x.topic, x.log_time_ns, x.data) for x in repaired.messages()] == [
            (x.topic, x.log_time_ns, x.data) for x in original.messages()]


# -- bad input -------------------------------------------------------------------------------
def _truncated(bag: Path) -> None:
    mcap_file = next(bag.glob("*.mcap"))
    mcap_file.write_bytes(mcap_file.read_bytes()[:-100])


def _corrupt_chunk(bag: Path) -> None:
    """Random bytes in the middle of the third chunk's data (its CRC no longer matches)."""
    mcap_file = next(bag.glob("*.mcap"))
    chunks = sorted(mcap_summary(mcap_file).chunk_indexes, key=lambda c: c.chunk_start_offset)
    middle = chunks[2].chunk_start_offset + chunks[2].chunk_length // 2
    data = bytearray(mcap_file.read_bytes())
    data[middle:middle + 16] = os.urandom(16)
    mcap_file.write_bytes(bytes(data))


def _bad_metadata(bag: Path) -> None:
    (bag / "metadata.yaml").write_text("rosbag2_bagfile_information: [unclosed\n")


def _future_version(bag: Path) -> None:
    path = bag / "metadata.yaml"
    path.write_text(path.read_text().replace("version: 9", "version: 99"))


def _not_mcap(bag: Path) -> None:
    next(bag.glob("*.mcap")).write_bytes(b"this is not an mcap file at all")


def _no_storage(bag: Path) -> None:
    next(bag.glob("*.mcap")).unlink()


@pytest.mark.parametrize("damage,expected", [
    (_truncated, "truncated"),
    (_corrupt_chunk, "cannot read bag"),
    (_bad_metadata, "Could not load YAML"),
    (_future_version, "version 99 not supported"),
    (_not_mcap, "not an MCAP file"),
    (_no_storage, "files are missing"),
])
def test_damaged_bags_give_one_line_errors(tmp_path, damage, expected):
    bag = tmp_path / "bag"
    string_bag(bag, 200, flush_every=20).close()
    damage(bag)
    with pytest.raises(BagError) as raised:
        with BagReader(bag) as reader:
            for _ in reader.messages():
                pass
    assert expected in str(raised.value)
    assert "\n" not in str(raised.value)


def test_paths_that_are_not_bags_give_one_line_errors(tmp_path):
    text = tmp_path / "notes.txt"
    text.write_text("hello")
    empty = tmp_path / "empty"
    empty.mkdir()
    for path, expected in ((tmp_path / "missing", "does not exist"),
                           (text, "is not a rosbag2 bag"),
                           (empty, "is not a rosbag2 bag")):
        with pytest.raises(BagError, match=expected) as raised:
            BagReader(path)
        assert "\n" not in str(raised.value)


def test_repair_of_something_that_is_not_an_mcap_file_is_refused(tmp_path):
    bag = tmp_path / "bag"
    bag.mkdir()
    (bag / "bag_0.mcap").write_bytes(np.random.default_rng(1).bytes(5000))
    with pytest.raises(BagError, match="not an MCAP file"):
        repair_bag(bag)


def test_a_type_outside_the_standard_store_is_loaded_from_its_installed_msg_file(
        tmp_path, monkeypatch):
    """Message packages install share/<pkg>/msg/<Name>.msg and a .json type description."""
    share = tmp_path / "prefix" / "share" / "h5_test_msgs" / "msg"
    share.mkdir(parents=True)
    (share / "Sample.msg").write_text("std_msgs/Header header\nfloat64 value\nstring[] names\n")
    (share / "Sample.json").write_text(json.dumps({"type_hashes": [
        {"type_name": "h5_test_msgs/msg/Sample"}, {"type_name": "std_msgs/msg/Header"},
        {"type_name": "builtin_interfaces/msg/Time"}]}))
    monkeypatch.setenv("AMENT_PREFIX_PATH", str(tmp_path / "prefix"))
    definition = m.definition("h5_test_msgs/msg/Sample")
    assert definition.type_hash.startswith("RIHS01_")
    assert "MSG: std_msgs/Header" in definition.text
    sample = m.typestore().types["h5_test_msgs/msg/Sample"]
    bag = tmp_path / "bag"
    with BagWriter(bag) as writer:
        topic = writer.add_topic("/sample", "h5_test_msgs/msg/Sample", [qos_profile()])
        writer.write(topic, 5, m.serialize(sample(header=m.BAG_MESSAGES.header(5, "map"),
                                                  value=2.5, names=["a", "b"])))
    (record,) = read_with_mcap(bag / "bag_0.mcap")  # decoded from the bag's own schema
    assert record[2]["value"] == 2.5 and record[2]["names"] == ["a", "b"]
    with pytest.raises(BagError, match="no definition of message type"):
        m.definition("h5_test_msgs/msg/Missing")
