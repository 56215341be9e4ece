# SPDX-License-Identifier: Apache-2.0
"""Service responses that wait for a new client's reader instead of being dropped.

rmw_fastrtps (checked against Jazzy's 8.4.3, ``rmw_response.cpp``) sends a response only once
the server's response writer has matched the client's response reader, and waits for that at
most the writer's ``max_blocking_time``: 100 ms unless a Fast DDS XML profile says otherwise.
A client that sends its first request the moment the server is available can arrive before
that match on a loaded machine; the response is then dropped ("client will not receive
response") while the request took effect: a FollowPath goal accepted and driven, its client
never told (a fresh-clone CI run, 1 of 1122 tests). A profile named "service" sets that wait for
every service of the process (Fast DDS reads it when the first participant is made). The user's
own profiles file, when set, is theirs: it is left alone.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path

# s: how long a response may wait for its client's reader to match (Fast DDS's default 0.1).
RESPONSE_MATCH_LIMIT = 2.0
PROFILES_VARIABLES = ("FASTRTPS_DEFAULT_PROFILES_FILE", "FASTDDS_DEFAULT_PROFILES_FILE")


def profiles_xml(limit: float) -> str:
    """A Fast DDS profiles document: service response writers block up to ``limit`` s."""
    seconds = int(limit)
    nanoseconds = round((limit - seconds) * 1e9)
    return f"""<?xml version="1.0" encoding="UTF-8"?>
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <publisher profile_name="service">
      <qos>
        <reliability>
          <max_blocking_time>
            <sec>{seconds}</sec>
            <nanosec>{nanoseconds}</nanosec>
          </max_blocking_time>
        </reliability>
      </qos>
    </publisher>
  </profiles>
</dds>
"""


@contextlib.contextmanager
def patient_service_responses(limit: float = RESPONSE_MATCH_LIMIT) -> Iterator[bool]:
    """Within: the process's first participant gets the profile. Yields whether it applies.

    The file exists only while the participant is made; the variable is restored after.
    """
    if any(os.environ.get(name) for name in PROFILES_VARIABLES):
        yield False
        return
    with tempfile.TemporaryDirectory(prefix="mpc_tracker_fastdds_") as directory:
        path = Path(directory) / "service_responses.xml"
        path.write_text(profiles_xml(limit))
        os.environ[PROFILES_VARIABLES[0]] = str(path)
        try:
            yield True
        finally:
            os.environ.pop(PROFILES_VARIABLES[0], None)
