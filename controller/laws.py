"""The control laws by name: ``make_law("mtj", model, config)``."""

from __future__ import annotations

from controller.ct import ComputedTorque
from controller.law import ControlLaw, LawConfig
from controller.mtj import ModifiedTransposeJacobian
from controller.robot_model import RobotModel
from controller.tj import TransposeJacobian

LAWS: dict[str, type[ControlLaw]] = {
    cls.name: cls for cls in (TransposeJacobian, ModifiedTransposeJacobian, ComputedTorque)
}


def make_law(name: str, model: RobotModel, config: LawConfig) -> ControlLaw:
    try:
        cls = LAWS[name]
    except KeyError:
        raise ValueError(f"unknown control law {name!r}; valid: {', '.join(LAWS)}") from None
    return cls(model, config)
