"""DDS plumbing shared by the robot link and the simulator behind it (cyclonedds)."""

from __future__ import annotations

import os
import threading

from cyclonedds.core import DDSException
from cyclonedds.domain import Domain, DomainParticipant
from cyclonedds.pub import DataWriter
from cyclonedds.qos import Policy, Qos
from cyclonedds.sub import DataReader
from cyclonedds.topic import Topic

# 500 Hz streams: only the newest sample matters, a lost one is replaced 2 ms later.
STREAM_QOS = Qos(Policy.Reliability.BestEffort, Policy.History.KeepLast(1))

_DOMAINS: dict[tuple[int, str], Domain] = {}  # one configured Domain per (id, interface), kept alive
_LOCK = threading.Lock()
# Peers of vendor 1.15 (eProsima Fast DDS, the default rmw of ROS 2) are matched by type name
# only: Cyclone 11 cannot resolve the type object Fast DDS 3 announces for a sequence of
# structs (nav_msgs/Path), and an unresolved type never matches, so a ROS 2 node would get
# our Float64 but never our Path. The names and field layouts are ROS 2's own (ros2_msgs).
FASTDDS_BY_NAME = "<Compatibility><IgnoreTypeInformation>1.15</IgnoreTypeInformation></Compatibility>"


def participant(domain: int, interface: str = "") -> DomainParticipant:
    """A participant on `domain`, bound to `interface` when one is named ("lo" for a local sim).

    The domain's configuration is made once: the interface (without one, CYCLONEDDS_URI's
    choice, as for any Cyclone program) and Fast DDS peers matched by name. A domain that this
    process joined first under another interface keeps that one."""
    with _LOCK:
        if (domain, interface) not in _DOMAINS:
            nic = (f"<General><Interfaces><NetworkInterface name=\"{interface}\"/></Interfaces></General>"
                   if interface else "")
            config = f"<CycloneDDS><Domain id=\"any\">{nic}{FASTDDS_BY_NAME}</Domain></CycloneDDS>"
            user = "" if interface else os.environ.get("CYCLONEDDS_URI", "").strip()
            try:
                _DOMAINS[(domain, interface)] = Domain(domain, f"{user},{config}" if user else config)
            except DDSException:  # the domain exists already (made by another interface's call)
                pass
    return DomainParticipant(domain)


class Stream:
    """One topic's newest sample (reader side) or its writer."""

    def __init__(self, dp: DomainParticipant, name: str, msg_type, write: bool):
        self.type = msg_type
        self.topic = Topic(dp, name, msg_type)
        self._writer = DataWriter(dp, self.topic, qos=STREAM_QOS) if write else None
        self._reader = None if write else DataReader(dp, self.topic, qos=STREAM_QOS)

    def write(self, msg) -> None:
        self._writer.write(msg)

    def newest(self):
        """The newest sample that arrived since the last call, or None."""
        got = [s for s in self._reader.take(N=64) if isinstance(s, self.type)]
        return got[-1] if got else None
