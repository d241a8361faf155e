"""docs/interface.md's worked examples are the project's own bytes: each fenced block marked
``example=NAME`` is regenerated here with the codec (bridge.codec through mtjsim.engine.plan), the E2E
protection (bridge.e2e) and the Signer (bridge.secoc), and must equal the text in the document, so the
document cannot silently go stale. ``python tests/test_interface_doc.py`` prints the blocks."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from bridge import dbc, e2e, secoc
from bridge.dbc import NodeFault, NodeState
from mtjsim.engine import plan

DOC = Path(__file__).resolve().parents[1] / "docs" / "interface.md"
BLOCK = re.compile(r"^```text example=(?P<name>[\w-]+)\n(?P<body>.*?)^```$", re.M | re.S)

TICK = 1234
Q, QD = np.array([0.785398, -0.5]), np.array([-1.2345, 0.1])
TAU = np.array([12.5, -3.75])
CMAC_KEY = bytes(range(16))  # 000102…0f
HMAC_KEY = bytes(range(32))  # 000102…1f


def _hex(data: bytes) -> str:
    return " ".join(f"{b:02X}" for b in data)


def _frame(m) -> str:
    return f"{m.arbitration_id:#05x} [{len(m.data):2}]  {_hex(bytes(m.data))}"


def _codec(*overrides: str):
    s = plan.load_scenario("example1", list(overrides))
    return plan.codec(s, plan.plant_spec(s, build=False))


def _crc_trace(frame_id: int, data: bytes) -> str:
    """Profile 2's CRC of a frame, step by step: the register after each byte (init 0xFF), the data ID, the XOR."""
    did = dbc.data_id(frame_id)
    covered = bytes(data[1:]) + bytes([did])
    steps = [f"{e2e.crc8_autosar(covered[:k]) ^ 0xFF:02X}" for k in range(1, len(covered) + 1)]
    crc = e2e.crc8_autosar(covered)
    assert crc == data[0] == e2e.profile2_crc(frame_id, data)
    return (f"CRC input   {_hex(covered)}   (bytes 1..{len(data) - 1}, then data ID {did:#04x})\n"
            f"register    FF -> {' -> '.join(steps)}\n"
            f"CRC         {steps[-1]} XOR FF = {crc:02X}   (byte 0)")


def _e2e_examples() -> dict[str, str]:
    c = _codec("security.auth=none")
    sync = c.sync(TICK)
    sensor = c.sensors(TICK, Q, QD)[0]
    command = c.commands(TICK, TAU)[0]
    status = c.status("ctrl", NodeState.RUNNING, NodeFault.NO_COMMAND, TICK, 37)
    return {
        "e2e-sync": f"{_frame(sync)}\n{_crc_trace(sync.arbitration_id, bytes(sync.data))}",
        "e2e-sensor": f"{_frame(sensor)}\n{_crc_trace(sensor.arbitration_id, bytes(sensor.data))}",
        "e2e-command": f"{_frame(command)}\n{_crc_trace(command.arbitration_id, bytes(command.data))}",
        "e2e-status": f"{_frame(status)}\n{_crc_trace(status.arbitration_id, bytes(status.data))}",
    }


def _mac_lines(mac: secoc.Mac, label: str, data: bytes, bits: int | None = None) -> list[str]:
    full = mac.tag(data)
    lines = [f"{label} input  {_hex(data)}", f"{label} MAC    {_hex(full)}   (first 5 bytes)"]
    if bits is not None:
        lines.append(f"{label} value  {int.from_bytes(full, 'little') & ((1 << bits) - 1):#x}   "
                     f"(low {bits} bits, little endian)")
    return lines


