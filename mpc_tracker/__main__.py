# SPDX-License-Identifier: Apache-2.0
"""``python -m mpc_tracker``: the offline command."""

import sys

from mpc_tracker.cli import main

sys.exit(main())
