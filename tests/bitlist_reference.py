"""``bridge.recorder.frame_bits`` as it was before it went table-driven (commit 25e11c1): the frame as a list
of bits, CRC-15 a bit at a time, the stuffing by scanning for runs of five. Kept only as the reference the
table-driven count is checked against (tests/test_properties.py) and timed against (bench/post.py)."""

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
