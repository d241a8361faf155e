"""Property-based tests (hypothesis): the codec's round trip at and beyond every signal's limits, any bytes
into a node's receiving end (never anything but a counted rejection), the bits a frame occupies on the wire
(the table-driven count against the bit lists it replaced), and the scenario parser (any TOML
document or --set text gives a scenario or a ScenarioError naming where and which key)."""

from __future__ import annotations

import dataclasses
import json
import math

import bitlist_reference
import can
import cantools
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from bridge import secoc
from bridge.codec import Codec
from bridge.dbc import ID_COMMAND, ID_SENSOR, Q_SCALE, QD_SCALE, Layout, dbc_text
from bridge.link import Link
from bridge.recorder import frame_bits, wire_bits
from mtjsim.engine import scenario as scn
from mtjsim.engine.plan import load_scenario

SETTINGS = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])


def codec_for(nq: int, nv: int, fd: bool, auth: bool) -> Codec:
    trailer = 8 * secoc.TRAILER_BYTES if fd and auth else 0
    layout = Layout(nq, nv, fd, (1000.0,) * nv, sensor_trailer_bits=trailer, command_trailer_bits=trailer)
    streams = secoc.Streams.of("all", fd, [ID_SENSOR + k for k in range(1, len(layout.sensor_frames) + 1)],
                               [ID_COMMAND + k for k in range(1, len(layout.command_frames) + 1)]) if auth else None
    return Codec(layout, dbc_text(layout, ["rad"] * nq, ["rad/s"] * nv, ["N.m"] * nv, auth=streams), auth=streams)


CODECS = {(nq, nv, fd, auth): codec_for(nq, nv, fd, auth) for nq, nv in ((2, 2), (7, 6), (1, 1))
          for fd in (False, True) for auth in (False, True)}
finite = st.floats(allow_nan=False, allow_infinity=False, width=64)


@SETTINGS
@given(key=st.sampled_from(sorted(CODECS)), data=st.data())
def test_sensor_and_command_frames_round_trip_within_their_resolution_and_clamp_beyond(key, data):
    codec = CODECS[key]
    nq, nv = codec.layout.nq, codec.layout.nv
    q = np.array(data.draw(st.lists(finite.filter(lambda v: abs(v) < 1e9), min_size=nq, max_size=nq)))
    qd = np.array(data.draw(st.lists(finite.filter(lambda v: abs(v) < 1e9), min_size=nv, max_size=nv)))
    qc, qdc, clipped = codec.clamp_sensors(q, qd)
    assert clipped == bool(np.any(np.abs(q) > codec.q_max) or np.any(np.abs(qd) > codec.qd_max))
    tick = data.draw(st.integers(0, 2**32 - 1))
    frames = codec.sensors(tick, qc, qdc)  # never raises once clamped
    got_q, got_qd = codec.sensor_values([codec.decode(f) for f in frames])
    assert np.all(np.abs(got_q - qc) <= Q_SCALE / 2 + 1e-9 * np.abs(qc))
    assert np.all(np.abs(got_qd - qdc) <= QD_SCALE / 2 + 1e-9 * np.abs(qdc))
    assert codec.decode(codec.sync(tick)).tick == tick
    tau = np.array(data.draw(st.lists(finite.filter(lambda v: abs(v) < 1e9), min_size=nv, max_size=nv)))
    tc, _ = codec.clamp_commands(tau)
    back = codec.command_values([codec.decode(f) for f in codec.commands(tick, tc)])
    assert np.all(np.abs(back - tc) <= codec.tau_limit / (2**23 - 1) / 2 + 1e-9)


@SETTINGS
@given(key=st.sampled_from(sorted(CODECS)), over=st.floats(1.0001, 1e6))
def test_strict_encoding_refuses_values_beyond_the_frames_range(key, over):
    codec = CODECS[key]
    q = np.zeros(codec.layout.nq)
    q[0] = codec.q_max * over + Q_SCALE
    with pytest.raises(cantools.database.EncodeError):
        codec.sensors(0, q, np.zeros(codec.layout.nv))  # never wraps around: the sender must clamp


class ListBus:
    """A bus that hands out the frames in `frames` (those given, then any put in it), one at a time, then nothing."""

    def __init__(self, frames=()):
        self.frames = list(frames)

    def recv(self, timeout=None):
        return self.frames.pop(0) if self.frames else None

    def send(self, msg):
        pass

    def shutdown(self):
        pass


frame_ids = st.sampled_from(sorted({*CODECS[(2, 2, False, True)].ctrl_ids, *CODECS[(2, 2, False, True)].plant_ids,
                                    0x123, 0x7FF, 0x000}))


