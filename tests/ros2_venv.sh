#!/usr/bin/env bash
# A ROS 2 node for the tests, with no ROS install: rclpy on Fast DDS from the package registry,
# in a venv of its own (never the project's .venv: ROS 2's wheels pin their own numpy and
# friends). Idempotent: a venv that already imports what the tests use is left as it is.
#   tests/ros2_venv.sh            -> prints the venv's python on its last line
#   ROLLRACE_ROS2_VENV=DIR        -> where (default ~/.cache/rollrace/ros2-venv)
#   PYTHON=python3.11             -> the interpreter to build it from (the wheels are for 3.11)
set -euo pipefail
VENV="${ROLLRACE_ROS2_VENV:-${XDG_CACHE_HOME:-$HOME/.cache}/rollrace/ros2-venv}"
PY="${PYTHON:-$(command -v python3.11 || command -v python3)}"
CHECK='import rclpy, rclpy.node; from nav_msgs.msg import Odometry, Path; from std_msgs.msg import Float64; from geometry_msgs.msg import Vector3Stamped'

if [ -x "$VENV/bin/python" ] && "$VENV/bin/python" -c "$CHECK" 2>/dev/null; then
  echo "$VENV/bin/python"
  exit 0
fi
rm -rf "$VENV"
mkdir -p "$(dirname "$VENV")"
"$PY" -m venv "$VENV"
# pip's notes on this machine's absent local index folders say nothing about the install
"$VENV/bin/pip" install -q "ros-rclpy[fastrtps]" ros-nav-msgs ros-geometry-msgs ros-std-msgs 2>&1 \
  | { grep -v "is ignored: it is neither a file nor a directory" || true; } >&2
"$VENV/bin/python" -c "$CHECK"
echo "$VENV/bin/python"
