"""The `--mocap` option: which motion-capture source a run reads the trunk's pose from (a parser,
pure, so the CLI, the API and the plant all reject the same strings with the same words).

  dds                                   our MocapState_ on rt/rollrace/mocap (robot-sim, a lab bridge)
  ros2:TOPIC[,domain=N][,interface=IF]  a geometry_msgs/PoseStamped topic (ROS 2 naming over DDS;
                                        domain: ROS_DOMAIN_ID, else 0)
  natnet:SERVER[:RIGID_BODY][,OPTION=VALUE...]
                                        OptiTrack Motive's NatNet stream; RIGID_BODY a name or an
                                        id (default go2w); options: mode=multicast|unicast
                                        (default multicast, Motive's default), local=IP (this
                                        machine's address toward the server; default: the one
                                        the route to SERVER uses), group=IP (239.255.42.99),
                                        command_port=N (1510), data_port=N (1511)
"""

from __future__ import annotations

import ipaddress
import os
import re
from dataclasses import dataclass

DEFAULT_RIGID_BODY = "go2w"
DEFAULT_GROUP = "239.255.42.99"
USAGE = "use dds, ros2:TOPIC or natnet:SERVER[:RIGID_BODY]"

_HOST = re.compile(r"^[A-Za-z0-9]([A-Za-z0-9.-]{0,251}[A-Za-z0-9])?$")
_ROS_TOKEN = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")
_IFACE = re.compile(r"^[A-Za-z0-9_.:-]{1,15}$")


class MocapSpecError(ValueError):
    """A `--mocap` string that names no source we can open; the message is one line."""


@dataclass(frozen=True)
class MocapSpec:
    kind: str  # "dds" | "ros2" | "natnet"
    topic: str = ""  # ros2: the ROS 2 topic, absolute ("/mocap/go2w/pose")
    domain: int | None = None  # ros2: the ROS 2 domain (None: ROS_DOMAIN_ID, else 0)
    interface: str = ""  # ros2: the network interface to bind ("": cyclonedds' choice)
    server: str = ""  # natnet: the Motive host
    rigid_body: str | int = DEFAULT_RIGID_BODY  # natnet: by name (str) or id (int)
    multicast: bool = True
    local: str = ""  # natnet: this machine's address ("": from the route to the server)
    group: str = DEFAULT_GROUP
    command_port: int = 1510
    data_port: int = 1511

    def __str__(self) -> str:
        if self.kind == "dds":
            return "dds"
        if self.kind == "ros2":
            opts = ([f"domain={self.domain}"] if self.domain is not None else []) + (
                [f"interface={self.interface}"] if self.interface else [])
            return ",".join([f"ros2:{self.topic}", *opts])
        opts = [] if self.multicast else ["mode=unicast"]
        opts += [f"local={self.local}"] if self.local else []
        opts += [f"group={self.group}"] if self.group != DEFAULT_GROUP else []
        opts += [f"command_port={self.command_port}"] if self.command_port != 1510 else []
        opts += [f"data_port={self.data_port}"] if self.data_port != 1511 else []
        return ",".join([f"natnet:{self.server}:{self.rigid_body}", *opts])

    def ros_domain(self) -> int:
        """The ROS 2 domain: the spec's, else ROS_DOMAIN_ID, else 0 (as ROS 2 itself)."""
        if self.domain is not None:
            return self.domain
        env = os.environ.get("ROS_DOMAIN_ID", "").strip()
        return _domain(env, "ROS_DOMAIN_ID") if env else 0


def _fail(text: str, why: str) -> None:
    raise MocapSpecError(f"--mocap {text!r}: {why}")


def _domain(value: str, what: str) -> int:
    if not value.isdigit() or int(value) > 232:  # cyclonedds' (and ROS 2's) domain ids: 0-232
        raise MocapSpecError(f"{what} {value!r} must be a DDS domain id, 0 to 232")
    return int(value)


def _ipv4(text: str, value: str, what: str, multicast: bool = False) -> str:
    try:
        addr = ipaddress.IPv4Address(value)
    except ValueError:
        _fail(text, f"{what} {value!r} is not an IPv4 address")
    if multicast and not addr.is_multicast:
        _fail(text, f"{what} {value!r} is not a multicast address (224.0.0.0/4)")
    return value


