"""Encoding and decoding the plant's and controller's frames through the DBC (cantools, strict).

The codec is built once from the database. Encoding is strict: a value outside a signal's range is
an error (``cantools`` raises, nothing wraps around); keeping values in range — clamping sensor
readings, limiting commands — is the sender's job, with :meth:`Codec.clamp_sensors` and
:meth:`Codec.clamp_commands`. Quantisation is the scaling of the signals: :meth:`quantise_sensors`
and :meth:`quantise_commands` are an encode and a decode through the same messages, so the
in-process loop sees exactly what crosses the bus.
"""

from __future__ import annotations

import copy
import time
from operator import itemgetter
from typing import Any, NamedTuple

import can
import numpy as np

from bridge import dbc, secoc
from bridge.costs import Costs
from bridge.packing import CompiledMessage
from bridge.protection import FrameProtection, make_protection


class Decoded(NamedTuple):
    """A received frame: what it is (`kind`, `index` for SENSOR_k / COMMAND_k), its counter and signals. (A named
    tuple: immutable, and made for every frame received at a fraction of a frozen dataclass's cost.)"""

    kind: str  # sync | sensor | command | plant_status | ctrl_status
    index: int  # type: ignore[assignment]  # (the field shadows tuple.index, which no caller uses)
    counter: int
    values: dict
    timestamp: float = 0.0  # when the frame was received (epoch seconds: the bus's, often the kernel's)
    repeat: bool = False  # a byte-identical copy of the last frame accepted on this ID (a retransmission)

    @property
    def tick(self) -> int:
        """SYNC's and the heartbeats' Tick signal."""
        return int(self.values["Tick"])

    @property
    def state(self) -> dbc.NodeState:
        return dbc.NodeState(int(self.values["State"]))

    @property
    def fault(self) -> dbc.NodeFault:
        return dbc.NodeFault(int(self.values["Fault"]))

    @property
    def version(self) -> int:
        """A heartbeat's interface version (:data:`bridge.dbc.INTERFACE_VERSION`)."""
        return int(self.values["Version"])


_new_decoded = tuple.__new__  # Decoded without its keyword handling: _new_decoded(Decoded, (all six fields))
_clock = time.perf_counter
_Message = can.Message
_new_message = can.Message.__new__


def _message(frame_id: int, data: bytes | bytearray, fd: bool) -> can.Message:
    """``can.Message(arbitration_id=frame_id, data=data, is_extended_id=False, is_fd=fd, bitrate_switch=fd)``, its
    fields set as the constructor sets them (data a bytearray, the DLC its length; tests/test_bridge.py checks every
    field against the constructor's), without its keyword handling: one is made for every frame sent."""
    m = _new_message(_Message)
    m.timestamp = 0.0
    m.arbitration_id = frame_id
    m.is_extended_id = m.is_remote_frame = m.is_error_frame = m.error_state_indicator = False
    m.channel = None
    m.is_fd = m.bitrate_switch = fd
    m.is_rx = True
    m.data = data if type(data) is bytearray else bytearray(data)
    m.dlc = len(m.data)
    return m


def _sender(compiled: CompiledMessage, index: dict[str, int], filled: dict, zero: int) -> tuple:
    """How a sensor or command frame is packed: (its packing with the header and trailer signals, `filled`, packed
    once; a function of a flat list of values, q + qd + [0] or tau + [0], giving the other signals' values in the
    order the packing takes them: each from its index in `index`, a filled one, if any is left, the 0 at `zero`)."""
    packer = compiled.packer(filled)
    for name in packer.names:
        if name not in index and filled.get(name) != 0:
            raise ValueError(f"{compiled.name}.{name}: neither a value the frame carries nor one filled on sending")
    picks = [index.get(name, zero) for name in packer.names]
    if len(picks) == 1:
        return packer, lambda flat, i=picks[0]: (flat[i],)
    if not picks:
        return packer, lambda flat: ()
    return packer, itemgetter(*picks)


