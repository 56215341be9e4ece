# SPDX-License-Identifier: Apache-2.0
"""`mpc-tracker run` refuses a broken install with one line, before starting anything."""

import os
import subprocess
import sys


def test_missing_executable_is_a_one_line_error(tmp_path):
    prefix = tmp_path / "prefix"
    (prefix / "share/ament_index/resource_index/packages").mkdir(parents=True)
    (prefix / "share/ament_index/resource_index/packages/mpc_tracker").touch()
    (prefix / "lib/mpc_tracker").mkdir(parents=True)
    for name in ("path_publisher", "controller", "simulator"):  # no recorder
        executable = prefix / "lib/mpc_tracker" / name
        executable.write_text("#!/bin/sh\nexit 1\n")
        executable.chmod(0o755)
    env = dict(os.environ, AMENT_PREFIX_PATH=str(prefix),
               ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    result = subprocess.run(
        [sys.executable, "-m", "mpc_tracker", "run", "--scenario", "study3",
         "--out", str(tmp_path / "out")],
        env=env, capture_output=True, text=True, timeout=60,
    )
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, result.stderr
    assert "recorder is not installed" in lines[0]
    assert "Traceback" not in result.stderr
