# SPDX-License-Identifier: Apache-2.0
"""The FollowPath process's service responses wait for a late client instead of being dropped.

What is measured is rmw_fastrtps's own wait: a client whose response reader can never match
(it asks for transient-local responses, the server offers volatile ones) makes the server's
send block for the writer's ``max_blocking_time`` and then drop the response. Only a lower
bound is asserted: load can lengthen the wait, never shorten it below the profile's.
"""

from __future__ import annotations

import json
import subprocess
import sys
import xml.etree.ElementTree as ElementTree

from bag_helpers import REPO
from ros_processes import ros_environment

from mpc_tracker.nodes.service_responses import (
    PROFILES_VARIABLES,
    patient_service_responses,
    profiles_xml,
)

LIMIT = 1.5  # s: well above Fast DDS's 0.1 s default

SERVE_ONE_LATE_CLIENT = """
import json, os, sys, time
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rcl_interfaces.srv import GetParameters
from mpc_tracker.nodes.service_responses import patient_service_responses

handled = []
with patient_service_responses(float(sys.argv[1])) as patient:
    rclpy.init()
    server = rclpy.create_node("late_client_server")
    server.create_service(GetParameters, "late_client_probe",
                          lambda request, response: handled.append(time.monotonic()) or response)
after = os.environ.get("FASTRTPS_DEFAULT_PROFILES_FILE")
client_node = rclpy.create_node("late_client")
never_matching = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE,
                            durability=DurabilityPolicy.TRANSIENT_LOCAL)
client = client_node.create_client(GetParameters, "late_client_probe", qos_profile=never_matching)
executor = SingleThreadedExecutor()
executor.add_node(server)
client.call_async(GetParameters.Request())
deadline = time.monotonic() + 20.0
while not handled and time.monotonic() < deadline:
    executor.spin_once(timeout_sec=0.1)
blocked = time.monotonic() - handled[0] if handled else None
print(json.dumps({"patient": patient, "blocked_s": blocked, "variable_after": after}))
"""


def serve_one_late_client(env: dict[str, str], limit: float) -> dict:
    result = subprocess.run([sys.executable, "-c", SERVE_ONE_LATE_CLIENT, str(limit)],
                            cwd=REPO, env=env, capture_output=True, text=True, timeout=60,
                            check=False)
    assert result.returncode == 0, result.stderr
    assert "XMLPARSER" not in result.stderr, result.stderr  # Fast DDS read the profile
    return json.loads(result.stdout.strip().splitlines()[-1])


def test_a_response_waits_the_profiles_limit_for_a_client_reader_that_has_not_matched(
        ros_domain):
    env = ros_environment(ros_domain)
    for name in PROFILES_VARIABLES:
        env.pop(name, None)
    outcome = serve_one_late_client(env, LIMIT)
    assert outcome["patient"] is True
    assert outcome["variable_after"] is None  # restored once the participant was made
    assert outcome["blocked_s"] is not None and outcome["blocked_s"] >= 0.95 * LIMIT


def test_the_users_own_fast_dds_profiles_are_left_alone(ros_domain, tmp_path):
    own = tmp_path / "own.xml"
    own.write_text(profiles_xml(0.2))
    env = ros_environment(ros_domain)
    env["FASTRTPS_DEFAULT_PROFILES_FILE"] = str(own)
    outcome = serve_one_late_client(env, LIMIT)
    assert outcome["patient"] is False
    assert outcome["variable_after"] == str(own)
    assert outcome["blocked_s"] is not None  # served, with the user's wait


def test_the_profile_names_fast_dds_service_writers_and_the_limit_in_seconds():
    root = ElementTree.fromstring(profiles_xml(2.25))
    namespace = {"dds": "http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles"}
    publisher = root.find("dds:profiles/dds:publisher", namespace)
    assert publisher is not None and publisher.get("profile_name") == "service"
    wait = publisher.find("dds:qos/dds:reliability/dds:max_blocking_time", namespace)
    assert wait is not None
    assert (wait.findtext("dds:sec", namespaces=namespace),
            wait.findtext("dds:nanosec", namespaces=namespace)) == ("2", "250000000")


def test_the_profiles_file_exists_only_within_the_block(monkeypatch):
    for name in PROFILES_VARIABLES:
        monkeypatch.delenv(name, raising=False)
    import os
    from pathlib import Path

    with patient_service_responses(1.0) as patient:
        path = Path(os.environ[PROFILES_VARIABLES[0]])
        assert patient and path.read_text() == profiles_xml(1.0)
    assert not path.exists() and PROFILES_VARIABLES[0] not in os.environ
