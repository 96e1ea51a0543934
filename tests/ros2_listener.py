"""A real ROS 2 node (rclpy on Fast DDS) that listens to the four rollrace topics.

Run by tests/test_ros2_bridge.py with the python of the ROS 2 venv (tests/ros2_venv.sh), never
the project's: it imports nothing of rollrace. Prints "ready" once subscribed, then one JSON line
per message it got (the fields the test checks), and exits once it has `--count` of each topic
(exit 0) or after `--timeout` seconds (exit 1, with what it had).
"""

import argparse
import json
import sys
import time

import rclpy
from geometry_msgs.msg import Vector3Stamped
from nav_msgs.msg import Odometry, Path
from std_msgs.msg import Float64


def _t(stamp) -> float:
    return stamp.sec + 1e-9 * stamp.nanosec


def _xyz(v) -> list:
    return [v.x, v.y, v.z]


def odom(msg: Odometry) -> dict:
    p, q, tw = msg.pose.pose.position, msg.pose.pose.orientation, msg.twist.twist
    return {"stamp": _t(msg.header.stamp), "frame_id": msg.header.frame_id, "child_frame_id": msg.child_frame_id,
            "position": _xyz(p), "orientation": [q.w, q.x, q.y, q.z], "linear": _xyz(tw.linear),
            "angular": _xyz(tw.angular), "covariance_n": len(msg.pose.covariance)}


def path(msg: Path) -> dict:
    return {"stamp": _t(msg.header.stamp), "frame_id": msg.header.frame_id,
            "poses": [[_t(ps.header.stamp), ps.pose.position.x, ps.pose.position.y,
                       ps.pose.orientation.w, ps.pose.orientation.z] for ps in msg.poses]}


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--count", type=int, default=3)
    ap.add_argument("--timeout", type=float, default=60.0)
    args = ap.parse_args()
    rclpy.init()
    node = rclpy.create_node("rollrace_test_listener")
    got = {"odom": [], "plan": [], "ltr": [], "command": []}

    def keep(topic, row) -> None:
        got[topic].append(row)
        print(json.dumps({"topic": topic, **row}), flush=True)

    # Default QoS (reliable, keep last 10): what a ROS 2 tool asks for unless told otherwise.
    node.create_subscription(Odometry, "/rollrace/odom", lambda m: keep("odom", odom(m)), 10)
    node.create_subscription(Path, "/rollrace/plan", lambda m: keep("plan", path(m)), 10)
    node.create_subscription(Float64, "/rollrace/ltr", lambda m: keep("ltr", {"data": m.data}), 10)
    node.create_subscription(Vector3Stamped, "/rollrace/command", lambda m: keep("command", {
        "stamp": _t(m.header.stamp), "frame_id": m.header.frame_id, "vector": _xyz(m.vector)}), 10)
    print("ready", flush=True)
    deadline = time.monotonic() + args.timeout
    while time.monotonic() < deadline and min(len(v) for v in got.values()) < args.count:
        rclpy.spin_once(node, timeout_sec=0.05)
    done = min(len(v) for v in got.values()) >= args.count
    node.destroy_node()
    rclpy.shutdown()
    return 0 if done else 1


if __name__ == "__main__":
    sys.exit(main())
