"""Bits on the wire: how many bits each frame occupies on the bus (for the bus load). The bus log itself is
written from the nodes' own records (bridge.framelog).

Bits per frame are counted exactly for classical CAN: the frame's bits from SOF to the end of the
CRC are built and bit-stuffed (a complement after five equal bits), then the fixed tail (CRC and ACK
delimiters, ACK slot, 7-bit EOF, 3-bit intermission). A standard-ID frame with 8 data bytes is 111
bits unstuffed, up to 135 with stuffing (as Linux's ``include/linux/can/length.h`` counts). CAN FD is
estimated with ISO 11898-1's layout at the nominal bitrate throughout (an upper bound: with bit-rate
switching the data phase is faster).

The frame is one integer, its bits most significant first, and both the CRC and the stuffing are
table-driven, a byte at a time (a 60 s run has some 40 000 frames): CRC-15 starts from 0, so zero bits
ahead of SOF leave it unchanged and the frame is left-padded to whole bytes; the stuffing is a state
machine over bytes, its state the last bit and how many equal bits end the stream so far, left-padded
with alternating bits that end in a 1 (no stuff bit among them, and SOF's 0 starts a fresh run after
them, as it does at the start).
"""

from __future__ import annotations

import math

import can

TAIL_BITS = 1 + 1 + 1 + 7 + 3  # CRC delimiter, ACK slot, ACK delimiter, EOF, intermission
CRC15_POLY = 0x4599  # x^15 + x^14 + x^10 + x^8 + x^7 + x^4 + x^3 + 1, the x^15 term implied
STUFF_RUN = 5  # equal bits after which a complement is inserted


def _crc15_table() -> tuple[int, ...]:
    """The CRC-15 register after 8 more bits, for each value of its top 8 bits XOR the next byte."""
    table = []
    for top in range(256):
        crc = top << 7
        for _ in range(8):
            crc = ((crc << 1) ^ CRC15_POLY if crc & 0x4000 else crc << 1) & 0x7FFF
        table.append(crc)
    return tuple(table)


# the stuffing's state, last bit and run length (1 … STUFF_RUN − 1), as last * STUFF_RUN + run; state
# START (last 0, run 0) is the start of the stream: no bit before, the first bit starts a run of 1
START = 0


def _stuff_table() -> tuple[tuple[int, int], ...]:
    """(next state << 8, stuff bits added) for each (state << 8 | byte), the byte's bits most significant first."""
    table = []
    for state in range(2 * STUFF_RUN):
        for byte in range(256):
            (last, run), stuffed = divmod(state, STUFF_RUN), 0
            for i in range(7, -1, -1):
                bit = (byte >> i) & 1
                run = run + 1 if bit == last and run else 1
                last = bit
                if run == STUFF_RUN:  # the stuff bit, the complement, starts a new run
                    stuffed += 1
                    last, run = 1 - bit, 1
            table.append(((last * STUFF_RUN + run) << 8, stuffed))
    return tuple(table)


_CRC15 = _crc15_table()
_STUFF = _stuff_table()


def wire_bits(arbitration_id: int, data: bytes, *, extended: bool = False, remote: bool = False, fd: bool = False,
              dlc: int | None = None) -> int:
    """Bits a frame occupies on the bus (classical: exact with stuffing; FD: estimate, see module); `dlc`
    defaults to the data's length."""
    n = len(data)
    if fd:
        crc = 17 if n <= 16 else 21
        head = 1 + (29 + 3 if extended else 11) + 1 + 1 + 1 + 1 + 1 + 1 + 4
        return math.ceil((head + 8 * n) * 1.2) + 4 + crc + math.ceil(crc / 4) + TAIL_BITS
    control = (int(remote) << 6) | ((n if dlc is None else dlc) & 0xF)  # RTR, IDE or r1, r0, DLC
    if extended:  # SOF, base ID, SRR, IDE, ID extension, then RTR, r1, r0, DLC
        frame = ((arbitration_id >> 18) & 0x7FF) << 27 | 0b11 << 25 | (arbitration_id & 0x3FFFF) << 7 | control
        width = 39
    else:  # SOF, ID, then RTR, IDE, r0, DLC
        frame = (arbitration_id & 0x7FF) << 7 | control
        width = 19
    if not remote and n:
        frame = frame << 8 * n | int.from_bytes(data, "big")
        width += 8 * n
    crc = 0
    for byte in frame.to_bytes((width + 7) // 8, "big"):
        crc = ((crc << 8) & 0x7FFF) ^ _CRC15[(crc >> 7) ^ byte]
    frame = frame << 15 | crc
    width += 15
    pad = -width % 8
    frame |= (0x55 & ((1 << pad) - 1)) << width  # …0101 ahead of SOF: no run of two, ends in 1
    state, stuffed = START, 0
    for byte in frame.to_bytes((width + pad) // 8, "big"):
        state, k = _STUFF[state | byte]
        stuffed += k
    return width + stuffed + TAIL_BITS


def frame_bits(msg: can.Message) -> int:
    """Bits this frame occupies on the bus (classical: exact with stuffing; FD: estimate, see module)."""
    return wire_bits(msg.arbitration_id, bytes(msg.data), extended=msg.is_extended_id, remote=msg.is_remote_frame,
                     fd=msg.is_fd, dlc=msg.dlc)
