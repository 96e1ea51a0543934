"""A watcher beside the robot for tests/test_onboard.py's network faults: run inside the robot's
network namespace, it writes one JSON line per observation (CLOCK_MONOTONIC, shared by every
namespace; wall-clock stamps where the robot's own words carry one): the robot's speed and tilt (its own bus), plan arrivals and guard events (the link).

    python tests/onboard_watch.py ROBOT_DOMAIN LINK_DOMAIN LINK_INTERFACE OUT.jsonl SECONDS
"""

import json
import math
import sys
import time

from cyclonedds.sub import DataReader
from cyclonedds.topic import Topic

from controller.link.dds import Stream, participant
from controller.link.msgs import MOCAP_TOPIC, MocapState_
from controller.onboard.msgs import GUARD_TOPIC, PLAN_TOPIC, RELIABLE_QOS, Guard_, Plan_
from controller.plants.pose import quat_to_euler


def main(robot_domain: int, link_domain: int, link_interface: str, out: str, seconds: float) -> None:
    robot, link = participant(robot_domain, "lo"), participant(link_domain, link_interface)
    mocap = Stream(robot, MOCAP_TOPIC, MocapState_, write=False)
    plans = Stream(link, PLAN_TOPIC, Plan_, write=False)
    guards = DataReader(link, Topic(link, GUARD_TOPIC, Guard_), qos=RELIABLE_QOS)
    t_end = time.monotonic() + seconds
    with open(out, "w", buffering=1) as f:
        print(json.dumps({"t": time.monotonic(), "kind": "watching"}), file=f)
        while time.monotonic() < t_end:
            now = time.monotonic()
            m = mocap.newest()
            if m is not None:
                roll, pitch, _ = quat_to_euler(m.quaternion)
                print(json.dumps({"t": now, "kind": "pose", "v": math.hypot(m.velocity[0], m.velocity[1]),
                                  "tilt": max(abs(roll), abs(pitch))}), file=f)
            if plans.newest() is not None:
                print(json.dumps({"t": now, "wall": time.time(), "kind": "plan"}), file=f)
            for g in guards.take(N=16):
                if isinstance(g, Guard_):  # "stamp": when the robot said it (a blackout delays the word)
                    print(json.dumps({"t": now, "kind": "guard", "guard": g.kind, "stamp": g.stamp,
                                      "detail": g.detail}), file=f)
            time.sleep(0.001)


if __name__ == "__main__":
    main(int(sys.argv[1]), int(sys.argv[2]), sys.argv[3], sys.argv[4], float(sys.argv[5]))
