"""Start-up: another node of our own role on this bus, told from authenticated frames only.

A frame on one of our own IDs that we did not send proves nothing: anyone can send one (no key needed), so it
is counted (``foreign_frames``, by ID) and never stops a node. What does prove a second node of our role is a
heartbeat on our own status ID whose authenticator **verifies under our key** and whose bytes **we never
sent**: only a holder of the key signed it, and not we. So :class:`TwinWatch` verifies the frames on our own
status stream as the peer would (a verifier of its own, for that stream only) and calls a twin on the first
verified heartbeat that is not one of ours.

What it cannot tell: a copy of one of our own heartbeats (a replay, or our own echo) from a twin's heartbeat
that happens to be byte-identical to one we sent (the same state, tick and counter, signed with the same
freshness value: two nodes started together say the same things). The later of two such twins sees the
earlier one's heartbeats, which it has not sent yet, and stops; its last heartbeats (FAULT) are bytes the
earlier one never sent, so that one stops too. Where our status stream is not authenticated
(``security.auth = "none"``, and the plant's under ``security.scope = "commands"``) no frame can prove a twin:
there is no twin detection, and frames on our own IDs are only counted.
"""

from __future__ import annotations

from bridge import secoc


class TwinWatch:
    def __init__(self, security: secoc.Security | None, codec, status_id: int | None):
        self.status_id = status_id
        self.codec = codec
        self.verifier: secoc.Verifier | None = None
        self.ids: frozenset[int] = frozenset()
        self.sent: set[bytes] = set()  # the payloads of our own heartbeats (as secured) while watching
        if security is not None and status_id is not None and security.verifier.protects(status_id):
            # our own stream, verified as our peer verifies it: a verifier of its own (its freshness window
            # is the other sender's, not ours)
            own = secoc.make_security(security.key, security.key_origin, security.signer.streams, codec.protection,
                                      frozenset((status_id,)))
            self.verifier = own.verifier
            self.ids = frozenset((status_id, *security.signer.streams.auth_ids(frozenset((status_id,)))))

    @property
    def possible(self) -> bool:
        """Our status stream is authenticated: a twin can be told."""
        return self.verifier is not None

    def sending(self, frame_id: int, data: bytes) -> None:
        if frame_id == self.status_id and self.verifier is not None:
            self.sent.add(data)

    def is_twin(self, frame_id: int, data: bytes) -> bool:
        """A frame on one of our own IDs that we did not send: True if it completes a heartbeat on our status stream
        that verifies under our key and that we never sent."""
        v = self.verifier
        if v is None or frame_id not in self.ids or len(data) != self.codec.length(frame_id):
            return False
        if v.is_authenticator(frame_id):
            released = v.authenticator(frame_id, data)
        elif v.streams.fd:
            released = [(frame_id, data)] if v.check_trailer(frame_id, data) else []
        else:
            released = v.hold(frame_id, data)
        return any(fid == self.status_id and payload not in self.sent for fid, payload in released)
