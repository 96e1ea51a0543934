"""The tests' DDS domains, one block per test file, in one place so no two files share one.

A domain's UDP ports are 7400 + 250 d + a few offsets (the RTPS port mapping, the same in Cyclone
DDS and Fast DDS). From d = 101 on they fall in Linux's ephemeral range (32768-60999), where any
other socket on a busy machine (an HTTP client, a database connection) may already hold the port,
and the participant fails to start ("failed to bind to ANY:53151: address in use", CI on domain
183). So every block lies below 101. Domain 0 is ROS 2's and DDS's default, 1 a developer's
robot-sim: neither is used.
"""

EPHEMERAL_FROM = 101

BLOCKS: dict[str, range] = {
    "mocap_natnet": range(5, 20),
    "link_safety": range(20, 41),
    "go2w_dds": range(41, 70),
    "onboard": range(70, 90),
    "ros2_bridge": range(91, 95),
    "onboard_split": range(95, 97),  # inside network namespaces, kept below 101 all the same
    "controller_service": range(99, 100),
}


def domains(block: str):
    """An iterator over the block's domains: each test takes the next one."""
    return iter(BLOCKS[block])