def _port(text: str, value: str, what: str) -> int:
    if not value.isdigit() or not 0 < int(value) < 65536:
        _fail(text, f"{what} {value!r} must be a port, 1 to 65535")
    return int(value)


def _options(text: str, parts: list[str], allowed: tuple[str, ...]) -> dict[str, str]:
    out: dict[str, str] = {}
    for part in parts:
        key, eq, value = part.partition("=")
        key, value = key.strip(), value.strip()
        if not eq or not value:
            _fail(text, f"option {part!r} must be KEY=VALUE ({', '.join(allowed)})")
        if key not in allowed:
            _fail(text, f"unknown option {key!r} (known: {', '.join(allowed)})")
        if key in out:
            _fail(text, f"option {key!r} given twice")
        out[key] = value
    return out


def ros_topic_name(text: str, topic: str) -> str:
    """A ROS 2 topic name made absolute ("mocap/go2w" -> "/mocap/go2w"), or MocapSpecError."""
    if not topic or topic in ("/", "~"):
        _fail(text, "no topic (ros2:TOPIC, e.g. ros2:/mocap/go2w/pose)")
    tokens = topic.lstrip("/").split("/")
    if any(not _ROS_TOKEN.match(t) for t in tokens):
        _fail(text, f"topic {topic!r} is not a ROS 2 name (tokens of letters, digits and _ split by /, "
                    "none starting with a digit)")
    return "/" + "/".join(tokens)


def parse_mocap(text: str) -> MocapSpec:
    """The source a `--mocap` string names (see the module's docstring), or MocapSpecError."""
    raw = text
    text = (text or "").strip()
    if not text:
        _fail(raw, f"empty ({USAGE})")
    kind, colon, rest = text.partition(":")
    kind = kind.strip().lower()
    if kind == "dds":
        if colon:
            _fail(raw, "dds takes nothing after it (its topic and domain are the robot link's)")
        return MocapSpec("dds")
    if kind == "ros2":
        head, *opts = rest.split(",")
        o = _options(raw, opts, ("domain", "interface"))
        if "interface" in o and not _IFACE.match(o["interface"]):
            _fail(raw, f"interface {o['interface']!r} is not a network interface name")
        domain = None
        if "domain" in o:
            try:
                domain = _domain(o["domain"], "domain")
            except MocapSpecError as exc:
                _fail(raw, str(exc))
        return MocapSpec("ros2", topic=ros_topic_name(raw, head.strip()), domain=domain,
                         interface=o.get("interface", ""))
    if kind == "natnet":
        head, *opts = rest.split(",")
        server, _, body = head.strip().partition(":")
        server, body = server.strip(), body.strip()
        if not server:
            _fail(raw, "no server (natnet:SERVER[:RIGID_BODY], e.g. natnet:192.168.1.10:go2w)")
        if not _HOST.match(server):
            _fail(raw, f"server {server!r} is not an IPv4 address or a host name")
        if ":" in body:
            _fail(raw, f"rigid body {body!r} has a ':' (natnet:SERVER[:RIGID_BODY])")
        rigid: str | int = DEFAULT_RIGID_BODY if not body else (int(body) if body.isdigit() else body)
        o = _options(raw, opts, ("mode", "local", "group", "command_port", "data_port"))
        mode = o.get("mode", "multicast").lower()
        if mode not in ("multicast", "unicast"):
            _fail(raw, f"mode {o['mode']!r} must be multicast or unicast")
        return MocapSpec(
            "natnet", server=server, rigid_body=rigid, multicast=mode == "multicast",
            local=_ipv4(raw, o["local"], "local") if "local" in o else "",
            group=_ipv4(raw, o.get("group", DEFAULT_GROUP), "group", multicast=True),
            command_port=_port(raw, o.get("command_port", "1510"), "command_port"),
            data_port=_port(raw, o.get("data_port", "1511"), "data_port"))
    _fail(raw, f"unknown source {kind!r} ({USAGE})")
    raise AssertionError  # unreachable: _fail raises
