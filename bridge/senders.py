"""The tripwire for a second sender on the streams that are not authenticated (``security.scope = "commands"``:
the plant's; ``security.auth = "none"``: all): the genuine sender puts one payload on an (ID, counter) per round
of the counter (a lockstep retransmission is the same bytes again), so two different CRC-valid payloads on one
(ID, counter) within a few frames of each other are two senders (the node's ``sender_conflicts``; the run is
marked ``under_attack``).
"""

from __future__ import annotations

from collections import Counter

from bridge.e2e import plain_counter_mask

SECOND_SENDER_WINDOW = 4  # frames on one ID: a second payload with the same counter within these is a second sender


class SecondSender:
    """Per unauthenticated ID: the last payload seen with each counter value, and when (the number of CRC-valid
    frames seen on that ID). The genuine sender's next payload with a counter comes a whole round of the counter
    later (16 ticks with E2E's 4 bits; a retransmission is byte-identical); a different payload with the same
    counter within SECOND_SENDER_WINDOW frames on the ID is another sender's (``conflicts``, by ID). The first
    one seen stays: the second is refused (the genuine one, when the forgery came first — which is why this is
    an alarm, not a protection)."""

    def __init__(self, protection) -> None:
        self.counter = protection.counter
        self._mask = plain_counter_mask(protection)  # (the counter inline, where it is profile 2's)
        self.conflicts: Counter[int] = Counter()
        # per ID: [CRC-valid frames seen on it, {counter: (the last payload seen with it, its number)}]
        self._ids: dict[int, list] = {}

    def conflicts_with(self, frame_id: int, payload: bytes) -> bool:
        """A CRC-valid frame arrived: True (and counted) if it conflicts with a recent one on its (ID, counter)."""
        state = self._ids.get(frame_id)
        if state is None:
            state = self._ids[frame_id] = [0, {}]
        seq = state[0] = state[0] + 1
        slots = state[1]
        mask = self._mask
        c = payload[1] & mask if mask is not None else self.counter(payload)
        held = slots.get(c)
        if held is not None and held[0] != payload and seq - held[1] <= SECOND_SENDER_WINDOW:
            self.conflicts[frame_id] += 1
            return True
        slots[c] = (payload, seq)
        return False
