"""A ROS 1 arm behind the robot protocol: the bridge, the simulated Sawyer as a ROS node, the
arm files and the message types Debian does not package (docs/ros.md).

rospy is pure Python and comes from Debian's packages (`make ros`), which install for the
system's Python 3.11 under /usr/lib/python3/dist-packages; opto's venv does not see that
directory. Rather than putting all of it on the path (Debian's numpy, yaml and the rest would
then shadow nothing but could fill in for anything the venv lacks), `require_rospy` adds one
finder at the end of the import machinery that serves only ROS's own modules and the few
libraries rospy needs, and only when the venv has none of its own: the venv's packages always
win. Nothing here imports rospy at import time; the ROS commands call `require_rospy` first.
"""

from __future__ import annotations

import importlib.abc
import importlib.machinery
import os
import sys
from collections.abc import Sequence
from pathlib import Path
from types import ModuleType

from opto_cli.errors import OptoError

SYSTEM_PACKAGES = Path("/usr/lib/python3/dist-packages")
"""Where Debian's python3-rospy and friends live (OPTO_ROS_PYTHONPATH overrides it)."""

ROS_MODULES = frozenset(
    {
        # ROS 1 itself (python3-rospy, python3-actionlib, python3-genpy and their dependencies)
        "rospy",
        "rosgraph",
        "roslib",
        "rospkg",
        "roscpp",
        "rosmaster",
        "rosparam",
        "genpy",
        "genmsg",
        "catkin",
        "catkin_pkg",
        "actionlib",
        "message_filters",
        # message packages
        "std_msgs",
        "std_srvs",
        "rosgraph_msgs",
        "actionlib_msgs",
        "geometry_msgs",
        "sensor_msgs",
        "trajectory_msgs",
        # what rospy, rospkg and catkin_pkg import, used only when the venv has no copy
        "yaml",
        "netifaces",
        "defusedxml",
        "distro",
        "dateutil",
        "pyparsing",
        "docutils",
        "six",
    }
)


class _SystemRosFinder(importlib.abc.MetaPathFinder):
    """Finds the modules of ROS_MODULES (and their submodules) in the system's packages."""

    def __init__(self, root: Path) -> None:
        self.root = str(root)

    def find_spec(
        self,
        fullname: str,
        path: Sequence[str] | None,
        target: ModuleType | None = None,
    ) -> importlib.machinery.ModuleSpec | None:
        if "." in fullname or fullname not in ROS_MODULES:
            return None  # submodules are found through their package's __path__
        return importlib.machinery.PathFinder.find_spec(fullname, [self.root])


def system_packages() -> Path:
    return Path(os.environ.get("OPTO_ROS_PYTHONPATH") or SYSTEM_PACKAGES)


def reach_system_ros() -> None:
    """Let this process import ROS's modules from the system's packages (idempotent)."""
    root = system_packages()
    if any(isinstance(f, _SystemRosFinder) for f in sys.meta_path):
        return
    sys.meta_path.append(_SystemRosFinder(root))


def rospy_available() -> bool:
    """Whether rospy, actionlib and genpy can be imported (after `reach_system_ros`)."""
    reach_system_ros()
    import importlib.util

    return all(importlib.util.find_spec(m) is not None for m in ("rospy", "actionlib", "genpy"))


def require_rospy() -> ModuleType:
    """rospy, or OptoError saying how to install it."""
    if not rospy_available():
        raise OptoError(
            f"ROS 1 is not installed here: rospy, actionlib or genpy not found (looked in the "
            f"venv and in {system_packages()})",
            hint="Install Debian's ROS 1 packages with `make ros` (as root, with apt-get), "
            "or set OPTO_ROS_PYTHONPATH to the directory that holds rospy.",
        )
    try:
        import rospy
    except ImportError as exc:  # found, but built for another Python (netifaces is compiled)
        raise OptoError(
            f"ROS 1's packages in {system_packages()} do not import in this Python "
            f"{sys.version_info.major}.{sys.version_info.minor} ({exc})",
            hint="Debian's ROS packages are built for the system's python3 (3.11 on bookworm): "
            "make the venv with the same minor version (make PYTHON=python3.11 .venv/...).",
        ) from None
    module: ModuleType = rospy
    return module
