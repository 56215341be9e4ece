# SPDX-License-Identifier: Apache-2.0
"""rosbag2-compatible MCAP bags without rclpy: write, read, repair.

- :mod:`.writer`: :class:`BagWriter`, a new bag directory with one MCAP file and metadata.yaml.
- :mod:`.reader`: :class:`BagReader`, metadata and messages in log-time order.
- :mod:`.repair`: :func:`repair_bag`, a complete bag from an interrupted recording.
- :mod:`.messages`: message definitions (MCAP schemas) and CDR for the messages of a run.
- :mod:`.metadata`: metadata.yaml (version 9) and QoS profiles.

Every failure is a :class:`BagError` with a one-line reason.
"""

from mpc_tracker.bag.errors import BagError, BagExistsError, IncompleteBagError
from mpc_tracker.bag.metadata import BagMetadata, QosProfile, TopicMetadata, qos_profile
from mpc_tracker.bag.reader import BagMessage, BagReader
from mpc_tracker.bag.repair import RepairReport, repair_bag
from mpc_tracker.bag.writer import BagWriter

__all__ = [
    "BagError",
    "BagExistsError",
    "BagMessage",
    "BagMetadata",
    "BagReader",
    "BagWriter",
    "IncompleteBagError",
    "QosProfile",
    "RepairReport",
    "TopicMetadata",
    "qos_profile",
    "repair_bag",
]
