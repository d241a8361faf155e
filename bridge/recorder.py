"""Bits on the wire: how many bits each frame occupies on the bus (for the bus load). The bus log itself is
written from the nodes' own records (bridge.framelog).

Bits per frame are counted exactly for classical CAN: the frame's bits from SOF to the end of the
CRC are built and bit-stuffed (a complement after five equal bits), then the fixed tail (CRC and ACK
delimiters, ACK slot, 7-bit EOF, 3-bit intermission). A standard-ID frame with 8 data bytes is 111
bits unstuffed, up to 135 with stuffing (as Linux's ``include/linux/can/length.h`` counts). CAN FD is
estimated with ISO 11898-1's layout at the nominal bitrate throughout (an upper bound: with bit-rate
switching the data phase is faster).
"""

from __future__ import annotations

import math

import can

TAIL_BITS = 1 + 1 + 1 + 7 + 3  # CRC delimiter, ACK slot, ACK delimiter, EOF, intermission


def _crc15(bits: list[int]) -> int:
    crc = 0
    for b in bits:
        nxt = b ^ ((crc >> 14) & 1)
        crc = (crc << 1) & 0x7FFF
        if nxt:
            crc ^= 0x4599
    return crc


def _stuffed_length(bits: list[int]) -> int:
    run, last, stuffed = 0, None, 0
    for b in bits:
        if b == last:
            run += 1
        else:
            run, last = 1, b
        if run == 5:
            stuffed += 1
            last, run = 1 - b, 1  # the stuff bit starts a new run
    return len(bits) + stuffed


def _bits(value: int, width: int) -> list[int]:
    return [(value >> (width - 1 - i)) & 1 for i in range(width)]


def frame_bits(msg: can.Message) -> int:
    """Bits this frame occupies on the bus (classical: exact with stuffing; FD: estimate, see module)."""
    n = len(msg.data)
    if msg.is_fd:
        crc = 17 if n <= 16 else 21
        head = 1 + (29 + 3 if msg.is_extended_id else 11) + 1 + 1 + 1 + 1 + 1 + 1 + 4
        return math.ceil((head + 8 * n) * 1.2) + 4 + crc + math.ceil(crc / 4) + TAIL_BITS
    if msg.is_extended_id:
        ident = [*_bits(msg.arbitration_id >> 18, 11), 1, 1, *_bits(msg.arbitration_id & 0x3FFFF, 18)]
        control = [int(msg.is_remote_frame), 0, 0]
    else:
        ident = _bits(msg.arbitration_id, 11)
        control = [int(msg.is_remote_frame), 0, 0]
    body = [0, *ident, *control, *_bits(msg.dlc, 4)]
    if not msg.is_remote_frame:
        for byte in bytes(msg.data):
            body += _bits(byte, 8)
    body += _bits(_crc15(body), 15)
    return _stuffed_length(body) + TAIL_BITS
