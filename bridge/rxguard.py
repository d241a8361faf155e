"""What the bus brings, taken as it comes: a receive that never raises for it.

A node reads a bus that anyone may write to. Nothing a third party puts on it may end the node, so every
malformation is counted by reason (:data:`REASONS`, the node's ``malformed_rx``) and skipped:

- at the transport (:func:`receive`): ``undecodable`` — a datagram that is no python-can message at all
  (udp_multicast: python-can raises ``CanOperationError("could not unpack received message")`` from ``recv``
  for any datagram it cannot unpack, after it has read it: the next one is unaffected); ``bad_field`` — a
  message with a field python-can refuses (a DLC of 99, an ID ≥ 2¹¹ for a standard frame, an unknown field)
  or one it lets through but no node can take (an ID that is no int, a flag that is no bool, data that is no
  bytes or longer than 64);
- at the frame (:class:`bridge.link.Link`), on one of our IDs: ``length`` (not the DBC's), ``authenticator_length``
  (an authenticator frame of the wrong length: a short one), ``extended_id`` (an extended frame whose ID equals
  one of ours: the DBC's are standard), ``remote_frame``, ``error_frame`` (any ID), ``fd_on_classical`` and
  ``classical_on_fd`` (the frame format is the bus's, ``bus.fd``, for every frame of ours), ``bad_enum`` (a
  heartbeat whose State or Fault is no value of its enum), ``tick_beyond_run`` (a SYNC for a tick the run does
  not have).

Errors that are not the bus's content (the socket gone, the interface down) are the node's own fault and
are raised as before. (A second sender on the streams that carry no MAC: :mod:`bridge.senders`.)
"""

from __future__ import annotations

import math
from collections import Counter
from math import isfinite as _isfinite
from pathlib import Path

import can

TRANSPORT_REASONS = ("undecodable", "bad_field")
FRAME_REASONS = ("length", "authenticator_length", "extended_id", "remote_frame", "error_frame", "fd_on_classical",
                 "classical_on_fd", "bad_enum", "tick_beyond_run")
REASONS = TRANSPORT_REASONS + FRAME_REASONS
UNPACK_FAILED = "could not unpack received message"  # python-can's udp_multicast, bus.py _recv_internal
_MESSAGE_PY = Path(can.message.__file__).name


class BadField(ValueError):
    """A datagram's field that no node can take, refused before python-can builds a Message of it."""


_unpackb = None  # msgpack.unpackb, once unpack_guarded has needed it


def unpack_guarded(data, replace=None, check: bool = False) -> can.Message:
    """python-can's udp_multicast ``unpack_message`` (can.interfaces.udp_multicast.utils: msgpack, then
    ``Message(**fields)``), with the payload checked before the Message is made: python-can makes
    ``bytearray(data)`` of whatever the ``data`` field holds, and an int of 2**32 packs into 15 bytes — a
    datagram that had each node fill 4 GiB with zeros before the check that refused it."""
    global _unpackb
    unpackb = _unpackb
    if unpackb is None:  # (imported once, at the first datagram: a node on another bus never needs msgpack)
        import msgpack

        unpackb = _unpackb = msgpack.unpackb
    fields = unpackb(data, raw=False)  # (msgpack bounds what it allocates by the datagram's length)
    if not isinstance(fields, dict):
        raise ValueError("not a mapping")  # (undecodable)
    payload = fields.get("data")
    if payload is not None and not (isinstance(payload, (bytes, bytearray, list, tuple)) and len(payload) <= 64):
        raise BadField(f"data is a {type(payload).__name__}, not a payload of at most 64 bytes")
    if replace is not None:
        fields.update(replace)
    return can.Message(check=check, **fields)


def guard_udp_multicast() -> None:
    """Has python-can's udp_multicast bus unpack what it receives with :func:`unpack_guarded` (once, for every
    bus of this process)."""
    from can.interfaces.udp_multicast import bus as udp

    udp.unpack_message = unpack_guarded


def new_counts() -> Counter:
    """Every reason, at 0: what a node refused, by reason (its figures list them all)."""
    return Counter(dict.fromkeys(REASONS, 0))


def _unpack_reason(exc: can.CanOperationError) -> str | None:
    """Why python-can could not make a message of a datagram it read (None: the error is not about a datagram's
    content, and is raised). A field python-can's Message refuses (its constructor or its check, or an unknown
    field) is ``bad_field``; anything else (not msgpack, msgpack that is no mapping) ``undecodable``."""
    if UNPACK_FAILED not in str(exc):
        return None
    cause = exc.__cause__
    if isinstance(cause, BadField):
        return "bad_field"
    if isinstance(cause, TypeError) and "unexpected keyword argument" in str(cause):
        return "bad_field"
    tb = cause.__traceback__ if cause is not None else None
    while tb is not None and tb.tb_next is not None:
        tb = tb.tb_next
    if tb is not None and Path(tb.tb_frame.f_code.co_filename).name == _MESSAGE_PY:
        return "bad_field"
    return "undecodable"


def well_formed(msg: can.Message) -> bool:
    """The fields a node relies on have the types python-can means them to have: the ID, the data and the
    timestamp (its udp_multicast check lets a float ID through; an in-process sender on the virtual bus can put
    anything in a Message). A flag that is no bool is judged by its truth, at the frame (an extended, remote,
    error or FD frame where a node wants none: counted as such)."""
    data = msg.data
    return (type(msg.arbitration_id) is int and type(data) is bytearray and len(data) <= 64
            and type(msg.timestamp) is float and math.isfinite(msg.timestamp))


SLICE_FRAMES = 2000  # what a receive reads past its time before it gives its node back its time (a flood)


def receive(bus, timeout: float, counts: Counter, clock) -> can.Message | None:
    """``bus.recv(timeout)``, but what the bus brings never raises: a datagram python-can cannot unpack, or a
    message with a field no node can take, is counted in `counts` by reason and skipped, and the next one read
    (once the time is up, only what is queued already: a skipped datagram never hides the frames behind it from
    a poll — up to SLICE_FRAMES of them: a flood of them cannot hold the caller). None when the time is up and
    nothing good is queued. `clock` is the caller's (time.perf_counter)."""
    deadline = clock() + timeout if timeout > 0 else 0.0
    late = 0  # skipped once the time was up
    while True:
        try:
            msg = bus.recv(timeout=timeout)
        except can.CanOperationError as exc:
            reason = _unpack_reason(exc)
            if reason is None:
                raise
            counts[reason] += 1
        else:
            if msg is None:
                return None
            data = msg.data  # (well_formed, inline: every frame read comes this way)
            if type(msg.arbitration_id) is int and type(data) is bytearray and len(data) <= 64 and \
                    type(msg.timestamp) is float and _isfinite(msg.timestamp):
                return msg
            counts["bad_field"] += 1
        if timeout > 0:
            timeout = max(deadline - clock(), 0.0)
        if timeout <= 0:
            late += 1
            if late > SLICE_FRAMES:
                return None
