# SPDX-License-Identifier: Apache-2.0
"""The PM QoS wake-up latency request: what it writes, when it lets go, how it fails."""

from __future__ import annotations

import os
import struct
import threading
from pathlib import Path

import pytest

from mpc_tracker.nodes.cpu_wakeup import CpuLatencyRequest


def test_the_request_writes_one_native_int32_and_is_withdrawn_on_close(tmp_path: Path) -> None:
    """A FIFO stands in for the device: it shows the bytes and when the writer closes."""
    device = tmp_path / "cpu_dma_latency"
    os.mkfifo(device)
    received: list[bytes] = []

    def read_until_closed() -> None:
        with device.open("rb") as fifo:
            received.append(fifo.read())  # returns at EOF: when the request is closed

    reader = threading.Thread(target=read_until_closed)
    reader.start()
    with CpuLatencyRequest(25, device) as request:
        assert request.active
        reader.join(timeout=0.2)
        assert reader.is_alive()  # held: the file is still open
    reader.join(timeout=5.0)
    assert not reader.is_alive() and not request.active
    assert received == [struct.pack("=i", 25)]
    request.close()  # a second close does nothing


def test_a_device_that_cannot_be_opened_gives_an_error_that_says_what_to_do(
    tmp_path: Path,
) -> None:
    with pytest.raises(OSError, match=r"cannot request a CPU wake-up latency of 0 us: .*"
                                      r"missing.*needs root or write access"):
        CpuLatencyRequest(0, tmp_path / "missing")


@pytest.mark.parametrize("microseconds", [-1, 2**31])
def test_a_bound_out_of_int32_range_is_refused(microseconds: int, tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="0 to 2"):
        CpuLatencyRequest(microseconds, tmp_path / "unused")
