"""The DBC's messages compiled once into plain bit packing, with cantools' own semantics.

cantools is the reference: it parses the DBC, and each signal's conversion (``numeric_scaled_to_raw``,
``raw_to_scaled``) and limits come from it. What cantools does again on every call — look the signals
up by name, validate through several layers, pack through bitstruct — is done here once, at build
time, for the little-endian signals the mtjsim database uses: encoding is ``raw & mask << start`` per
signal, decoding the reverse. Strict as cantools' ``encode(strict=True)``: a value beyond a signal's
range (with cantools' tolerance of a millionth of a step) raises ``cantools.database.EncodeError``.
``tests/test_bridge.py`` checks encode and decode against cantools frame for frame, at and beyond
every limit.

Each message's decoding, and each packer's packing (:meth:`CompiledMessage.packer`), is also written out
once as a function of its own, one line a signal (:func:`_straight`): the same operations on the same
values, without the loop over the signals' tuples. The packing's runs only when every value is an int or
a float within its signal's limits, else the loop above runs (and raises as before), so the two can differ
in speed only.
"""

from __future__ import annotations

from collections.abc import Callable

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
    def __init__(self, message) -> None:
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
        self.decode: Callable[[bytes], dict] = _decoder(self)  # (the loop's own: _decode)
        self._ordered = _packer(Packer(self, {}))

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
        return self._ordered(values)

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


    def _decode(self, data: bytes) -> dict:
        """The payload's signals (scaled): what :attr:`decode`, written out per message, does."""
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
        self.pack: Callable[..., bytes] = _packer(self)

    def _pack(self, values) -> bytes:
        """The payload, given the values of :attr:`names` in order: what :attr:`pack`, written out, does."""
        return self.compiled._pack(self.encoding, values, self.base)


def _straight(name: str, args: str, lines: list[str], names: dict):
    """A function `name(args)` of `lines`, the values it refers to from `names` (never written into the code)."""
    source = f"def {name}({args}):\n" + "".join(f"    {line}\n" for line in lines)
    scope = dict(names)
    exec(compile(source, f"<bridge.packing {name}>", "exec"), scope)  # (our own text, of the DBC's layout)
    return scope[name]


def _packer(packer: Packer):
    """:meth:`Packer._pack` written out: `values` (a sequence of len(names)) unpacked into one local each; when
    each is an int or a float within its signal's limits, the payload as one expression (each signal's
    ``(raw & mask) << start`` OR-ed onto the base, raw as the loop computes it); else the loop."""
    compiled, encoding = packer.compiled, packer.encoding
    names: dict = {"slow": packer._pack, "base": packer.base, "length": compiled.length, "_float": float,
                   "_int": int, "_round": round}
    if not encoding:
        return _straight("pack", "values", ["return slow(values)"], names)
    plain, terms = [], []
    for k, (_name, start, mask, lo, hi, divisor, to_raw) in enumerate(encoding):
        v = f"v{k}"
        test = f"(type({v}) is _float or type({v}) is _int)"
        if lo is not None:
            names[f"lo{k}"] = lo
            test += f" and {v} >= lo{k}"
        if hi is not None:
            names[f"hi{k}"] = hi
            test += f" and {v} <= hi{k}"
        plain.append(test)
        if divisor is None:
            names[f"raw{k}"] = to_raw
            raw = f"raw{k}({v})"
        else:
            names[f"off{k}"], names[f"scale{k}"] = divisor
            raw = f"_round(({v} - off{k}) / scale{k})"
        terms.append(f"({raw} & {mask}) << {start}")
    unpack = ", ".join(f"v{k}" for k in range(len(encoding)))
    return _straight("pack", "values", [
        "values = tuple(values)", "try:", f"    {unpack}, = values", "except (TypeError, ValueError):",
        "    return slow(values)",
        f"if {' and '.join(f'({t})' for t in plain)}:",
        f"    return (base | {' | '.join(terms)}).to_bytes(length, 'little')",
        "return slow(values)"], names)


def _decoder(compiled: CompiledMessage):
    """:meth:`CompiledMessage._decode` written out: each signal's raw bits, its sign, its scaling (or its
    conversion's own method), into the dict in the message's signal order."""
    names: dict = {}
    lines = [f"packed = int.from_bytes(data[:{compiled.length}], 'little')"]
    items = []
    for k, (name, start, mask, sign, full, scaling, conv) in enumerate(compiled._decoding):
        lines.append(f"r{k} = (packed >> {start}) & {mask}")
        if sign:
            lines.append(f"if r{k} & {sign}:")
            lines.append(f"    r{k} -= {full}")
        names[f"n{k}"] = name
        if scaling is None:
            names[f"conv{k}"] = conv
            items.append(f"n{k}: conv{k}.raw_to_scaled(r{k}, decode_choices=False)")
        else:
            names[f"scale{k}"], names[f"off{k}"] = scaling
            items.append(f"n{k}: r{k} * scale{k} + off{k}")
    lines.append(f"return {{{', '.join(items)}}}")
    return _straight("decode", "data", lines, names)
