# SPDX-License-Identifier: Apache-2.0
"""Fast DDS settings per process: a service response waits for a late client's reader.

What is measured is rmw_fastrtps's own wait: a client whose response reader can never match
(it asks for transient-local responses, the server offers volatile ones) makes the server's
send block for the writer's ``max_blocking_time`` and then drop the response. Only a lower
bound is asserted: load can lengthen the wait, never shorten it below the profile's. The
process's first node (rmw_fastrtps makes the participant with it) is made within the block,
its service after.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import xml.etree.ElementTree as ElementTree
from pathlib import Path

import pytest
from bag_helpers import REPO
from ros_processes import ros_environment

from mpc_tracker.nodes.fastdds_profiles import (
    CONTROLLER_PROFILES,
    FOLLOW_PATH_PROFILES,
    OURS,
    PROFILES_VARIABLES,
    PUBLISHER_PROFILES,
    WORKING_DIRECTORY_FILE,
    FastDdsProfiles,
    users_own_profiles,
)

LIMIT = 1.5  # s: well above Fast DDS's 0.1 s default
FAST_DDS = pytest.mark.skipif(
    os.environ.get("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp") != "rmw_fastrtps_cpp",
    reason="Fast DDS profiles: another middleware ignores them")

SERVE_ONE_LATE_CLIENT = """
import json, os, sys, time
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rcl_interfaces.srv import GetParameters
from mpc_tracker.nodes.fastdds_profiles import FastDdsProfiles

with FastDdsProfiles(response_match_limit=float(sys.argv[1])).applied() as applied:
    rclpy.init()
    server = rclpy.create_node("late_client_server")