@st.composite
def made_up_frames(draw, codec: Codec):
    """Frames a node may receive: any ID and bytes, bytes of a message's exact length, and well-formed frames
    with a valid E2E protection (the CRC and a counter) but made-up contents."""
    lengths = sorted({m.length for m in codec.db.messages})
    ident = draw(frame_ids)
    kind = draw(st.sampled_from(["any", "exact", "e2e"]))
    if kind == "any":
        return ident, draw(st.binary(max_size=64))
    n = codec.length(ident) or draw(st.sampled_from(lengths))
    data = draw(st.binary(min_size=n, max_size=n))
    if kind == "e2e" and codec.kind(ident) is not None:
        data = bytes(codec.protection.protect(ident, data, draw(st.integers(0, 15))))
    return ident, data


@SETTINGS
@given(key=st.sampled_from(sorted(CODECS)), data=st.data(), role=st.sampled_from(["plant", "ctrl"]))
def test_any_bytes_into_a_node_are_rejected_and_counted_never_raised(key, data, role):
    codec = CODECS[key]
    frames = data.draw(st.lists(made_up_frames(codec), max_size=60))
    accept = codec.ctrl_ids if role == "plant" else codec.plant_ids
    security = None
    if codec.auth is not None:
        security = secoc.make_security(secoc.Key("aes-cmac", bytes(16)), "test", codec.auth, codec.protection,
                                       accept)
    msgs = [can.Message(arbitration_id=i, data=d, is_extended_id=False, is_fd=len(d) > 8) for i, d in frames]
    link = Link(ListBus(msgs), codec, accept, security=security)
    returned = []
    while (f := link.receive(0.0)) is not None:
        returned.append(f)
    fig = link.figures()
    ours = sum(1 for i, _ in frames if i in accept)
    # (bridge.rxguard) a frame of one of our IDs not in the bus's format (FD on a classical bus) is refused before
    # it is received, counted as malformed: those of the peer's IDs are among `ours`, those of the node's own not
    wrong_format = [i for i, d in frames if i in codec.plant_ids | codec.ctrl_ids and (len(d) > 8) != codec.layout.fd]
    wrong_own = sum(1 for i in wrong_format if i not in accept)
    malformed = fig["malformed_rx"]
    assert malformed["fd_on_classical"] + malformed["classical_on_fd"] == len(wrong_format)
    assert fig["frames_rx"] == ours - (len(wrong_format) - wrong_own)
    counted = fig["e2e"]["rejected_total"] + fig["repeats_rx"] + fig.get("auth", {}).get("rejected_total", 0) + \
        fig["malformed_rx_total"] - wrong_own
    fresh = [f for f in returned if not f.repeat]
    if security is not None:
        assert fresh == []  # nothing made up is authentic
        assert counted == ours  # every frame: a rejection by reason, or a copy of one already held
    else:  # E2E alone: a made-up frame with a valid CRC and counter gets through (that is what E2E is)
        assert counted + len(fresh) == ours


def test_an_extended_frame_with_one_of_our_numbers_is_not_ours():
    codec = CODECS[(2, 2, False, False)]
    genuine = codec.commands(3, np.array([1.0, -1.0]))
    extended = [can.Message(arbitration_id=m.arbitration_id, data=bytes(m.data), is_extended_id=True) for m in genuine]
    link = Link(ListBus(extended), codec, codec.ctrl_ids)
    assert link.receive(0.0) is None and link.figures()["frames_rx"] == 0
    link = Link(ListBus(genuine), codec, codec.ctrl_ids)  # the same frames, standard: taken
    assert link.receive(0.0) is not None and link.figures()["frames_rx"] >= 1


# -- bits on the wire ------------------------------------------------------------------------------------

# bytes that make long runs of equal bits (and so stuff bits, across byte boundaries too) as well as any byte
wire_byte = st.one_of(st.sampled_from([0x00, 0xFF, 0x0F, 0xF0, 0x55, 0xAA, 0x07, 0xF8, 0x1F, 0xE0]),
                      st.integers(0, 255))
FD_LENGTHS = (0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64)


