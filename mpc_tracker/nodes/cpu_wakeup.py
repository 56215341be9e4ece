# SPDX-License-Identifier: Apache-2.0
"""A Linux PM QoS request that keeps idle CPUs quick to wake while a node runs.

A 50 Hz control loop sleeps about 19 of every 20 ms. An idle CPU drops into a sleep state (on
a VM: halts, and the hypervisor runs something else), and the first work after waking runs
from cold caches: here the MPC step at N = 10 took 0.66 ms after a 20 ms sleep against
0.15 ms in a tight loop, and 0.19 ms with a 0 us request held. Writing a latency bound (an int32, in
microseconds) to ``/dev/cpu_dma_latency`` and keeping the file open tells the kernel not to
use sleep states slower to leave than that; closing the file withdraws the request. The
request is system-wide and costs power (a bound of 0 keeps idle cores polling), so nodes make
it only when asked (parameter ``cpu_wakeup_latency_us``).
"""

from __future__ import annotations

import os
import struct
from pathlib import Path

DEVICE = Path("/dev/cpu_dma_latency")


class CpuLatencyRequest:
    """Hold a wake-up latency bound of ``microseconds`` until :meth:`close`.

    Raises OSError, with a message that says what to do, if the device cannot be written
    (not Linux, or no permission: it is root-only by default).
    """

    def __init__(self, microseconds: int, device: Path = DEVICE) -> None:
        if not 0 <= microseconds <= 2**31 - 1:
            raise ValueError(f"a wake-up latency bound must be 0 to 2^31-1 us, got {microseconds}")
        self.microseconds = microseconds
        self.device = Path(device)
        try:
            self._descriptor: int | None = os.open(self.device, os.O_WRONLY)
        except OSError as error:
            raise OSError(
                error.errno,
                f"cannot request a CPU wake-up latency of {microseconds} us: {self.device}: "
                f"{error.strerror} (it needs root or write access to {self.device})",
            ) from error
        try:
            os.write(self._descriptor, struct.pack("=i", microseconds))  # native int32
        except OSError:
            self.close()
            raise

    @property
    def active(self) -> bool:
        """True while the request is held."""
        return self._descriptor is not None

    def close(self) -> None:
        """Withdraw the request (idempotent)."""
        if self._descriptor is not None:
            os.close(self._descriptor)
            self._descriptor = None

    def __enter__(self) -> CpuLatencyRequest:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
