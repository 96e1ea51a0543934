"""What a run publishes on ROS 2, and when it does: topic names, rates, frames, the domain and
which runs have it on by default. Plain data (no DDS import), so the CLI and the server can
decide on `ros2` without loading cyclonedds; `controller.link.ros2_bridge` publishes it."""

from __future__ import annotations

import os

ODOM, PLAN, LTR, COMMAND = "/rollrace/odom", "/rollrace/plan", "/rollrace/ltr", "/rollrace/command"
TOPICS = (ODOM, PLAN, LTR, COMMAND)
# Highest rate of each on the run's clock [Hz]. The state and the LTR come with the loop's
# 50 Hz telemetry; the plan with each new MPC solution (10 Hz); the command is the telemetry's,
# thinned to the MPC's rate, at which it changes.
RATES_HZ = {ODOM: 50.0, PLAN: 10.0, LTR: 50.0, COMMAND: 10.0}
WORLD_FRAME, BASE_FRAME = "world", "base"
# ROS 2's default domain; ROS_DOMAIN_ID overrides it as for any ROS 2 node.
DEFAULT_DOMAIN = 0
# Plants whose runs publish by default: the real robot, where a lab watches it from ROS 2
# (rviz, rosbag). Simulated runs publish only when asked (`--ros2`, "ros2": true).
DEFAULT_ON_PLANTS = ("go2w",)


def ros_domain_id(environ=os.environ) -> int:
    """ROS_DOMAIN_ID as ROS 2 reads it (unset or empty: 0); ValueError for anything else than
    a domain id (0-232, the ids whose DDS ports fit in 16 bits)."""
    raw = environ.get("ROS_DOMAIN_ID", "").strip()
    if not raw:
        return DEFAULT_DOMAIN
    try:
        domain = int(raw)
    except ValueError:
        raise ValueError(f"ROS_DOMAIN_ID must be an integer, got {raw!r}") from None
    if not 0 <= domain <= 232:
        raise ValueError(f"ROS_DOMAIN_ID must be 0-232, got {domain}")
    return domain


def ros2_on(flag: bool | None, plant: str) -> bool:
    """Whether a run publishes on ROS 2: the flag when given, else the plant's default."""
    return bool(flag) if flag is not None else plant in DEFAULT_ON_PLANTS
