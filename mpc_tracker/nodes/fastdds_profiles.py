# SPDX-License-Identifier: Apache-2.0
"""Fast DDS settings ROS has no QoS for, given to one process through an XML profiles file.

Checked against Jazzy's rmw_fastrtps 8.4.3 and Fast DDS 2.14:

- **A service response waits for its client's reader** (``response_match_limit``).
  rmw_fastrtps sends a response only once the server's response writer has matched the
  client's response reader, waiting at most the writer's ``max_blocking_time`` (0.1 s unless
  a profile named "service" says otherwise; ``rmw_response.cpp``). A client that sends its
  first request the moment the server is available can arrive before that match on a loaded
  machine: the response is dropped ("client will not receive response") while the request
  took effect. A FollowPath goal was so accepted and driven, its client never told (a
  fresh-clone CI run, 1 of 1122 tests). The send blocks the process's executor until the
  match (Fast DDS wakes it then) or the limit: a client's first request, or every request
  of a client whose reader never matches (incompatible QoS).
- **A writer's heartbeat period** (``heartbeat_period``). A reliable reader acknowledges,
  and asks again for what it lost, when the writer's heartbeat comes: every 3 s by Fast
  DDS's default. A node that waits for the acknowledgement of its last messages before it
  exits (the simulator ending a run) waited 1.6-1.7 s so.

Fast DDS reads the file when the process's first participant is made, and rmw_fastrtps makes
that with the process's first node, not at ``rclpy.init`` (measured: with only the init in
the block, the response wait stayed 0.1 s). The file exists only for that; the variable is
removed after. The user's own profiles (the variables, or ``DEFAULT_FASTRTPS_PROFILES.xml``
in the working directory, which Fast DDS also loads) are theirs: then nothing here applies.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

PROFILES_VARIABLES = ("FASTRTPS_DEFAULT_PROFILES_FILE", "FASTDDS_DEFAULT_PROFILES_FILE")
# Loaded by Fast DDS 2.x from the working directory unless SKIP_DEFAULT_XML_FILE is 1.
WORKING_DIRECTORY_FILE = "DEFAULT_FASTRTPS_PROFILES.xml"
# Names the profiles file this module set: a helper process spawned within a node's block
# inherits the variable, and is not to take its parent's file for the user's.
OURS = "MPC_TRACKER_FASTDDS_PROFILES"


def _duration(seconds: float) -> str:
    whole = int(seconds)
    return f"<sec>{whole}</sec><nanosec>{round((seconds - whole) * 1e9)}</nanosec>"


def users_own_profiles() -> bool:
    """Whether the user gave Fast DDS profiles of their own (a parent's file is not theirs)."""
    ours = os.environ.get(OURS)
    if any(os.environ.get(name) and os.environ.get(name) != ours
           for name in PROFILES_VARIABLES):
        return True
    return os.environ.get("SKIP_DEFAULT_XML_FILE") != "1" and Path(
        WORKING_DIRECTORY_FILE).is_file()


@dataclass(frozen=True)
class FastDdsProfiles:
    """What one process asks of Fast DDS; None leaves Fast DDS's default."""

    response_match_limit: float | None = None  # s a service response waits for its client
    heartbeat_period: float | None = None  # s between a reliable writer's heartbeats

    def xml(self) -> str:
        """The profiles document."""
        profiles = []
        if self.response_match_limit is not None:
            profiles.append(
                '    <publisher profile_name="service">\n'
                "      <qos><reliability><max_blocking_time>"
                f"{_duration(self.response_match_limit)}"
                "</max_blocking_time></reliability></qos>\n"
                "    </publisher>\n")
        if self.heartbeat_period is not None:
            profiles.append(
                '    <publisher profile_name="writers" is_default_profile="true">\n'
                "      <times><heartbeatPeriod>"
                f"{_duration(self.heartbeat_period)}"
                "</heartbeatPeriod></times>\n"
                "    </publisher>\n")
        return ('<?xml version="1.0" encoding="UTF-8"?>\n'
                '<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">\n'
                "  <profiles>\n" + "".join(profiles) + "  </profiles>\n</dds>\n")

    @contextlib.contextmanager
    def applied(self) -> Iterator[bool]:
        """Within: the process's first participant gets these. Yields whether they apply.

        A parent's file inherited is dropped first, also when nothing is asked. A file that
        cannot be written leaves Fast DDS's defaults (False): no node fails to start for it.
        """
        inherited = os.environ.get(OURS)
        if inherited:
            for name in (*PROFILES_VARIABLES, OURS):
                if os.environ.get(name) == inherited:
                    del os.environ[name]
        asked = self.response_match_limit is not None or self.heartbeat_period is not None
        if not asked or users_own_profiles():
            yield False
            return
        try:
            directory = tempfile.TemporaryDirectory(prefix="mpc_tracker_fastdds_")
        except OSError:
            yield False
            return
        path = Path(directory.name) / "profiles.xml"
        try:
            path.write_text(self.xml())
        except OSError:
            directory.cleanup()
            yield False
            return
        os.environ[PROFILES_VARIABLES[0]] = os.environ[OURS] = str(path)
        try:
            yield True
        finally:
            for name in (PROFILES_VARIABLES[0], OURS):
                os.environ.pop(name, None)
            with contextlib.suppress(OSError):
                directory.cleanup()


# The FollowPath process: niced, it can match a new client's reader late.
FOLLOW_PATH_PROFILES = FastDdsProfiles(response_match_limit=2.0)
# The controller's lifecycle and parameter services: its executor also runs the control
# steps, so the bound stays below the default odom_timeout and command_timeout (0.5 s).
CONTROLLER_PROFILES = FastDdsProfiles(response_match_limit=0.3)
# The simulator and the replay: a run's last messages acknowledged (or repaired) soon after
# they went out.
PUBLISHER_PROFILES = FastDdsProfiles(heartbeat_period=0.1)
