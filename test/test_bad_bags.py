# SPDX-License-Identifier: Apache-2.0
"""Damaged bags: one line and a non-zero exit, never a traceback; repair keeps every intact chunk.

The damaged bags are copies of a real bag written by our writer with bytes flipped inside one
chunk (found with mcap's own summary), so the damage is what a bad disk or copy leaves.
"""

from __future__ import annotations

import shutil
import subprocess
from collections import Counter
from pathlib import Path

import pytest
import yaml
from bag_helpers import chunks
from bag_helpers import damaged_copy as damaged_bag
from mcap.reader import make_reader
from mcap.stream_reader import StreamReader, breakup_chunk
from ros_processes import installed_executable

from mpc_tracker.bag import BagReader, BagWriter, repair_bag
from mpc_tracker.bag.serialization import definition
from mpc_tracker.cli import main

DATA = Path(__file__).resolve().parent / "data"
SOURCE = DATA / "study3_lockstep" / "bag"


def chunk_messages(mcap_file: Path, offset: int) -> list:
    with mcap_file.open("rb") as stream:
        stream.seek(offset)
        chunk = next(iter(StreamReader(stream, skip_magic=True, emit_chunks=True).records))
        return [r for r in breakup_chunk(chunk) if type(r).__name__ == "Message"]


def damaged_copy(tmp_path: Path, kind: str = "zstd") -> tuple[Path, int]:
    """A copy of the golden bag with one chunk damaged (see bag_helpers.damaged_copy)."""
    return damaged_bag(SOURCE, tmp_path / f"bag_{kind}", kind)


def run_cli(capsys, *args: str) -> tuple[int, str, str]:
    code = main([str(a) for a in args])
    captured = capsys.readouterr()
    return code, captured.out, captured.err


@pytest.mark.parametrize("kind", ["zstd", "crc"])
@pytest.mark.parametrize("command", ["evaluate", "plot", "replay-check", "info"])
def test_a_corrupt_chunk_is_one_line_and_a_nonzero_exit(tmp_path, capsys, command, kind):
    bag, offset = damaged_copy(tmp_path, kind)
    args = {"evaluate": ["evaluate", bag], "plot": ["plot", bag, "--out", tmp_path / "p.png"],
            "replay-check": ["replay-check", bag], "info": ["bag", "info", bag]}[command]
    code, _, err = run_cli(capsys, *args)
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert f"chunk at byte {offset}" in lines[0] and "bag repair" in lines[0]


def test_repair_skips_the_corrupt_chunk_and_keeps_the_messages_before_and_after(
    tmp_path, capsys
):
    bag, offset = damaged_copy(tmp_path)
    lost = chunk_messages(SOURCE / "bag_0.mcap", offset)
    with SOURCE.joinpath("bag_0.mcap").open("rb") as stream:
        reader = make_reader(stream)
        topics = {c.id: c.topic for c in reader.get_summary().channels.values()}
        everything = Counter((topics[m.channel_id], m.log_time, bytes(m.data))
                             for _, _, m in reader.iter_messages())
    expected = everything - Counter((topics[m.channel_id], m.log_time, bytes(m.data))
                                    for m in lost)
    code, out, err = run_cli(capsys, "bag", "repair", bag)
    assert code == 0, err
    assert f"dropped {len(lost)} messages" in out
    with BagReader(bag) as reader:
        assert reader.verify() >= 1
        kept = [(m.topic, m.log_time_ns, m.data) for m in reader.messages()]
    assert Counter(kept) == expected and len(kept) == everything.total() - len(lost)
    for side in (lambda o: o < offset, lambda o: o > offset):  # chunks before and after it
        intact = [(topics[m.channel_id], m.log_time, bytes(m.data))
                  for c in chunks(SOURCE / "bag_0.mcap") if side(c.chunk_start_offset)
                  for m in chunk_messages(SOURCE / "bag_0.mcap", c.chunk_start_offset)]
        assert intact and not Counter(intact) - Counter(kept)


def test_a_failed_repair_leaves_no_hidden_directory(tmp_path, monkeypatch):
    from mpc_tracker.bag import BagError
    from mpc_tracker.bag import repair as repair_module

    class FailingWriter(BagWriter):
        def write(self, *args, **kwargs):
            raise BagError("no space left on device")

    bag, _ = damaged_copy(tmp_path, "crc")
    monkeypatch.setattr(repair_module, "BagWriter", FailingWriter)
    before = sorted(p.name for p in tmp_path.iterdir())
    with pytest.raises(BagError, match="no space"):
        repair_bag(bag)
    assert sorted(p.name for p in tmp_path.iterdir()) == before
    assert sorted(p.name for p in bag.iterdir()) == ["bag_0.mcap", "metadata.yaml"]


