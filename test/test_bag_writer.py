# SPDX-License-Identifier: Apache-2.0
"""What our MCAP storage under rosbags' writer adds, checked with the mcap package's reader."""

from __future__ import annotations

from bag_helpers import read_with_rosbags

from mpc_tracker.bag import BagWriter, qos_profile, repair_bag
from mpc_tracker.bag import serialization as m


def mcap_messages(path):
    from mcap.reader import make_reader

    with path.open("rb") as stream:
        reader = make_reader(stream, validate_crcs=True)
        return [(msg.log_time, msg.publish_time, msg.sequence)
                for _, _, msg in reader.iter_messages(log_time_order=True)]


def test_publish_times_and_sequences_survive_writing_and_repair(tmp_path):
    bag = tmp_path / "bag"
    string = m.typestore().types["std_msgs/msg/String"]
    writer = BagWriter(bag, flush_period=None).open()
    topic = writer.add_topic("/chatter", "std_msgs/msg/String", [qos_profile(depth=3)])
    for i in range(30):
        writer.write(topic, 1000 * (i + 1), m.serialize(string(data=f"msg {i}")),
                     publish_time_ns=500 * (i + 1), sequence=i + 7)
        if i == 19:
            writer.flush()
    expected = [(1000 * (i + 1), 500 * (i + 1), i + 7) for i in range(20)]
    writer.abort()  # the last 10 were never flushed
    report = repair_bag(bag)
    assert report.recovered_messages == 20
    assert mcap_messages(bag / "bag_0.mcap") == expected
    assert [t for _, t, _ in read_with_rosbags(bag)] == [t for t, _, _ in expected]


def test_chunks_carry_crcs_and_channels_the_type_hash(tmp_path):
    from mcap.reader import make_reader

    bag = tmp_path / "bag"
    with BagWriter(bag, compression="zstd") as writer:
        writer.add_topic("/chatter", "std_msgs/msg/String", [qos_profile()])
        string = m.typestore().types["std_msgs/msg/String"]
        writer.write("/chatter", 5, m.serialize(string(data="x")))
    with (bag / "bag_0.mcap").open("rb") as stream:
        summary = make_reader(stream).get_summary()
    (chunk,) = summary.chunk_indexes
    assert chunk.compression == "zstd"
    (channel,) = summary.channels.values()
    assert channel.metadata["topic_type_hash"] == m.definition("std_msgs/msg/String").type_hash
    with (bag / "bag_0.mcap").open("rb") as stream:
        from mcap.records import Chunk
        from mcap.stream_reader import StreamReader

        crcs = [r.uncompressed_crc for r in StreamReader(stream, emit_chunks=True).records
                if isinstance(r, Chunk)]
    assert crcs and all(crcs)
