# SPDX-License-Identifier: Apache-2.0
"""Running ``mpc-tracker`` in the test process, and what its refusals must look like.

In-process, so an uncaught exception fails the test with its own trace; the subprocess
form (a user's shell) is test_command_errors.py's.
"""

from __future__ import annotations

from pathlib import Path

import yaml

from mpc_tracker.cli import main


def parameter_file(path: Path, sections: dict | None = None, **values) -> Path:
    """A ROS parameter file at ``path``: ``sections`` as given, else ``values`` under /**."""
    path.write_text(yaml.safe_dump(sections or {"/**": {"ros__parameters": values}}))
    return path


def cli(capsys, *args) -> tuple[int, str, str]:
    """(exit code, stdout, stderr) of ``mpc-tracker ARGS``."""
    code = main([str(a) for a in args])
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def one_line_error(code: int, err: str) -> str:
    """The one line a refused command printed (exit 2, no traceback)."""
    assert code == 2, err
    assert "Traceback" not in err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    return lines[0]
