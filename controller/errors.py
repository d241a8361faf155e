"""Typed configuration errors of the controller side: which key is wrong and why."""

from __future__ import annotations

from bridge.errors import BadInput


class ConfigError(BadInput, ValueError):
    """A controller-side setting is wrong. `key` is its scenario name (``controller.site``, …)."""

    def __init__(self, key: str, reason: str):
        self.key, self.reason = key, reason
        super().__init__(f"{key}: {reason}")
