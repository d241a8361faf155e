"""Frame protections by name: what every frame carries besides its signals, and the receiver's check.

A protection reserves ``header_bits`` at the start of each payload (named ``header_signals`` in the
DBC), fills them on sending (:meth:`protect`, given the frame's ID, payload and counter) and gives each
receiver a supervisor whose ``check(frame_id, payload) -> bool`` accepts or rejects a frame and counts
rejections by reason (``figures()``); ``intact(frame_id, payload)`` is its stateless part (the CRC), which
runs before authentication (:mod:`bridge.secoc`) while the stateful part runs after it. The counter is
the protection's own: its width (``counter_bits``) and the arithmetic every node does with it (which
counter the frames of tick n carry, which tick a counter names, how far behind a counter is still
recent) come from the protection in use (:class:`bridge.counter.RollingCounter`), never from a modulus
written elsewhere. The codec and the links take one by name (``bus.protection``);
a new protection is one module that defines the class and registers it here.
"""

from __future__ import annotations

from typing import Protocol

from bridge.e2e import E2EProfile2


class Supervisor(Protocol):
    def check(self, frame_id: int, payload: bytes) -> bool: ...

    def intact(self, frame_id: int, payload: bytes) -> bool: ...  # check's stateless part (counts a rejection)

    def reject(self, reason: str, n: int = 1) -> None: ...

    def advance(self, frame_ids, counter: int) -> None: ...

    def figures(self) -> dict: ...


class FrameProtection(Protocol):
    name: str
    header_bits: int
    header_signals: tuple[tuple[str, int, int], ...]  # (signal name, start bit, bits)
    description: str
    counter_bits: int  # the counter's width; the frames of tick n carry n mod counter_modulus
    counter_modulus: int
    counter_window: int  # a counter less than this far behind another belongs to a recent tick

    def counter_for(self, tick: int) -> int: ...

    def tick_of(self, counter: int, newest_tick: int) -> int: ...

    def counter_recent(self, counter: int, reference: int) -> bool: ...

    def protect(self, frame_id: int, payload: bytes, counter: int) -> bytearray: ...

    def counter(self, payload: bytes) -> int: ...

    def supervisor(self) -> Supervisor: ...


PROTECTIONS: dict[str, type[FrameProtection]] = {}


def register(cls: type[FrameProtection]) -> type[FrameProtection]:
    PROTECTIONS[cls.name] = cls
    return cls


register(E2EProfile2)
DEFAULT = E2EProfile2.name


def make_protection(name: str = DEFAULT) -> FrameProtection:
    try:
        return PROTECTIONS[name]()
    except KeyError:
        raise ValueError(f"unknown frame protection {name!r}; valid: {', '.join(PROTECTIONS)}") from None