@settings(max_examples=1000, deadline=None)
@given(extended=st.booleans(), remote=st.booleans(), fd=st.booleans(), data=st.data())
def test_table_driven_frame_bits_equals_the_bit_list_count(extended, remote, fd, data):
    """Any frame, standard or extended, data or remote, classical or FD: the table-driven count is the count of
    the bit lists it replaced (tests/bitlist_reference.py), stuff bits and all."""
    ident = data.draw(st.integers(0, (1 << 29) - 1 if extended else (1 << 11) - 1))
    remote = remote and not fd  # CAN FD has no remote frames
    payload = bytes(data.draw(st.lists(wire_byte, max_size=64 if fd else 8)))
    if fd:
        payload = payload[: max(n for n in FD_LENGTHS if n <= len(payload))]
    dlc = data.draw(st.integers(0, 8)) if remote else None
    msg = can.Message(arbitration_id=ident, data=b"" if remote else payload, is_extended_id=extended,
                      is_remote_frame=remote, is_fd=fd, dlc=dlc)
    assert frame_bits(msg) == bitlist_reference.frame_bits(msg)
    assert wire_bits(ident, msg.data, extended=extended, remote=remote, fd=fd, dlc=msg.dlc) == frame_bits(msg)


# -- the scenario parser ---------------------------------------------------------------------------------

KEYS = [r["key"] for r in scn.schema()]
toml_scalar = st.one_of(st.integers(-2**63, 2**63 - 1), finite, st.booleans(), st.text(max_size=20),
                        st.sampled_from(["inf", "-inf", "nan"]).map(lambda s: ("raw", s)))
toml_value = st.recursive(toml_scalar, lambda inner: st.one_of(st.lists(inner, max_size=4),
                                                                st.dictionaries(st.text("abcxyz_", min_size=1,
                                                                                        max_size=5), inner,
                                                                                max_size=3)), max_leaves=6)


def toml_literal(v) -> str:
    if isinstance(v, tuple):
        return v[1]
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return repr(v) if math.isfinite(v) else ("inf" if v > 0 else "-inf")
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, list):
        return "[" + ", ".join(toml_literal(x) for x in v) + "]"
    return "{ " + ", ".join(f"{k} = {toml_literal(x)}" for k, x in v.items()) + " }"


def check_error(exc: scn.ScenarioError, source: str, key: str | None = None) -> None:
    text = str(exc)
    assert text.startswith(source) or source in text, text
    if key is not None and exc.key:
        assert exc.key in text


@SETTINGS
@given(entries=st.dictionaries(st.one_of(st.sampled_from(KEYS), st.text("abcdefghijklmnopqrstuvwxyz._", min_size=1,
                                                                        max_size=12)),
                               toml_value, max_size=6))
def test_any_toml_document_gives_a_scenario_or_an_error_naming_the_key(tmp_path_factory, entries):
    sections: dict[str, dict] = {}
    top = {}
    for dotted, value in entries.items():
        section, _, key = dotted.partition(".")
        if not key or not section or "." in key:
            top[dotted.strip(".") or "x"] = value
        else:
            sections.setdefault(section, {})[key] = value
    lines = [f'"{k}" = {toml_literal(v)}' for k, v in top.items()]
    for section, values in sections.items():
        lines.append(f'["{section}"]')
        lines += [f'"{k}" = {toml_literal(v)}' for k, v in values.items()]
    path = tmp_path_factory.mktemp("scn") / "s.toml"
    path.write_text("\n".join(lines) + "\n")
    try:
        s = load_scenario(path)
    except scn.ScenarioError as exc:
        check_error(exc, str(path), exc.key)
        return
    assert isinstance(s, scn.Scenario)
    json.dumps(s.to_dict())  # a valid scenario is always writable as scenario.json


@SETTINGS
@given(text=st.text(max_size=80))
def test_any_text_as_a_toml_file_gives_a_scenario_or_an_error(tmp_path_factory, text):
    path = tmp_path_factory.mktemp("scn") / "s.toml"
    path.write_text(text)
    try:
        load_scenario(path)
    except scn.ScenarioError as exc:
        check_error(exc, str(path))


@SETTINGS
@given(key=st.one_of(st.sampled_from(KEYS), st.text(max_size=15)), raw=st.one_of(
    st.text(max_size=20), toml_value.map(toml_literal)))
def test_any_set_text_gives_a_scenario_or_an_error_naming_the_set(key, raw):
    text = f"{key}={raw}"
    try:
        load_scenario("example1", [text])
    except scn.ScenarioError as exc:
        assert exc.source == f"--set {text}" or exc.source.endswith("example1.toml"), (exc.source, text)
        if exc.source.endswith("example1.toml"):  # a size check after the set: it names the key it is about
            assert exc.key
        return


def test_the_schema_covers_every_section_field():
    names = {r["key"] for r in scn.schema()}
    for section, cls in scn.SECTIONS.items():
        assert {f"{section}.{f.name}" for f in dataclasses.fields(cls)} <= names
    assert "security.auth" in names and "faults.bus_off_node" in names
