"""DDS plumbing shared by the robot link and the simulator behind it (cyclonedds)."""

from __future__ import annotations

import threading

from cyclonedds.domain import Domain, DomainParticipant
from cyclonedds.pub import DataWriter
from cyclonedds.qos import Policy, Qos
from cyclonedds.sub import DataReader
from cyclonedds.topic import Topic

# 500 Hz streams: only the newest sample matters, a lost one is replaced 2 ms later.
STREAM_QOS = Qos(Policy.Reliability.BestEffort, Policy.History.KeepLast(1))

_DOMAINS: dict[tuple[int, str], Domain] = {}  # one configured Domain per (id, interface), kept alive
_LOCK = threading.Lock()


def participant(domain: int, interface: str = "") -> DomainParticipant:
    """A participant on `domain`, bound to `interface` when one is named ("lo" for a local sim)."""
    if interface:
        with _LOCK:
            if (domain, interface) not in _DOMAINS:
                config = ("<CycloneDDS><Domain id=\"any\"><General><Interfaces>"
                          f"<NetworkInterface name=\"{interface}\"/>"
                          "</Interfaces></General></Domain></CycloneDDS>")
                _DOMAINS[(domain, interface)] = Domain(domain, config)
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
