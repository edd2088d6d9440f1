"""The ROS process environment the stack relies on (no rclpy import here).

:func:`setup_environment` is called by :func:`biped_sim.ros.node_support.init_context` before
``rclpy.init`` (rclpy reads ``ROS_AUTOMATIC_DISCOVERY_RANGE`` at init, not at import) and by the
``biped-walk`` CLI before it starts anything. Importing this module changes nothing.
"""
from __future__ import annotations

import os
import sys


def setup_environment() -> None:
    """Defaults the stack relies on: DDS on loopback, the wheels' share/ on the ament index.

    A user may still choose ``ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET`` explicitly (only unset
    variables are given a value).
    """
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    os.environ.setdefault("AMENT_PREFIX_PATH", sys.prefix)
