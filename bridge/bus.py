"""Opening a CAN bus from configuration (python-can), with auto-detection.

``auto`` takes SocketCAN on ``vcan0`` if that interface exists and is up, otherwise python-can's
``udp_multicast`` on an interface-local IPv6 group (``ff11::…``: the kernel never puts it on a wire),
a fresh group and port for every run so that parallel runs never mix. ``virtual`` is python-can's
in-process bus (both nodes in one process), ``socketcan`` takes a channel, and any other name is
passed to python-can as an interface with ``channel``, ``bitrate``, ``fd`` and ``options``.
"""

from __future__ import annotations

import os
import random
from dataclasses import dataclass, field, replace
from pathlib import Path

import can

from bridge import rxguard, udpwire
from bridge.errors import RunFailed
from bridge.loopback import drop_own

MULTICAST_PREFIX = "ff11::4d54:4a53"  # interface-local scope; "MTJS"
# Where two nodes started by hand (mtjsim plant / mtjsim controller, no runner) meet by default.
DEFAULT_GROUP, DEFAULT_PORT = f"{MULTICAST_PREFIX}:0:1", 43113
IFF_UP = 0x1
ARPHRD_CAN = 280


class BusError(RunFailed):
    """No bus could be opened; the message says what was tried and what to do."""


@dataclass(frozen=True)
class BusConfig:
    interface: str = "auto"
    channel: str = ""
    port: int = 0
    bitrate: int = 1_000_000
    fd: bool = False
    options: dict = field(default_factory=dict)


def interface_up(name: str) -> bool:
    """True if `name` is a CAN network interface (e.g. vcan0) and it is up."""
    base = Path("/sys/class/net") / name
    try:
        kind = int((base / "type").read_text())
        flags = int((base / "flags").read_text(), 16)
    except (OSError, ValueError):
        return False
    return kind == ARPHRD_CAN and bool(flags & IFF_UP)


def fresh_multicast() -> tuple[str, int]:
    """A group and port of our own: interface-local scope, random per run."""
    rng = random.SystemRandom()
    group = f"{MULTICAST_PREFIX}:{rng.randrange(1, 0xFFFF):x}:{os.getpid() & 0xFFFF:x}"
    return group, rng.randrange(40000, 60000)


def resolve(config: BusConfig, fresh: bool = True) -> BusConfig:
    """Makes the choice `auto` stands for, and gives udp_multicast a group and port if it has none:
    a fresh one per run (`fresh`, the runner) or the well-known default (nodes started by hand)."""
    if config.interface == "auto":
        if interface_up("vcan0"):
            return replace(config, interface="socketcan", channel="vcan0")
        config = replace(config, interface="udp_multicast", channel="")
    if config.interface == "udp_multicast" and (not config.channel or not config.port):
        group, port = fresh_multicast() if fresh else (DEFAULT_GROUP, DEFAULT_PORT)
        config = replace(config, channel=config.channel or group, port=config.port or port)
    if config.interface == "udp_multicast" and not config.channel.lower().startswith(("ff11:", "ff01:")):
        raise BusError(f"udp_multicast group {config.channel!r} is not interface-local (ff11::/16 or ff01::/16): "
                       "mtjsim only sends traffic that stays inside this host")
    if config.interface == "virtual" and not config.channel:
        config = replace(config, channel=f"mtjsim-{os.getpid()}-{random.SystemRandom().randrange(1 << 30)}")
    if config.interface == "socketcan" and not config.channel:
        config = replace(config, channel="vcan0")
    return config


def open_bus(config: BusConfig, receive_ids: frozenset[int] | set[int] | None = None) -> can.BusABC:
    """Opens the configured (resolved) bus. `receive_ids` becomes a kernel filter on SocketCAN (frames
    of other IDs are never delivered; a node takes all of ours, its own included, to count a third party's frames
    on them); elsewhere the receiver skips them itself (see bridge.link)."""
    filters = None
    if receive_ids is not None and config.interface == "socketcan":
        filters = [{"can_id": i, "can_mask": 0x7FF, "extended": False} for i in sorted(receive_ids)]
    kind = config.interface
    try:
        if kind == "udp_multicast":
            rxguard.guard_udp_multicast()  # a datagram's fields checked before python-can builds a message of them
            # opened for CAN FD whatever bus.fd says: python-can would otherwise drop an FD frame on a classical
            # bus unseen, and the receiver counts it (bridge.link: every frame of ours has the bus's format)
            bus = can.Bus(interface=kind, channel=config.channel, port=config.port, fd=True, hop_limit=1)
            drop_own(bus)  # its own frames no longer come back to it (bridge.loopback)
            udpwire.install(bus)  # the same datagrams, written and read at less cost
            return bus
        if kind == "virtual":
            return can.Bus(interface=kind, channel=config.channel, receive_own_messages=False)
        if kind == "socketcan":
            if not Path("/sys/class/net", config.channel).exists():
                raise BusError(f"no network interface {config.channel!r}; create it with: modprobe vcan && "
                               f"ip link add {config.channel} type vcan && ip link set up {config.channel}")
            return can.Bus(interface=kind, channel=config.channel, fd=config.fd, can_filters=filters,
                           ignore_rx_error_frames=True)
        if kind == "auto":
            raise BusError("resolve() the configuration before opening it")
        return can.Bus(interface=kind, channel=config.channel or None, bitrate=config.bitrate, fd=config.fd,
                       **config.options)
    except BusError:
        raise
    except (can.CanError, OSError, ValueError, ImportError) as exc:
        hint = ""
        if kind == "udp_multicast":
            hint = (" (udp_multicast needs a multicast-capable network interface other than lo; in a VM: "
                    "ip link add dummy0 type dummy && ip link set dummy0 multicast on up)")
        raise BusError(f"cannot open {kind} bus on {config.channel!r}: {exc}{hint}") from exc


def describe(config: BusConfig) -> str:
    port = f" port {config.port}" if config.interface == "udp_multicast" else ""
    return f"{config.interface} {config.channel}{port}{' (CAN FD)' if config.fd else ''}"
