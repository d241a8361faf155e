"""A law's memory read back after a delay: the memory a law returned `steps` evaluations ago.

A law is a pure function (t, q, q̇, reference, memory) → (output, memory); its caller keeps the memory.
Fed back at once (``steps = 1``) the law reads what it returned at the previous evaluation — for MTJ,
F_{n−1}, the paper's sampled reading. Evaluated every h with ``steps = Δt/h``, MTJ reads F(t − Δt): the
memory "a signal delayed by Δt_n" of a continuous-time reading of eq. (16). Before `steps` evaluations
have passed there is nothing that old and the law gets its initial memory (MTJ: k = 0, the TJ command),
as the history of a delayed signal is zero before t = 0. Knows nothing of any particular law.
"""

from __future__ import annotations

from typing import Any


class MemoryDelayLine:
    def __init__(self, initial: Any, steps: int):
        if steps < 1:
            raise ValueError(f"a memory delay of {steps} evaluations: needs ≥ 1")
        self.steps = steps
        self._ring: list[Any] = [initial] * steps
        self._i = 0

    def read(self) -> Any:
        """The memory for this evaluation: the one written `steps` evaluations ago."""
        return self._ring[self._i]

    def write(self, memory: Any) -> None:
        """What this evaluation returned; moves on to the next evaluation."""
        self._ring[self._i] = memory
        self._i = (self._i + 1) % self.steps
