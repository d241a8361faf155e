"""The CAN database of a plant's interface, generated from its size (nq, nv) and actuator ranges.

Frames (classical CAN, 8 data bytes; with ``fd`` CAN FD frames of up to 64 bytes packing more):

=============  =========  ======  =====================================================================
message        ID         sender  signals (after the E2E header: CRC in byte 0, counter in byte 1 low)
=============  =========  ======  =====================================================================
SYNC           0x080      PLANT   Tick (32 bit): tick n, whose sensor frames follow
SENSOR_k       0x100+k    PLANT   q_i (28 bit, 1 µrad or µm), qd_i (20 bit, 0.1 mrad/s or mm/s)
COMMAND_k      0x200+k    CTRL    tau_i (24 bit, scaled so that ±tau_range fills the range)
PLANT_STATUS   0x700      PLANT   State (4 bit), Fault (4 bit), Tick (32 bit), Version (8 bit)
CTRL_STATUS    0x701      CTRL    State, Fault, Tick, Version
=============  =========  ======  =====================================================================

Signal names follow the contract: ``q1…qN``, ``qd1…qdN``, ``tau1…tauN``. The scaling is the channel's
quantisation: positions at 1e-6 (a 22-bit-per-turn encoder; ±134 rad or m of range), velocities at
1e-4 (what differentiating such an encoder over 10 ms resolves; ±52 rad/s or m/s), torques at
tau_range / (2²³ − 1) (tau_range defaults to twice the actuator limit, or ``bus.tau_range``).
Every frame starts with an AUTOSAR E2E profile 2 header: CRC-8 over the payload and the frame's data
ID (:func:`data_id`, unique per message) in byte 0, a 4-bit counter in the low nibble of byte 1. The
counter is the tick the data belongs to, mod 16: the sensor frames of tick n and SYNC(n) carry n mod 16,
and a command computed from them carries it back, so a receiver can match sets across reordering.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass

import cantools

from bridge.errors import BadInput
from bridge.secoc import (
    AUTH_SIGNALS,
    ID_AUTH_CTRL,
    ID_AUTH_CTRL_STATUS,
    ID_AUTH_PLANT,
    ID_AUTH_PLANT_STATUS,
    TAG_OF,
    TAG_SIGNALS,
    TRAILER_BYTES,
)

ID_SYNC = 0x080
ID_SENSOR = 0x100
ID_COMMAND = 0x200
ID_PLANT_STATUS = 0x700
ID_CTRL_STATUS = 0x701

Q_BITS, Q_SCALE = 28, 1e-6
QD_BITS, QD_SCALE = 20, 1e-4
TAU_BITS = 24
E2E_HEADER = (("E2E_CRC", 0, 8), ("E2E_Counter", 8, 4))  # the default protection's (bridge.e2e)
# The interface's version, in every heartbeat (``Version``): nodes of different versions refuse each other at
# start-up (bridge.node). Raised whenever what travels on the bus changes meaning (docs/interface.md).
INTERFACE_VERSION = 1



class NodeState(enum.IntEnum):
    """A node's lifecycle, as its heartbeat (PLANT_STATUS / CTRL_STATUS ``State``) carries it."""

    INIT = 0
    READY = 1
    RUNNING = 2
    DONE = 3
    FAULT = 4
    STOPPED = 5

    @property
    def over(self) -> bool:
        """The node has finished, one way or another."""
        return self in (NodeState.DONE, NodeState.FAULT, NodeState.STOPPED)


class NodeFault(enum.IntEnum):
    """Why a node is unhappy (heartbeat ``Fault``). NO_COMMAND is the controller's word, with the tick in
    the heartbeat's ``Tick``, that it sends no command for that tick (a non-finite one it dropped, or one
    the modelled bus lost): in lockstep the plant then applies its hold policy instead of waiting."""

    NONE = 0
    WATCHDOG = 1
    SENSORS_STALE = 2
    SENSOR_RANGE = 3
    PLANT_ERROR = 4
    INTERNAL = 5
    NO_COMMAND = 6
    SENSOR_STUCK = 7  # the controller: a reading frozen while the arm must be moving (it sends no command)
    VERSION_MISMATCH = 8  # ended at start-up: the peer's heartbeats carry another interface version
    KEY_MISMATCH = 9  # ended at start-up: the peer's frames came but none verified under this node's key
    STARTUP_TIMEOUT = 10  # ended at start-up: no peer in time (or another node of this role on the bus)

FD_LENGTHS = (8, 12, 16, 20, 24, 32, 48, 64)
MAX_FRAMES = 0x1F  # SENSOR_k and COMMAND_k frames a tick at most: k = 1 … 31 (their IDs and E2E data IDs)


class LayoutTooLarge(BadInput, ValueError):
    """A plant whose states or commands need more frames a tick than the DBC has IDs for."""


