# SPDX-License-Identifier: Apache-2.0
"""Packaging of mpc_tracker as a ROS 2 ament_python package.

``colcon build`` runs this file. It installs the ament index marker and package.xml (so
``ros2 run`` and ``ament_index_python`` find the package), launch and config files, and one
executable per console script into ``lib/mpc_tracker`` (see setup.cfg).
"""

from glob import glob

from setuptools import find_packages, setup

PACKAGE_NAME = "mpc_tracker"
VERSION = "0.1.0"  # keep equal to <version> in package.xml (test/test_package_xml.py checks)

# ROS node executables. Each name NAME installs lib/mpc_tracker/NAME running
# mpc_tracker.nodes.entry:NAME (the stop handlers, then mpc_tracker.nodes.NAME:main), so
# `ros2 run mpc_tracker NAME` starts it. Adding a node is one line here, its module
# mpc_tracker/nodes/NAME.py and its function in mpc_tracker/nodes/entry.py.
NODE_EXECUTABLES: list[str] = [
    "controller",
    "simulator",
    "path_publisher",
    "recorder",
    "replay",
]

CONSOLE_SCRIPTS = [
    "mpc-tracker = mpc_tracker.cli:main",
    *(f"{name} = mpc_tracker.nodes.entry:{name}" for name in NODE_EXECUTABLES),
]

setup(
    name=PACKAGE_NAME,
    version=VERSION,
    packages=find_packages(exclude=["test", "test.*"]),
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE_NAME}"]),
        (f"share/{PACKAGE_NAME}", ["package.xml"]),
        (f"share/{PACKAGE_NAME}/launch", sorted(glob("launch/*.py"))),
        (f"share/{PACKAGE_NAME}/config", sorted(glob("config/*.yaml"))),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="mpc_tracker maintainers",
    maintainer_email="maintainers@mpc-tracker.dev",
    description="LTV-MPC path tracker for a car-like robot that tracks its GPS antenna point.",
    license="Apache-2.0",
    python_requires=">=3.11",  # enum.StrEnum
    entry_points={"console_scripts": CONSOLE_SCRIPTS},
)
