# SPDX-License-Identifier: Apache-2.0
"""The one place the bag writer reaches into rosbags beyond its public API: its storage.

rosbags' Writer builds its MCAP storage itself; ours (file name, chunk size, time-based
flushing) goes in through the instance's ``STORAGE_PLUGINS`` table
(:func:`~mpc_tracker.bag.writer.use_storage`). These tests fail when a rosbags release
changes that table, and show that the file written is ours.
"""

from __future__ import annotations

import pytest
from mcap.reader import make_reader
from rosbags.rosbag2 import StoragePlugin, Writer

from mpc_tracker.bag import BagError, BagWriter
from mpc_tracker.bag.writer import use_storage


def test_rosbags_still_picks_its_storage_from_the_writers_table():
    assert StoragePlugin.MCAP in Writer.STORAGE_PLUGINS


def test_the_file_is_written_by_our_storage_with_its_name_and_chunk_size(tmp_path):
    with BagWriter(tmp_path / "bag", chunk_size=1024, storage_file="ours.mcap") as writer:
        writer.add_topic("/chatter", "std_msgs/msg/String")
        for k in range(200):
            writer.write("/chatter", 1_000_000 * (k + 1), bytes(4) + b"\x05\x00\x00\x00hello\x00")
    with (tmp_path / "bag" / "ours.mcap").open("rb") as stream:
        summary = make_reader(stream).get_summary()
    assert summary.statistics.message_count == 200
    assert len(summary.chunk_indexes) > 1  # 1 KiB chunks: several, not rosbags' 1 MiB one


def test_a_rosbags_without_the_table_is_a_clear_error(tmp_path, monkeypatch):
    monkeypatch.delattr(Writer, "STORAGE_PLUGINS")
    bag = object.__new__(Writer)
    with pytest.raises(BagError, match="STORAGE_PLUGINS is gone"):
        use_storage(bag, lambda path, compression: None)
