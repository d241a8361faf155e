"""python-can's udp_multicast wire format, written and read without the general msgpack path for the frames
every node sends: byte for byte the same datagrams, the same messages read, the same errors.

python-can packs a message (``can.interfaces.udp_multicast.utils.pack_message``) as a msgpack map of 11 fields
in a fixed order (timestamp, arbitration_id, is_extended_id, is_remote_frame, is_error_frame, channel, dlc,
data, is_fd, bitrate_switch, error_state_indicator); a msgpack map is its keys' and values' encodings one after
the other, so a datagram is a fixed head, the timestamp's float, the middle from ``arbitration_id`` to the
``data`` key (fixed for an ID and its flags and DLC), the data as msgpack ``bin``, and the tail (the FD flags).
:func:`pack` writes the middle and the tail once per kind of frame (msgpack's own encoding of them) and joins;
anything not of the plain kind (a timestamp that is no float, a channel, a flag that is no bool, data that is no
bytes or bytearray, …) is packed by python-can's ``pack_message`` itself. ``tests/test_udpwire.py`` checks the
two against each other.

Receiving (:func:`install`): a receive that must not
wait reads the socket without asking ``select`` first (``MSG_DONTWAIT``: one system call, not two), the
kernel's timestamp is read as python-can reads it, and a datagram whose middle and tail are ones read before
from a plain message (:data:`LEARNED_MAX` of them at most: a third party cannot grow the table beyond it), whose
timestamp is a float and whose data is a ``bin`` of at most 64 bytes followed by a learned tail that ends exactly
at the datagram's end, is made into its ``can.Message`` directly, and checked by python-can's own
``Message._check`` as ``check=True`` does (a failure there is python-can's ``could not unpack received message``
as before: bridge.rxguard counts it by the same reason). Any other datagram is unpacked as before
(bridge.rxguard.unpack_guarded, msgpack). A third party that fills the table first (some 4096 frames of as many
layouts) sends the genuine frames down that path from then on: slower (≈ 14 µs a frame instead of 8), never wrong.
"""

from __future__ import annotations

import select
import socket
import struct
from typing import Any

import can
import msgpack

_HEAD = b"\x8b" + msgpack.packb("timestamp")  # a map of 11 fields (fixmap), its first key
_FLOAT = struct.Struct(">d")
_TIMESPEC = struct.Struct("@ll")
_DATA_KEY = msgpack.packb("data")
LEARNED_MAX = 4096  # middles (and tails) learned from datagrams read, at most
_Message = can.Message
_new_message = can.Message.__new__
_bool = bool
_float = float
_int = int


def _fields(*pairs) -> bytes:
    return b"".join(msgpack.packb(k) + msgpack.packb(v, use_bin_type=True) for k, v in pairs)


def _middle(ident: int, ext: bool, rtr: bool, err: bool, dlc: int) -> bytes:
    """From the arbitration_id key to the data key (channel None), as msgpack writes them."""
    return _fields(("arbitration_id", ident), ("is_extended_id", ext), ("is_remote_frame", rtr),
                   ("is_error_frame", err), ("channel", None), ("dlc", dlc)) + _DATA_KEY


def _tail(fd: bool, brs: bool, esi: bool) -> bytes:
    return _fields(("is_fd", fd), ("bitrate_switch", brs), ("error_state_indicator", esi))


_middles: dict[tuple, bytes] = {}
_tails: dict[tuple, bytes] = {}


def pack(msg: can.Message) -> bytes:
    """``pack_message(msg)``, byte for byte (see the module)."""
    ts, ident, ext, rtr, err = msg.timestamp, msg.arbitration_id, msg.is_extended_id, msg.is_remote_frame, \
        msg.is_error_frame
    fd, brs, esi, dlc, data = msg.is_fd, msg.bitrate_switch, msg.error_state_indicator, msg.dlc, msg.data
    kind = type(data)
    if type(ts) is not _float or msg.channel is not None or type(ident) is not _int or type(dlc) is not _int or \
            (kind is not bytearray and kind is not bytes) or len(data) > 255 or type(ext) is not _bool or \
            type(rtr) is not _bool or type(err) is not _bool or type(fd) is not _bool or type(brs) is not _bool or \
            type(esi) is not _bool:
        from can.interfaces.udp_multicast.utils import pack_message

        return pack_message(msg)
    key = (ident, ext, rtr, err, dlc)
    middle = _middles.get(key)
    if middle is None:
        middle = _middle(*key)
        if len(_middles) < LEARNED_MAX:
            _middles[key] = middle
    flags = (fd, brs, esi)
    tail = _tails.get(flags)
    if tail is None:
        tail = _tails[flags] = _tail(*flags)  # (8 of them at most)
    return b"".join((_HEAD, b"\xcb", _FLOAT.pack(ts), middle, b"\xc4", bytes((len(data),)), data, tail))


# what a middle and a tail read stand for: (arbitration_id, is_extended_id, is_error_frame, dlc), (is_fd,
# bitrate_switch, error_state_indicator); learned from the messages msgpack read (plain ones: see _learn)
_read_middles: dict[bytes, tuple[int, bool, bool, int]] = {}
_read_tails: dict[bytes, tuple[bool, bool, bool]] = {}
_AT = len(_HEAD) + 9  # where the middle starts: after the head and the timestamp (0xcb and 8 bytes)


