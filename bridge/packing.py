"""The DBC's messages compiled once into plain bit packing, with cantools' own semantics.

cantools is the reference: it parses the DBC, and each signal's conversion (``numeric_scaled_to_raw``,
``raw_to_scaled``) and limits come from it. What cantools does again on every call — look the signals
up by name, validate through several layers, pack through bitstruct — is done here once, at build
time, for the little-endian signals the mtjsim database uses: encoding is ``raw & mask << start`` per
signal, decoding the reverse. Strict as cantools' ``encode(strict=True)``: a value beyond a signal's
range (with cantools' tolerance of a millionth of a step) raises ``cantools.database.EncodeError``.
``tests/test_bridge.py`` checks encode and decode against cantools frame for frame, at and beyond
every limit.
"""

from __future__ import annotations

from cantools.database import EncodeError


class CompiledMessage:
    def __init__(self, message):
        self.name = message.name
        self.frame_id = message.frame_id
        self.length = message.length
        self.signals = []
        for s in message.signals:
            if s.byte_order != "little_endian" or s.is_multiplexer or s.multiplexer_ids:
                raise ValueError(f"{message.name}.{s.name}: only plain little-endian signals are compiled")
            tol = abs(s.conversion.scale) * 1e-6
            lo = None if s.minimum is None else s.minimum - tol
            hi = None if s.maximum is None else s.maximum + tol
            self.signals.append((s.name, s.start, s.length, (1 << s.length) - 1, s.is_signed, s.conversion, lo, hi))

    def check(self, name: str, value, lo, hi) -> None:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise EncodeError(f"Unable to encode signal '{name}' with type '{type(value).__name__}'.")
        if lo is not None and value < lo:
            raise EncodeError(f'Expected signal "{name}" value greater than or equal to {lo} in message '
                              f'"{self.name}", but got {value}.')
        if hi is not None and value > hi:
            raise EncodeError(f'Expected signal "{name}" value smaller than or equal to {hi} in message '
                              f'"{self.name}", but got {value}.')

    def encode(self, values: dict) -> bytes:
        packed = 0
        for name, start, _length, mask, _signed, conv, lo, hi in self.signals:
            try:
                value = values[name]
            except KeyError:
                raise EncodeError(f'The signal "{name}" is required for encoding.') from None
            self.check(name, value, lo, hi)
            packed |= (conv.numeric_scaled_to_raw(value) & mask) << start
        return packed.to_bytes(self.length, "little")

    def decode(self, data: bytes) -> dict:
        packed = int.from_bytes(data[: self.length], "little")
        out = {}
        for name, start, length, mask, signed, conv, _lo, _hi in self.signals:
            raw = (packed >> start) & mask
            if signed and raw >> (length - 1):
                raw -= 1 << length
            out[name] = conv.raw_to_scaled(raw, decode_choices=False)
        return out

    def quantiser(self, name: str):
        """A function giving what a value of signal `name` is after an encode and a decode (strict)."""
        for sname, _start, length, mask, signed, conv, lo, hi in self.signals:
            if sname == name:
                def quantise(value, name=name, length=length, mask=mask, signed=signed, conv=conv, lo=lo, hi=hi):
                    self.check(name, value, lo, hi)
                    raw = conv.numeric_scaled_to_raw(value) & mask
                    if signed and raw >> (length - 1):
                        raw -= 1 << length
                    return conv.raw_to_scaled(raw, decode_choices=False)
                return quantise
        raise KeyError(name)
