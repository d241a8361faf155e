"""A frame protection's rolling counter: which counter the frames of tick n carry, and back.

The frames of tick n carry n modulo the protection's counter range (``2 ** counter_bits``). A protection
(:mod:`bridge.protection`) inherits :class:`RollingCounter` and sets ``counter_bits``; whatever matches
frames to ticks by their counter — the plant node's command sets, the controller node's sensor sets, the
authenticator's held frames (:mod:`bridge.secoc`), the protection's own supervisor — asks the protection in
use for this arithmetic, never writes a modulus of its own. A counter at most ``counter_window − 1`` behind
another belongs to a recent tick (half the range: so a counter ahead is never mistaken for one behind).
"""

from __future__ import annotations


class RollingCounter:
    """The tick ↔ counter arithmetic of a protection whose counter has ``counter_bits`` bits."""

    counter_bits: int
    counter_modulus: int  # 2 ** counter_bits, set with counter_bits
    counter_window: int  # counter_modulus // 2: how far behind a counter still belongs to a recent tick

    def __init_subclass__(cls, **kwargs) -> None:
        super().__init_subclass__(**kwargs)
        bits = getattr(cls, "counter_bits", None)
        if bits is not None:
            if not isinstance(bits, int) or bits < 2:
                raise TypeError(f"{cls.__name__}.counter_bits must be an int ≥ 2, not {bits!r}")
            cls.counter_modulus = 1 << bits
            cls.counter_window = cls.counter_modulus // 2

    def counter_for(self, tick: int) -> int:
        """The counter of the frames of tick n: n mod the counter's range."""
        return tick % self.counter_modulus

    def tick_of(self, counter: int, newest_tick: int) -> int:
        """The most recent tick at or before `newest_tick` whose frames carry `counter`."""
        return newest_tick - ((newest_tick - counter) % self.counter_modulus)

    def counter_recent(self, counter: int, reference: int) -> bool:
        """`counter` is at most counter_window − 1 ticks behind `reference` (or equal to it)."""
        return (reference - counter) % self.counter_modulus < self.counter_window

    def counter_delta(self, counter: int, last: int) -> int:
        """How many ticks `counter` is ahead of `last` (0 … counter_modulus − 1)."""
        return (counter - last) % self.counter_modulus