class Codec:
    def __init__(self, layout: dbc.Layout, text: str, protection: FrameProtection | None = None, auth=None):
        self.layout = layout
        self.protection = protection or make_protection()
        secoc.check_protection(auth, self.protection)  # the authenticator can carry its counter
        self.costs = Costs()  # a node shares its link's (bridge.costs)
        self.auth = auth  # bridge.secoc.Streams: what is authenticated (None: nothing)
        self.text = text
        self.db = dbc.load(text)
        get = self.db.get_message_by_frame_id
        self.sync_msg = get(dbc.ID_SYNC)
        self.sensor_msgs = [get(dbc.ID_SENSOR + k) for k in range(1, len(layout.sensor_frames) + 1)]
        self.command_msgs = [get(dbc.ID_COMMAND + k) for k in range(1, len(layout.command_frames) + 1)]
        self.status_msgs = {"plant": get(dbc.ID_PLANT_STATUS), "ctrl": get(dbc.ID_CTRL_STATUS)}
        self._kinds = {dbc.ID_SYNC: ("sync", 0), dbc.ID_PLANT_STATUS: ("plant_status", 0),
                       dbc.ID_CTRL_STATUS: ("ctrl_status", 0)}
        self._kinds.update({m.frame_id: ("sensor", k) for k, m in enumerate(self.sensor_msgs)})
        self._kinds.update({m.frame_id: ("command", k) for k, m in enumerate(self.command_msgs)})
        plant_ids = frozenset([dbc.ID_SYNC, dbc.ID_PLANT_STATUS] + [m.frame_id for m in self.sensor_msgs])
        ctrl_ids = frozenset([dbc.ID_CTRL_STATUS] + [m.frame_id for m in self.command_msgs])
        # what each side sends, its authenticator frames included (a receiver takes the other side's)
        self.plant_ids = plant_ids | (auth.auth_ids(plant_ids) if auth is not None else frozenset())
        self.ctrl_ids = ctrl_ids | (auth.auth_ids(ctrl_ids) if auth is not None else frozenset())
        self._lengths = {m.frame_id: m.length for m in self.db.messages}
        filled = {name for name, _, _ in self.protection.header_signals} | {"SecOC_FV", "SecOC_MAC"}
        self._filled = {m.frame_id: {s.name: 0 for s in m.signals if s.name in filled} for m in self.db.messages}
        self.q_max = (2 ** (dbc.Q_BITS - 1) - 1) * dbc.Q_SCALE
        self.qd_max = (2 ** (dbc.QD_BITS - 1) - 1) * dbc.QD_SCALE
        self.q_limit = np.full(layout.nq, self.q_max)
        self.qd_limit = np.full(layout.nv, self.qd_max)
        # signal names per frame, resolved once: (name, index into q / qd / tau)
        self._sensor_signals = [
            [(f"q{i + 1}", "q", i) for i in coords if i < layout.nq]
            + [(f"qd{i + 1}", "qd", i) for i in coords if i < layout.nv] for coords in layout.sensor_frames]
        self._command_signals = [[(f"tau{i + 1}", i) for i in joints] for joints in layout.command_frames]
        self.tau_limit = np.array([(2 ** (dbc.TAU_BITS - 1) - 1) * layout.tau_scale(i) for i in range(layout.nv)])
        self._tau_limits = self.tau_limit.tolist()
        self._fd = layout.fd
        # compiled once: the messages' packing (cantools' semantics) and each coordinate's quantiser
        self._compiled = {m.frame_id: CompiledMessage(m) for m in self.db.messages}
        sensor_c = [self._compiled[m.frame_id] for m in self.sensor_msgs]
        command_c = [self._compiled[m.frame_id] for m in self.command_msgs]
        self._q_quant: list[Any] = [None] * layout.nq  # each coordinate's quantiser, filled in below
        self._qd_quant: list[Any] = [None] * layout.nv
        for c, signals in zip(sensor_c, self._sensor_signals, strict=True):
            for name, group, i in signals:
                (self._q_quant if group == "q" else self._qd_quant)[i] = c.quantiser(name)
        self._tau_quant: list[Any] = [None] * layout.nv
        for c, tau_signals in zip(command_c, self._command_signals, strict=True):
            for name, i in tau_signals:
                self._tau_quant[i] = c.quantiser(name)
        # per frame, what making one takes, resolved once: its ID, header and trailer signals (filled with 0) and
        # packing; for the sensor and command frames (ID, packing, getter) instead: see _sender (no dict a frame)
        self._tx = {fid: (fid, self._filled[fid], c) for fid, c in self._compiled.items()}
        self._sensor_tx = [(m.frame_id,
                            *_sender(c, {name: (layout.nq if group == "qd" else 0) + i for name, group, i in signals},
                                     self._filled[m.frame_id], layout.nq + layout.nv))
                           for m, c, signals in zip(self.sensor_msgs, sensor_c, self._sensor_signals, strict=True)]
        self._command_tx = [(m.frame_id, *_sender(c, dict(signals), self._filled[m.frame_id], layout.nv))
                            for m, c, signals in zip(self.command_msgs, command_c, self._command_signals, strict=True)]
        # and per frame ID received: (kind, index, its decoder)
        self._rx = {fid: (kind, index, self._compiled[fid].decode) for fid, (kind, index) in self._kinds.items()}

    def for_node(self) -> Codec:
        """This codec for one node: the same compiled frames, its own cost counters (a node shares its link's)."""
        node = copy.copy(self)
        node.costs = Costs()
        return node

    # -- sending ----------------------------------------------------------------------------------

    def _frame(self, message, values: dict, counter: int, e2e: bool = True) -> can.Message:
        frame_id, filled, compiled = self._tx[message.frame_id]
        values.update(filled)  # the protection's header, the authenticator's trailer
        seconds = self.costs.seconds
        t = _clock()
        payload = compiled.encode(values)
        now = _clock()
        seconds["codec"] += now - t
        return self._protected(frame_id, payload, counter, e2e, now)

    def _protected(self, frame_id: int, payload: bytes, counter: int, e2e: bool, t: float) -> can.Message:
        data = self.protection.protect(frame_id, payload, counter) if e2e else payload
        self.costs.seconds["protection"] += _clock() - t
        return _message(frame_id, data, self._fd)

    def _frames(self, tx: list, flat: list, tick: int, e2e: bool) -> list[can.Message]:
        """The frames of `tx` (sensor or command frames: see __init__) with their signals' values from `flat`:
        packed, then protected, each step timed for the whole set."""
        seconds, fd = self.costs.seconds, self._fd
        t = _clock()
        payloads = [(frame_id, packer.pack(values(flat))) for frame_id, packer, values in tx]
        now = _clock()
        seconds["codec"] += now - t
        if e2e:
            protect = self.protection.protect
            payloads = [(frame_id, protect(frame_id, payload, tick)) for frame_id, payload in payloads]
            seconds["protection"] += _clock() - now
        return [_message(frame_id, data, fd) for frame_id, data in payloads]

    def sync(self, tick: int) -> can.Message:
        return self._frame(self.sync_msg, {"Tick": tick}, tick)

    def sensors(self, tick: int, q: np.ndarray, qd: np.ndarray, e2e: bool = True) -> list[can.Message]:
        """Sensor frames of tick n; q and qd must be within range (see :meth:`clamp_sensors`)."""
        return self._frames(self._sensor_tx, [*q.tolist(), *qd.tolist(), 0], tick, e2e)

    def commands(self, tick: int, tau: np.ndarray, e2e: bool = True) -> list[can.Message]:
        """Command frames answering sensor set n (the counter of tick n); tau within :attr:`tau_limit`."""
        return self._frames(self._command_tx, [*tau.tolist(), 0], tick, e2e)

    def status(self, node: str, state: dbc.NodeState, fault: dbc.NodeFault, tick: int, counter: int,
               version: int = dbc.INTERFACE_VERSION) -> can.Message:
        """A heartbeat of `node` (plant | ctrl)."""
        return self._frame(self.status_msgs[node], {"State": int(state), "Fault": int(fault),
                                                    "Tick": tick & 0xFFFFFFFF, "Version": version}, counter)

    def clamp_sensors(self, q: np.ndarray, qd: np.ndarray) -> tuple[np.ndarray, np.ndarray, bool]:
        """Readings limited to what the frames can carry; the flag says whether any was clipped."""
        if max(map(abs, q.tolist()), default=0.0) <= self.q_max and \
                max(map(abs, qd.tolist()), default=0.0) <= self.qd_max:
            return q, qd, False  # the usual case, without numpy's per-call cost
        qc, qdc = np.clip(q, -self.q_limit, self.q_limit), np.clip(qd, -self.qd_limit, self.qd_limit)
        return qc, qdc, True

    def clamp_commands(self, tau: np.ndarray) -> tuple[np.ndarray, bool]:
        if all(abs(v) <= lim for v, lim in zip(tau.tolist(), self._tau_limits, strict=True)):
            return tau, False
        return np.clip(tau, -self.tau_limit, self.tau_limit), True

    # -- receiving --------------------------------------------------------------------------------

    def kinds_of_ids(self) -> dict:
        """Frame ID → (kind, index) of every message of ours."""
        return self._kinds

    def kind(self, frame_id: int) -> tuple[str, int] | None:
        return self._kinds.get(frame_id)

    def decoder(self, frame_id: int) -> tuple | None:
        """(kind, index, decode) of one of our messages, decode(payload) giving its signals (None: not ours): what
        :meth:`decode_payload` does, for a caller that resolves it once per ID (bridge.link)."""
        return self._rx.get(frame_id)

    def length(self, frame_id: int) -> int | None:
        """The payload length of one of our messages (None: not ours)."""
        return self._lengths.get(frame_id)

    def decode_payload(self, frame_id: int, data: bytes, timestamp: float) -> Decoded | None:
        """A frame's signals from its ID and payload (the right length: see :meth:`length`)."""
        rx = self._rx.get(frame_id)
        if rx is None:
            return None
        t = _clock()
        values = rx[2](data)
        self.costs.seconds["codec"] += _clock() - t
        return _new_decoded(Decoded, (rx[0], rx[1], self.protection.counter(data), values, timestamp or time.time(),
                                      False))

    def decode(self, msg: can.Message) -> Decoded | None:
        """The frame's signals (scaled), or None if it is not one of ours. Check E2E first."""
        rx = self._rx.get(msg.arbitration_id)
        if rx is None:
            return None
        t = _clock()
        data = bytes(msg.data)
        values = rx[2](data)
        self.costs.seconds["codec"] += _clock() - t
        return _new_decoded(Decoded, (rx[0], rx[1], self.protection.counter(data), values,
                                      msg.timestamp or time.time(), False))

    def sensor_values(self, frames: list[Decoded]) -> tuple[np.ndarray, np.ndarray]:
        q, qd = np.zeros(self.layout.nq), np.zeros(self.layout.nv)
        for f in frames:
            for name, group, i in self._sensor_signals[f.index]:
                (q if group == "q" else qd)[i] = f.values[name]
        return q, qd

    def command_values(self, frames: list[Decoded]) -> np.ndarray:
        tau = np.zeros(self.layout.nv)
        for f in frames:
            for name, i in self._command_signals[f.index]:
                tau[i] = f.values[name]
        return tau

    # -- the channel without a bus ------------------------------------------------------------------

    def quantise_sensors(self, q: np.ndarray, qd: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The readings as the controller decodes them from the frames (an encode and a decode each)."""
        return (np.array([f(v) for f, v in zip(self._q_quant, q.tolist(), strict=True)]),
                np.array([f(v) for f, v in zip(self._qd_quant, qd.tolist(), strict=True)]))

    def quantise_commands(self, tau: np.ndarray) -> np.ndarray:
        return np.array([f(v) for f, v in zip(self._tau_quant, tau.tolist(), strict=True)])
