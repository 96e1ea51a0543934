"""A real ROS 2 node (rclpy on Fast DDS) that publishes geometry_msgs/PoseStamped, as a ROS 2
motion-capture driver does (default QoS: reliable, keep last 10).

Run by tests/test_mocap_natnet.py with the python of the ROS 2 venv (tests/ros2_venv.sh), never
the project's: it imports nothing of rollrace. Prints "ready", then publishes at --hz for
--seconds: sample k has stamp k / hz, position (k / hz, 1, 0.3), a yaw of 0.01 k rad, frame
"world".
"""

import argparse
import math
import time

import rclpy
from geometry_msgs.msg import PoseStamped


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--topic", default="/mocap/go2w/pose")
    ap.add_argument("--hz", type=float, default=100.0)
    ap.add_argument("--seconds", type=float, default=10.0)
    args = ap.parse_args()
    rclpy.init()
    node = rclpy.create_node("rollrace_test_pose_talker")
    pub = node.create_publisher(PoseStamped, args.topic, 10)
    print("ready", flush=True)
    t0 = time.monotonic()
    k = 0
    while time.monotonic() - t0 < args.seconds:
        msg = PoseStamped()
        t = k / args.hz
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(int(round(t * 1e9)), 1_000_000_000)
        msg.header.frame_id = "world"
        msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = t, 1.0, 0.3
        yaw = 0.01 * k
        msg.pose.orientation.z, msg.pose.orientation.w = math.sin(yaw / 2), math.cos(yaw / 2)
        pub.publish(msg)
        k += 1
        time.sleep(max(0.0, t0 + k / args.hz - time.monotonic()))
    node.destroy_node()
    rclpy.shutdown()


if __name__ == "__main__":
    main()