@dataclass(frozen=True)
class Layout:
    """Which coordinates each sensor frame and which torques each command frame carries."""

    nq: int
    nv: int
    fd: bool
    tau_range: tuple[float, ...]
    header_bits: int = 16  # reserved for the frame protection at the start of each payload
    sensor_trailer_bits: int = 0  # CAN FD with authentication: reserved at the end of each sensor frame
    command_trailer_bits: int = 0  # ... and of each command frame (bridge.secoc)

    @property
    def frame_bytes(self) -> int:
        return 64 if self.fd else 8

    def _chunks(self, count: int, bits: int, trailer: int = 0) -> list[range]:
        per = max(1, (self.frame_bytes * 8 - self.header_bits - trailer) // bits)
        return [range(i, min(i + per, count)) for i in range(0, count, per)]

    @property
    def sensor_frames(self) -> list[range]:
        """Coordinate indices (0-based) per sensor frame: q_i and qd_i travel together."""
        return self._chunks(max(self.nq, self.nv), Q_BITS + QD_BITS, self.sensor_trailer_bits)

    @property
    def command_frames(self) -> list[range]:
        return self._chunks(self.nv, TAU_BITS, self.command_trailer_bits)

    def tau_scale(self, i: int) -> float:
        return self.tau_range[i] / (2 ** (TAU_BITS - 1) - 1)

    def __post_init__(self) -> None:
        for what, frames, base in (("sensor", self.sensor_frames, ID_SENSOR), ("command", self.command_frames,
                                                                                 ID_COMMAND)):
            ids = f"{base + 1:#x}…{base + MAX_FRAMES:#x}"
            if len(frames) > MAX_FRAMES:
                raise LayoutTooLarge(
                    f"a plant with nq = {self.nq}, nv = {self.nv} needs {len(frames)} {what} frames a tick on "
                    f"{'CAN FD' if self.fd else 'classical CAN'}; the frame IDs have room for {MAX_FRAMES} "
                    f"({ids}, each its own E2E data ID)" + ("" if self.fd else
                                                            "; bus.fd = true carries more in each frame"))


def data_id(frame_id: int) -> int:
    """The E2E data ID of a message: SYNC 0x10, SENSOR_k 0x20 + k, COMMAND_k 0x40 + k, status 0x70/0x71."""
    if frame_id == ID_SYNC:
        return 0x10
    if ID_SENSOR < frame_id < ID_SENSOR + 0x20:
        return 0x20 + frame_id - ID_SENSOR
    if ID_COMMAND < frame_id < ID_COMMAND + 0x20:
        return 0x40 + frame_id - ID_COMMAND
    if frame_id in (ID_PLANT_STATUS, ID_CTRL_STATUS):
        return 0x70 + frame_id - ID_PLANT_STATUS
    raise ValueError(f"frame ID {frame_id:#x} is not an mtjsim message")


def _dlc(bits: int, fd: bool) -> int:
    need = math.ceil(bits / 8)
    if not fd:
        return 8
    return next(n for n in FD_LENGTHS if n >= need)


def _signal(name: str, start: int, bits: int, scale: float, unit: str, receiver: str, signed: bool = True) -> str:
    if signed:
        lo, hi = -(2 ** (bits - 1)), 2 ** (bits - 1) - 1
    else:
        lo, hi = 0, 2**bits - 1
    return (f' SG_ {name} : {start}|{bits}@1{"-" if signed else "+"} ({scale!r},0) '
            f'[{lo * scale!r}|{hi * scale!r}] "{unit}" {receiver}')


def _header(receiver: str, signals: tuple[tuple[str, int, int], ...]) -> list[str]:
    return [_signal(name, start, bits, 1, "", receiver, signed=False) for name, start, bits in signals]


def dbc_text(layout: Layout, units_q: list[str], units_qd: list[str], units_tau: list[str],
             name: str = "mtjsim", header: tuple[tuple[str, int, int], ...] = E2E_HEADER, auth=None) -> str:
    """The DBC for `layout` (units per coordinate, "" for none). `auth` (a :class:`bridge.secoc.Streams`)
    adds the authenticator frames (classical CAN) or each protected frame's trailer (CAN FD)."""
    fd = layout.fd
    lines = ['VERSION "mtjsim"', "", "NS_ :", "", "BS_:", "", "BU_: PLANT CONTROLLER", ""]
    messages: list[tuple[int, str]] = []

    def message(frame_id: int, mname: str, sender: str, receiver: str, body: list[str], bits: int) -> None:
        trailer = auth is not None and fd and frame_id in auth.protected
        dlc = _dlc(bits + 8 * TRAILER_BYTES if trailer else bits, fd)
        lines.append(f"BO_ {frame_id} {mname}: {dlc} {sender}")
        lines.extend(_header(receiver, header) + body)
        if trailer:
            start = 8 * (dlc - TRAILER_BYTES)
            lines.extend(_header(receiver, (("SecOC_FV", start, 16), ("SecOC_MAC", start + 16, 40))))
        lines.append("")
        messages.append((frame_id, mname))

    message(ID_SYNC, "SYNC", "PLANT", "CONTROLLER",
            [_signal("Tick", 16, 32, 1, "", "CONTROLLER", signed=False)], 48)
    for k, coords in enumerate(layout.sensor_frames, 1):
        body, bit = [], layout.header_bits
        for i in coords:
            if i < layout.nq:
                body.append(_signal(f"q{i + 1}", bit, Q_BITS, Q_SCALE, units_q[i], "CONTROLLER"))
            bit += Q_BITS
            if i < layout.nv:
                body.append(_signal(f"qd{i + 1}", bit, QD_BITS, QD_SCALE, units_qd[i], "CONTROLLER"))
            bit += QD_BITS
        message(ID_SENSOR + k, f"SENSOR_{k}", "PLANT", "CONTROLLER", body, bit)
    for k, joints in enumerate(layout.command_frames, 1):
        body, bit = [], layout.header_bits
        for i in joints:
            body.append(_signal(f"tau{i + 1}", bit, TAU_BITS, layout.tau_scale(i), units_tau[i], "PLANT"))
            bit += TAU_BITS
        message(ID_COMMAND + k, f"COMMAND_{k}", "CONTROLLER", "PLANT", body, bit)
    for frame_id, mname, sender, receiver in ((ID_PLANT_STATUS, "PLANT_STATUS", "PLANT", "CONTROLLER"),
                                              (ID_CTRL_STATUS, "CTRL_STATUS", "CONTROLLER", "PLANT")):
        message(frame_id, mname, sender, receiver,
                [_signal("State", 16, 4, 1, "", receiver, signed=False),
                 _signal("Fault", 20, 4, 1, "", receiver, signed=False),
                 _signal("Tick", 24, 32, 1, "", receiver, signed=False),
                 _signal("Version", 56, 8, 1, "", receiver, signed=False)], 64)

    if auth is not None and not fd:
        for frame_id, mname, sender, receiver in (
                (ID_AUTH_PLANT, "AUTH_PLANT", "PLANT", "CONTROLLER"),
                (ID_AUTH_CTRL, "AUTH_CTRL", "CONTROLLER", "PLANT"),
                (ID_AUTH_PLANT_STATUS, "AUTH_PLANT_STATUS", "PLANT", "CONTROLLER"),
                (ID_AUTH_CTRL_STATUS, "AUTH_CTRL_STATUS", "CONTROLLER", "PLANT")):
            if frame_id in auth.sets:
                lines.append(f"BO_ {frame_id} {mname}: 8 {sender}")
                lines.extend(_header(receiver, AUTH_SIGNALS))
                lines.append("")
                messages.append((frame_id, mname))
                # the set's tag frames (sent before it): each frame's keyed tag, Tag_Tags split evenly between
                # its frames, and Tag_Check, the tag frame's own check under the FV
                tag_id, tag_name = TAG_OF[frame_id], mname.replace("AUTH_", "AUTH_TAG_", 1)
                lines.append(f"BO_ {tag_id} {tag_name}: 8 {sender}")
                lines.extend(_header(receiver, TAG_SIGNALS))
                lines.append("")
                messages.append((tag_id, tag_name))
    lines.append(f'CM_ "{name}: plant <-> controller frames (nq={layout.nq}, nv={layout.nv}, '
                 f'{"CAN FD" if fd else "classical CAN"}); E2E: AUTOSAR profile 2 (CRC byte 0, counter byte 1 '
                 f'low nibble = tick mod 16, a heartbeat\'s own count mod 16), data IDs SYNC 0x10, SENSOR_k 0x20+k, '
                 f'COMMAND_k 0x40+k, '
                 f'PLANT_STATUS 0x70, CTRL_STATUS 0x71";')
    lines.append('BA_DEF_ BO_ "VFrameFormat" ENUM "StandardCAN","ExtendedCAN","reserved","reserved","reserved",'
                 '"reserved","reserved","reserved","reserved","reserved","reserved","reserved","reserved",'
                 '"reserved","StandardCAN_FD","ExtendedCAN_FD";')
    lines.append('BA_DEF_ "BusType" STRING ;')
    lines.append('BA_DEF_DEF_ "VFrameFormat" "StandardCAN";')
    lines.append('BA_DEF_DEF_ "BusType" "CAN";')
    lines.append(f'BA_ "BusType" "{"CAN FD" if fd else "CAN"}";')
    for frame_id, _ in messages:
        lines.append(f'BA_ "VFrameFormat" BO_ {frame_id} {14 if fd else 0};')
    states = " ".join(f'{int(v)} "{v.name}"' for v in NodeState)
    faults = " ".join(f'{int(v)} "{v.name}"' for v in NodeFault)
    for frame_id in (ID_PLANT_STATUS, ID_CTRL_STATUS):
        lines.append(f"VAL_ {frame_id} State {states} ;")
        lines.append(f"VAL_ {frame_id} Fault {faults} ;")
    return "\n".join(lines) + "\n"


def load(text: str) -> cantools.database.can.Database:
    db = cantools.database.load_string(text, "dbc", strict=True)
    if not isinstance(db, cantools.database.can.Database):  # (load_string also reads diagnostics databases)
        raise TypeError(f"not a CAN database: {type(db).__name__}")
    return db
