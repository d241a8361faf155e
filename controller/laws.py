"""The control laws by name: ``make_law("mtj", model, config)``. Importing this module registers every
law shipped (one module each); a new law is its module plus one line here."""

from __future__ import annotations

from controller import ct, mtj, tj  # noqa: F401  (each registers its law)
from controller.errors import ConfigError
from controller.law import LAWS, ControlLaw, LawConfig
from controller.robot_model import RobotModel

__all__ = ["LAWS", "law_class", "make_law"]


def law_class(name: str) -> type[ControlLaw]:
    try:
        return LAWS[name]
    except KeyError:
        raise ConfigError("controller.law", f"unknown control law {name!r}; valid: {', '.join(LAWS)}") from None


def make_law(name: str, model: RobotModel, config: LawConfig) -> ControlLaw:
    return law_class(name)(model, config)
