"""udp_multicast without its own echo: a node's own datagrams dropped by the kernel, not read and skipped.

python-can's ``udp_multicast`` bus sends from the socket it receives on, and a host-local multicast group
loops every datagram back to every member on the host, the sender included: each node read (a poll, a
``recvmsg``, an unpack into a ``can.Message``) every frame it sent, only to skip it. That was half of what
the plant received (15 of 24 frames a tick for the free-flyer). :func:`drop_own` gives the bus a second
socket to send from, bound to a port of its own, and attaches a classic BPF socket filter to the
receiving socket that drops datagrams from that port: the kernel discards them before they are queued.
The wire format is python-can's, unchanged: any other member of the group (a logger, another tool)
receives the frames as before, only from another source port.

It reaches into the bus's ``_multicast`` (python-can 4's ``GeneralPurposeUdpMulticastBus``). Where that is
not as expected, or the kernel refuses the filter, the bus is left as it was: the node skips its own
frames itself (bridge.link), only slower.
"""

from __future__ import annotations

import ctypes
import os
import platform
import socket
import struct
from typing import Any

import can

SO_ATTACH_FILTER = 26  # <asm-generic/socket.h>
_LDH_ABS, _JEQ_K, _RET_K = 0x28, 0x15, 0x06  # BPF_LD|BPF_H|BPF_ABS, BPF_JMP|BPF_JEQ|BPF_K, BPF_RET|BPF_K


def _own_port_filter(port: int) -> list[tuple[int, int, int, int]]:
    """A UDP socket's filter sees the datagram from its UDP header on: offset 0 is the source port."""
    return [(_LDH_ABS, 0, 0, 0),  # A = source port
            (_JEQ_K, 0, 1, port),  # A == port ? next : skip one
            (_RET_K, 0, 0, 0),  # drop
            (_RET_K, 0, 0, 0xFFFFFFFF)]  # keep it whole


def _attach(sock: socket.socket, program: list[tuple[int, int, int, int]]) -> None:
    code = b"".join(struct.pack("HBBI", *insn) for insn in program)
    buf = ctypes.create_string_buffer(code, len(code))
    fprog = struct.pack("HL", len(program), ctypes.addressof(buf))  # struct sock_fprog {len; *filter}
    sock.setsockopt(socket.SOL_SOCKET, SO_ATTACH_FILTER, fprog)


def drop_own(bus: can.BusABC) -> bool:
    """Makes the udp_multicast `bus` send from its own port and drop what comes from it; True if done."""
    multicast: Any = getattr(bus, "_multicast", None)  # python-can's internals: checked below, not typed
    receiving = getattr(multicast, "_socket", None)
    destination = getattr(multicast, "_send_destination", None)
    if not isinstance(receiving, socket.socket) or destination is None or not callable(getattr(multicast, "send",
                                                                                               None)):
        return False
    sender = socket.socket(receiving.family, socket.SOCK_DGRAM)
    try:
        if receiving.family == socket.AF_INET6:
            sender.setsockopt(socket.IPPROTO_IPV6, socket.IPV6_MULTICAST_HOPS, struct.pack("@I", multicast.hop_limit))
            sender.setsockopt(socket.IPPROTO_IPV6, socket.IPV6_MULTICAST_LOOP, 1)
            sender.bind(("::", 0))
        else:
            sender.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_TTL, struct.pack("@I", multicast.hop_limit))
            sender.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_LOOP, 1)
            sender.bind(("0.0.0.0", 0))
        _attach(receiving, _own_port_filter(sender.getsockname()[1]))
    except OSError:
        sender.close()
        return False

    last_timeout: list[float | None] = [None]
    sent = [0]  # datagrams sent from the second port: the filter drops each one's loopback copy

    def send(data: bytes, timeout: float | None = None) -> None:
        sent[0] += 1
        try:
            if timeout != last_timeout[0]:  # a system call: only when it changes (python-can does the same)
                sender.settimeout(timeout)
                last_timeout[0] = timeout
            if sender.sendto(data, destination) < len(data):
                raise can.CanTimeoutError()
        except TimeoutError:
            raise can.CanTimeoutError() from None
        except OSError as error:
            raise can.CanOperationError("failed to send via socket") from error

    multicast.send = send  # this bus's sends, from now on
    multicast.own_filtered = lambda: sent[0]  # what the kernel counts as dropped by the filter
    shutdown = multicast.shutdown

    def shutdown_both() -> None:
        sender.close()
        shutdown()

    multicast.shutdown = shutdown_both
    return True


def echoes_own(bus: object) -> bool:
    """True if `bus` (or the bus it wraps) hands a node its own frames back: udp_multicast where :func:`drop_own`
    could not be applied. (SocketCAN and the virtual bus never do: python-can's receive_own_messages is off.)"""
    inner = getattr(bus, "inner", bus)
    multicast = getattr(inner, "_multicast", None)
    return multicast is not None and not hasattr(multicast, "own_filtered")


# Linux: a socket's memory figures, sk_drops among them (55 in the generic ABI; another number on a few
# architectures, where it is not used)
SO_MEMINFO = getattr(socket, "SO_MEMINFO", None if platform.machine().startswith(("parisc", "sparc")) else 55)
SK_MEMINFO_DROPS = 8  # its index in SO_MEMINFO's array of 9 u32 (include/uapi/linux/sock_diag.h)


def kernel_drops(bus: object) -> int | None:
    """Frames the kernel dropped for the `bus`'s receiving socket, unread (its receive buffer full: a flood, or a
    node that could not read in time): for udp_multicast, datagrams other than the node's own, from
    /proc/net/udp6 (udp), whose count includes what the socket filter of :func:`drop_own` dropped; for SocketCAN,
    the socket's own drop count (``SO_MEMINFO``: the kernel's CAN filters are not drops, a full buffer is); None
    for another bus or where the kernel does not say."""
    can_socket = getattr(bus, "socket", None)  # python-can's SocketcanBus
    if isinstance(can_socket, socket.socket) and can_socket.family == getattr(socket, "AF_CAN", -1):
        if SO_MEMINFO is None:
            return None
        try:
            info = can_socket.getsockopt(socket.SOL_SOCKET, SO_MEMINFO, 4 * (SK_MEMINFO_DROPS + 1))
            return struct.unpack(f"{SK_MEMINFO_DROPS + 1}I", info[:4 * (SK_MEMINFO_DROPS + 1)])[SK_MEMINFO_DROPS]
        except (OSError, struct.error):
            return None
    multicast = getattr(bus, "_multicast", None)
    receiving = getattr(multicast, "_socket", None)
    own = getattr(multicast, "own_filtered", lambda: 0)
    if not isinstance(receiving, socket.socket):
        return None
    try:
        inode = str(os.fstat(receiving.fileno()).st_ino)
        for table in ("/proc/net/udp6", "/proc/net/udp"):
            with open(table) as f:
                for line in f.readlines()[1:]:
                    fields = line.split()
                    if len(fields) >= 13 and fields[9] == inode:
                        return int(fields[-1]) - own()
    except (OSError, ValueError):
        return None
    return None