after = os.environ.get("FASTRTPS_DEFAULT_PROFILES_FILE")
handled = []
server.create_service(GetParameters, "late_client_probe",
                      lambda request, response: handled.append(time.monotonic()) or response)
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
print(json.dumps({"applied": applied, "blocked_s": blocked, "variable_after": after}))
"""


def clean_environment(domain_id: int) -> dict[str, str]:
    env = ros_environment(domain_id)
    for name in (*PROFILES_VARIABLES, OURS):
        env.pop(name, None)
    return env


def serve_one_late_client(env: dict[str, str], limit: float) -> dict:
    result = subprocess.run([sys.executable, "-c", SERVE_ONE_LATE_CLIENT, str(limit)],
                            cwd=REPO, env=env, capture_output=True, text=True, timeout=60,
                            check=False)
    assert result.returncode == 0, result.stderr
    assert "XMLPARSER" not in result.stderr, result.stderr  # Fast DDS read the profile
    return json.loads(result.stdout.strip().splitlines()[-1])


@FAST_DDS
def test_a_response_waits_the_profiles_limit_for_a_client_reader_that_has_not_matched(
        ros_domain):
    outcome = serve_one_late_client(clean_environment(ros_domain), LIMIT)
    assert outcome["applied"] is True
    assert outcome["variable_after"] is None  # removed once the participant was made
    assert outcome["blocked_s"] is not None and outcome["blocked_s"] >= 0.95 * LIMIT


@FAST_DDS
def test_the_users_own_fast_dds_profiles_are_left_alone(ros_domain, tmp_path):
    own = tmp_path / "own.xml"
    theirs = 2.0 * LIMIT
    own.write_text(FastDdsProfiles(response_match_limit=theirs).xml())
    env = clean_environment(ros_domain)
    env["FASTRTPS_DEFAULT_PROFILES_FILE"] = str(own)
    outcome = serve_one_late_client(env, LIMIT)
    assert outcome["applied"] is False
    assert outcome["variable_after"] == str(own)
    assert outcome["blocked_s"] is not None and outcome["blocked_s"] >= 0.95 * theirs


@FAST_DDS
def test_a_helper_that_inherited_its_parents_file_applies_its_own(ros_domain):
    env = clean_environment(ros_domain)
    env["FASTRTPS_DEFAULT_PROFILES_FILE"] = env[OURS] = "/nonexistent/parents/profiles.xml"
    outcome = serve_one_late_client(env, LIMIT)  # the parent's file is gone: not read
    assert outcome["applied"] is True
    assert outcome["blocked_s"] is not None and outcome["blocked_s"] >= 0.95 * LIMIT


@FAST_DDS
def test_fast_dds_reads_the_heartbeat_profile_without_complaint(ros_domain):
    script = (
        "import rclpy\n"
        "from std_msgs.msg import String\n"
        "from mpc_tracker.nodes.fastdds_profiles import PUBLISHER_PROFILES\n"
        "with PUBLISHER_PROFILES.applied() as applied:\n"
        "    rclpy.init()\n"
        "    node = rclpy.create_node('heartbeat_profile')\n"
        "node.create_publisher(String, 'heartbeat_profile', 10).publish(String(data='x'))\n"
        "print(applied)\n")
    result = subprocess.run([sys.executable, "-c", script], cwd=REPO,
                            env=clean_environment(ros_domain), capture_output=True, text=True,
                            timeout=60, check=False)
    assert result.returncode == 0, result.stderr
    assert result.stdout.split() == ["True"]
    assert "XMLPARSER" not in result.stderr, result.stderr


NAMESPACE = {"dds": "http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles"}


def duration_of(element: ElementTree.Element | None) -> tuple[str | None, str | None]:
    assert element is not None
    return (element.findtext("dds:sec", namespaces=NAMESPACE),
            element.findtext("dds:nanosec", namespaces=NAMESPACE))


def test_the_profiles_name_fast_dds_service_writers_and_the_default_writer():
    root = ElementTree.fromstring(
        FastDdsProfiles(response_match_limit=2.25, heartbeat_period=0.1).xml())
    publishers = {p.get("profile_name"): p
                  for p in root.findall("dds:profiles/dds:publisher", NAMESPACE)}
    assert set(publishers) == {"service", "writers"}
    assert duration_of(publishers["service"].find(
        "dds:qos/dds:reliability/dds:max_blocking_time", NAMESPACE)) == ("2", "250000000")
    assert publishers["writers"].get("is_default_profile") == "true"
    assert duration_of(publishers["writers"].find(
        "dds:times/dds:heartbeatPeriod", NAMESPACE)) == ("0", "100000000")


def test_each_process_asks_only_for_its_own_setting():
    for servers in (FOLLOW_PATH_PROFILES, CONTROLLER_PROFILES):
        assert servers.response_match_limit and servers.heartbeat_period is None
    assert CONTROLLER_PROFILES.response_match_limit < 0.5  # the default odom_timeout
    assert PUBLISHER_PROFILES.heartbeat_period and PUBLISHER_PROFILES.response_match_limit \
        is None


def test_the_profiles_file_exists_only_within_the_block_and_nothing_asked_sets_nothing(
        monkeypatch, tmp_path):
    monkeypatch.chdir(tmp_path)
    for name in (*PROFILES_VARIABLES, OURS):
        monkeypatch.delenv(name, raising=False)
    profiles = FastDdsProfiles(heartbeat_period=0.5)
    with profiles.applied() as applied:
        path = Path(os.environ[PROFILES_VARIABLES[0]])
        assert applied and path.read_text() == profiles.xml() and os.environ[OURS] == str(path)
    assert not path.exists() and PROFILES_VARIABLES[0] not in os.environ
    assert OURS not in os.environ
    monkeypatch.setenv(PROFILES_VARIABLES[0], "/parents.xml")
    monkeypatch.setenv(OURS, "/parents.xml")
    with FastDdsProfiles().applied() as applied:  # a parent's file is dropped all the same
        assert not applied and PROFILES_VARIABLES[0] not in os.environ


def test_a_profiles_file_in_the_working_directory_is_the_users(monkeypatch, tmp_path):
    monkeypatch.chdir(tmp_path)
    for name in (*PROFILES_VARIABLES, OURS, "SKIP_DEFAULT_XML_FILE"):
        monkeypatch.delenv(name, raising=False)
    assert not users_own_profiles()
    (tmp_path / WORKING_DIRECTORY_FILE).write_text(FastDdsProfiles(heartbeat_period=1).xml())
    assert users_own_profiles()
    with FastDdsProfiles(heartbeat_period=0.1).applied() as applied:
        assert not applied and PROFILES_VARIABLES[0] not in os.environ
    monkeypatch.setenv("SKIP_DEFAULT_XML_FILE", "1")
    assert not users_own_profiles()