def _split(raw: bytes) -> tuple[bytes, int, int, bytes] | None:
    """(middle, where the data starts, its length, tail) if `raw` has the plain layout, else None."""
    if len(raw) <= _AT or not raw.startswith(_HEAD) or raw[len(_HEAD)] != 0xCB:
        return None
    end = raw.find(_DATA_KEY, _AT)
    if end < 0:
        return None
    end += len(_DATA_KEY)
    if end + 2 > len(raw) or raw[end] != 0xC4:
        return None
    n = raw[end + 1]
    start = end + 2
    if n > 64 or start + n > len(raw):
        return None
    return raw[_AT:end], start, n, raw[start + n:]


def _learn(raw: bytes, msg: can.Message) -> None:
    """A datagram msgpack read into a plain message: its middle and tail, for the next ones."""
    if len(_read_middles) >= LEARNED_MAX or msg.channel is not None or msg.is_remote_frame:
        return
    parts = _split(raw)
    if parts is None:
        return
    middle, _, n, tail = parts
    fields = (msg.arbitration_id, msg.is_extended_id, msg.is_error_frame, msg.dlc)
    flags = (msg.is_fd, msg.bitrate_switch, msg.error_state_indicator)
    if not all(type(f) is bool for f in (*fields[1:3], *flags)) or type(fields[0]) is not int or \
            type(fields[3]) is not int or len(msg.data) != n:
        return
    if middle == _middle(fields[0], fields[1], False, fields[2], fields[3]) and tail == _tail(*flags):
        _read_middles[middle] = fields
        _read_tails[tail] = flags


def unpack(raw: bytes, timestamp: float, slow) -> can.Message:
    """``slow(raw, replace={"timestamp": timestamp}, check=True)`` (bridge.rxguard.unpack_guarded), for the
    datagrams of a known layout without msgpack (see the module)."""
    parts = _split(raw)
    if parts is not None:
        middle, start, n, tail = parts
        fields = _read_middles.get(middle)
        flags = _read_tails.get(tail)
        if fields is not None and flags is not None:
            m = _new_message(_Message)  # (Message(**fields, check=True), its fields set as the constructor sets them)
            m.timestamp = timestamp
            m.arbitration_id, m.is_extended_id, m.is_error_frame, m.dlc = fields
            m.is_remote_frame = False
            m.channel = None
            m.is_fd, m.bitrate_switch, m.error_state_indicator = flags
            m.is_rx = True
            m.data = bytearray(raw[start:start + n])
            m._check()
            return m
    msg = slow(raw, replace={"timestamp": timestamp}, check=True)
    _learn(raw, msg)
    return msg


def install(bus: Any) -> bool:
    """Gives python-can's udp_multicast `bus` the send and the receive above (after bridge.loopback.drop_own,
    whose send it calls); True if done. Left as it is where python-can's internals are not as expected."""
    from can.interfaces.udp_multicast import bus as udp

    multicast: Any = getattr(bus, "_multicast", None)  # python-can's internals: checked below, not typed
    sock = getattr(multicast, "_socket", None)
    if not isinstance(bus, udp.UdpMulticastBus) or not isinstance(sock, socket.socket) or \
            not getattr(multicast, "timestamp_nanosecond", False) or \
            not isinstance(getattr(multicast, "max_buffer", None), int):
        return False
    fd_bus = bus._can_protocol is can.CanProtocol.CAN_FD
    send_datagram = multicast.send
    size, ancillary = multicast.max_buffer, socket.CMSG_SPACE(_TIMESPEC.size)
    recvmsg, dontwait, wait = sock.recvmsg, socket.MSG_DONTWAIT, select.select
    level, kind = socket.SOL_SOCKET, udp.SO_TIMESTAMPNS

    def send(msg: can.Message, timeout: float | None = None) -> None:  # (UdpMulticastBus.send)
        if not fd_bus and msg.is_fd:
            raise can.CanOperationError("cannot send FD message over bus with CAN FD disabled")
        send_datagram(pack(msg), timeout)

    def recv_internal(timeout: float | None) -> tuple[can.Message | None, bool]:  # (UdpMulticastBus._recv_internal)
        if timeout is not None and timeout <= 0:  # what is queued: read it, or there is none
            try:
                raw, anc, _, _ = recvmsg(size, ancillary, dontwait)
            except BlockingIOError:
                return None, False
            except OSError as exc:  # (what python-can's select would have said first)
                raise can.CanOperationError(f"Failed to wait for IP/UDP socket: {exc}") from exc
        else:
            try:
                ready, _, _ = wait([sock], [], [], timeout)
            except OSError as exc:
                raise can.CanOperationError(f"Failed to wait for IP/UDP socket: {exc}") from exc
            if not ready:
                return None, False
            raw, anc, _, _ = recvmsg(size, ancillary)
        if len(anc) != 1:
            raise can.CanOperationError("Only requested a single extra field but got a different amount")
        cmsg_level, cmsg_type, cmsg_data = anc[0]
        if cmsg_level != level or cmsg_type != kind:
            raise can.CanOperationError("received control message type that was not requested")
        seconds, nanoseconds = _TIMESPEC.unpack(cmsg_data)
        if nanoseconds >= 1e9:
            raise can.CanOperationError(
                f"Timestamp nanoseconds field was out of range: {nanoseconds} not less than 1e9")
        try:
            msg = unpack(raw, seconds + nanoseconds * 1.0e-9, udp.unpack_message)
        except Exception as exception:
            raise can.CanOperationError("could not unpack received message") from exception
        if not fd_bus and msg.is_fd:
            return None, False
        return msg, False

    bus.send = send  # type: ignore[method-assign]  # (this bus's, from now on)
    bus._recv_internal = recv_internal  # type: ignore[method-assign]
    return True
