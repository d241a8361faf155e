"""Transpose-Jacobian control, eq. (8) of the paper.

    Q = Jᵀ (Kp e + Kd ė),   e = x_des − x,  ė = ẋ_des − J q̇

Springs and dampers between the task point and the reference, mapped to joints by Jᵀ. Needs only the
kinematics (x, J); it never inverts J, so a singular configuration gives errors, not a failure.
Memoryless.
"""

from __future__ import annotations

from controller.law import ControlLaw, LawOutput, register, task_error


@register
class TransposeJacobian(ControlLaw):
    name = "tj"
    description = "transpose Jacobian, eq. (8): Q = Jᵀ(Kp e + Kd ė)"

    def compute(self, t, q, qd, ref, memory):
        ev = self.model.evaluate(q, qd)
        e, ed = task_error(ev, ref)
        force = self.kp * e + self.kd * ed
        return LawOutput(tau=ev.J.T @ force, force=force, x=ev.x, e=e, ed=ed, k=self.zero_k), None