def _explain_classical(mac: secoc.Mac, streams: secoc.Streams, out: list, fv: int) -> list[str]:
    """The MAC inputs of a secured classical set (tag frames, frames, authenticator) as the Verifier recomputes
    them, each checked against the bytes the Signer sent."""
    auth = out[-1]
    stream = auth.arbitration_id
    tag_id = secoc.TAG_OF[stream]
    tag_frames = [m for m in out if m.arbitration_id == tag_id]
    frames = [m for m in out if m.arbitration_id not in (stream, tag_id)]
    lines = []
    for j, (t, part) in enumerate(zip(tag_frames, secoc.chunks(len(frames)), strict=True)):
        bits = secoc.tag_bits(len(part))
        tags = 0
        for k, i in enumerate(part):
            m = frames[i]
            data = secoc._tag_input(stream, m.arbitration_id, bytes(m.data))
            lines += _mac_lines(mac, f"tag {m.arbitration_id:#05x}", data, bits)
            tags |= (int.from_bytes(mac.tag(data), "little") & ((1 << bits) - 1)) << (k * bits)
        head = bytes(t.data[:1])
        check_in = secoc._tag_check_input(stream, fv, head, tags)
        lines += _mac_lines(mac, f"check {j}", check_in, secoc.TAG_CHECK_BITS)
        assert secoc.tag_field(bytes(t.data)) == (tags, secoc.tag_check(mac, stream, fv, head, tags))
    head = bytes(auth.data[:1])
    mac_in = secoc._mac_input(stream, fv, head, ((m.arbitration_id, bytes(m.data)) for m in frames))
    lines += _mac_lines(mac, "set", mac_in)
    assert mac.tag(mac_in) == bytes(auth.data[3:8])
    return lines


def _secured_examples() -> dict[str, str]:
    c = _codec()
    streams = c.auth
    mac = secoc.Mac(secoc.Key("aes-cmac", CMAC_KEY))
    out: dict[str, str] = {}
    # the plant's set of tick n (SYNC + sensor frames) and the command set answering it, FV = n
    plant = secoc.Signer(mac, streams, c.protection).secure([c.sync(TICK), *c.sensors(TICK, Q, QD)])
    ctrl = secoc.Signer(mac, streams, c.protection)
    command = ctrl.secure(c.commands(TICK, TAU), tick=TICK)
    # the controller's first heartbeat (its own FV count: 0)
    beat = ctrl.secure([c.status("ctrl", NodeState.READY, NodeFault.NONE, 0, 0)])
    for name, frames, fv in (("secoc-plant-set", plant, TICK), ("secoc-command-set", command, TICK),
                             ("secoc-heartbeat", beat, 0)):
        out[name] = "\n".join([*map(_frame, frames), *_explain_classical(mac, streams, frames, fv)])
    hmac_mac = secoc.Mac(secoc.Key("hmac-sha256", HMAC_KEY))
    hmac_cmd = secoc.Signer(hmac_mac, streams, c.protection).secure(c.commands(TICK, TAU), tick=TICK)
    out["secoc-command-set-hmac"] = "\n".join([*map(_frame, hmac_cmd),
                                               *_explain_classical(hmac_mac, streams, hmac_cmd, TICK)])
    # CAN FD: the trailer in the frame
    fd = _codec("bus.fd=true")
    m = secoc.Signer(mac, fd.auth, fd.protection).secure(fd.commands(TICK, TAU), tick=TICK)[0]
    data = bytes(m.data)
    zero = bytearray(data)
    zero[-secoc.TRAILER_BYTES:] = bytes(secoc.TRAILER_BYTES)
    zeroed = bytes(fd.protection.protect(m.arbitration_id, bytes(zero), fd.protection.counter(zero)))
    mac_in = secoc._mac_input(m.arbitration_id, TICK, b"", ((m.arbitration_id, zeroed),))
    assert mac.tag(mac_in) == data[-5:]
    out["secoc-fd-command"] = "\n".join([
        f"zeroed      {_hex(zeroed)}   (trailer zero, CRC over it)",
        *_mac_lines(mac, "trailer", mac_in),
        f"sent        {_hex(data)}", _crc_trace(m.arbitration_id, data)])
    return out


def examples() -> dict[str, str]:
    return {**_e2e_examples(), **_secured_examples()}


def test_the_documents_examples_are_the_codes_bytes():
    blocks = {m["name"]: m["body"].rstrip("\n") for m in BLOCK.finditer(DOC.read_text())}
    expected = examples()
    assert sorted(blocks) == sorted(expected), "the examples in docs/interface.md are not the ones generated here"
    for name, text in expected.items():
        assert blocks[name] == text, f"docs/interface.md, example={name}: regenerate it (python {__file__})"


if __name__ == "__main__":
    for name, text in examples().items():
        print(f"```text example={name}\n{text}\n```\n")