def edited_metadata(tmp_path: Path, edit) -> Path:
    bag = tmp_path / "bag"
    shutil.copytree(SOURCE, bag)
    path = bag / "metadata.yaml"
    document = yaml.safe_load(path.read_text())
    edit(document["rosbag2_bagfile_information"])
    path.write_text(yaml.safe_dump(document))
    return bag


def _drop_topic(info: dict) -> None:
    info["topics_with_message_count"] = [
        t for t in info["topics_with_message_count"]
        if t["topic_metadata"]["name"] != "/diagnostics"
    ]


@pytest.mark.parametrize(
    ("edit", "reason"),
    [
        (lambda info: info.update(message_count=info["message_count"] + 7), "message_count"),
        (lambda info: info["files"][0].update(message_count=5), "files\\[0\\].message_count"),
        (_drop_topic, "/diagnostics, metadata.yaml does not list"),
    ],
)
def test_metadata_that_disagrees_with_the_mcap_file_is_reported(tmp_path, capsys, edit, reason):
    bag = edited_metadata(tmp_path, edit)
    code, _, err = run_cli(capsys, "bag", "info", bag)
    assert code == 2
    assert len(err.strip().splitlines()) == 1
    assert pytest.importorskip("re").search(reason, err), err


def copy_without(tmp_path: Path, skipped: str, start_ns: int = 0) -> Path:
    """The source bag rewritten by our writer without ``skipped``, times shifted by start_ns."""
    bag = tmp_path / "copy"
    with BagReader(SOURCE) as reader:
        custom = dict(reader.metadata.custom_data or {})
        with BagWriter(bag, flush_period=None, custom_data=custom) as writer:
            names = {}
            for topic in reader.metadata.topics:
                if topic.name != skipped:
                    names[topic.name] = writer.add_topic(
                        topic.name, topic.message_type, list(topic.offered_qos_profiles),
                        definition(topic.message_type))
            for message in reader.messages([n for n in names]):
                writer.write(names[message.topic], message.log_time_ns + start_ns, message.data)
    return bag


def test_evaluate_without_diagnostics_prints_n_a_not_nan(tmp_path, capsys):
    bag = copy_without(tmp_path, "/diagnostics")
    code, out, err = run_cli(capsys, "evaluate", bag)
    assert code == 0, err
    assert "nan" not in out.lower()
    assert "solve_time_ms: median n/a" in out


def test_bag_info_prints_one_exact_start_time(tmp_path, capsys):
    start = 1_734_251_234_123_456_789
    bag = copy_without(tmp_path, "", start_ns=start)
    code, out, _ = run_cli(capsys, "bag", "info", bag)
    assert code == 0
    assert "Start:        1734251234.123456789 s (1734251234123456789 ns)" in out


def run_node(name: str, env: dict[str, str], *ros_args: str) -> subprocess.CompletedProcess:
    command = [str(installed_executable(name)), "--ros-args", *ros_args]
    return subprocess.run(command, env=env, capture_output=True, text=True, timeout=60,
                          check=False)


def test_replay_of_a_corrupt_bag_exits_nonzero_and_says_how_much_it_played(
    tmp_path, ros_local_env
):
    bag, _ = damaged_copy(tmp_path)
    total = yaml.safe_load((bag / "metadata.yaml").read_text())[
        "rosbag2_bagfile_information"]["message_count"]
    result = run_node("replay", ros_local_env, "-p", f"bag_path:={bag}", "-p", "rate:=100.0")
    output = result.stdout + result.stderr
    assert result.returncode != 0, output
    assert "Traceback" not in output
    assert f"of {total} messages" in output


def test_replay_warns_about_a_start_offset_past_the_end(ros_local_env):  # noqa: F811
    result = run_node("replay", ros_local_env, "-p", f"bag_path:={SOURCE}",
                      "-p", "start_offset:=100.0")
    assert result.returncode == 0, result.stderr
    assert "past the end of the bag" in result.stdout + result.stderr


def test_a_bad_topic_name_in_the_recorder_is_one_line_and_nonzero(
    tmp_path, ros_local_env
):
    bag = tmp_path / "never"
    result = run_node("recorder", ros_local_env, "-p", "topics:=['bad topic!']",
                      "-p", f"bag_path:={bag}")
    assert result.returncode != 0
    assert "Traceback" not in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1, result.stderr
    assert "'bad topic!'" in result.stderr
    assert not bag.exists()
