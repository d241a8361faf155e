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
from cantools.database.conversion import (
    IdentityConversion,
    LinearConversion,
    LinearIntegerConversion,
    NamedSignalConversion,
)

_LINEAR = (IdentityConversion, LinearIntegerConversion, LinearConversion)  # raw_to_scaled: raw * scale + offset


def _scaling(conv):
    """(scale, offset) when cantools' ``raw_to_scaled(raw, decode_choices=False)`` is ``raw * scale + offset``
    (its linear conversions, and a named one's underlying conversion), else None."""
    if type(conv) is NamedSignalConversion:
        conv = conv._conversion
    return (conv.scale, conv.offset) if type(conv) in _LINEAR else None


def _rounding_divisor(conv):
    """(offset, scale) when cantools' ``numeric_scaled_to_raw(value)`` is ``round((value - offset) / scale)`` (a
    LinearConversion of an integer signal, the DBC's scaled signals), else None (its own method is called)."""
    if type(conv) is NamedSignalConversion:
        conv = conv._conversion
    return (conv.offset, conv.scale) if type(conv) is LinearConversion and not conv.is_float else None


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
        # what encode and decode run per signal, resolved once: the conversion's arithmetic where it is plain
        # (the same operations cantools does, so the same bits and values), its own method where it is not
        self._encoding = [(name, start, mask, lo, hi, _rounding_divisor(conv), conv.numeric_scaled_to_raw)
                          for name, start, _length, mask, _signed, conv, lo, hi in self.signals]
        self._decoding = [(name, start, mask, 1 << (length - 1) if signed else 0, 1 << length, _scaling(conv), conv)
                          for name, start, length, mask, signed, conv, _lo, _hi in self.signals]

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
        try:
            ordered = [values[name] for name, *_ in self._encoding]
        except KeyError:  # signal by signal, as cantools: the first one missing or wrong raises
            for name, _start, _mask, lo, hi, _divisor, to_raw in self._encoding:
                if name not in values:
                    raise EncodeError(f'The signal "{name}" is required for encoding.') from None
                self.check(name, values[name], lo, hi)
                to_raw(values[name])
            raise
        return self.encode_ordered(ordered)

    def encode_ordered(self, values) -> bytes:
        """:meth:`encode` of the signals' values given in the message's signal order (a sequence, one a signal)."""
        return self._pack(self._encoding, values, 0)

    def _pack(self, encoding: list, values, packed: int) -> bytes:
        for (name, start, mask, lo, hi, divisor, to_raw), value in zip(encoding, values, strict=True):
            kind = type(value)
            if (kind is not float and kind is not int) or (lo is not None and value < lo) or \
                    (hi is not None and value > hi):
                self.check(name, value, lo, hi)  # (raises, unless an int or float of another type in range)
            raw = to_raw(value) if divisor is None else round((value - divisor[0]) / divisor[1])
            packed |= (raw & mask) << start
        return packed.to_bytes(self.length, "little")

    def signal_names(self) -> list[str]:
        """The message's signals, in the order :meth:`encode_ordered` takes their values."""
        return [name for name, *_ in self._encoding]

    def packer(self, constants: dict) -> Packer:
        """:meth:`encode` for frames in which the signals of `constants` always have those values (the protection's
        header and the authenticator's trailer, filled on sending): their bits are packed once, here, and the
        packer takes the other signals' values (:attr:`Packer.names`, in order). Each signal's bits are its own,
        so the frames are the same; a constant that does not encode (out of range) is left to every call, to
        raise there as before."""
        return Packer(self, constants)


    def decode(self, data: bytes) -> dict:
        packed = int.from_bytes(data[: self.length], "little")
        out = {}
        for name, start, mask, sign, full, scaling, conv in self._decoding:
            raw = (packed >> start) & mask
            if raw & sign:
                raw -= full
            out[name] = conv.raw_to_scaled(raw, decode_choices=False) if scaling is None else \
                raw * scaling[0] + scaling[1]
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


class Packer:
    """A message's packing with some signals' values fixed: see :meth:`CompiledMessage.packer`."""

    def __init__(self, compiled: CompiledMessage, constants: dict):
        self.compiled = compiled
        self.base = 0
        try:
            fixed = [(entry, constants[entry[0]]) for entry in compiled._encoding if entry[0] in constants]
            self.base = int.from_bytes(compiled._pack([e for e, _ in fixed], [v for _, v in fixed], 0), "little")
        except (EncodeError, TypeError, ValueError, OverflowError):  # every call packs them, and raises
            constants = {}
        self.encoding = [e for e in compiled._encoding if e[0] not in constants]
        self.names = [e[0] for e in self.encoding]

    def pack(self, values) -> bytes:
        """The payload, given the values of :attr:`names` in order."""
        return self.compiled._pack(self.encoding, values, self.base)
