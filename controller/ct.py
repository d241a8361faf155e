"""Computed-torque (model-based) control in task space, eqs. (4)–(6) of the paper.

    Q = Jᵀ (Ĥ u + Ĉ),   u = ẍ_des + Kd ė + Kp e,   Ĥ = J⁻ᵀ H J⁻¹,   Ĉ = J⁻ᵀ C − Ĥ J̇ q̇

which is evaluated without forming J⁻¹ as Q = H a + C with J a = u − J̇q̇ (the joint acceleration
that gives the task acceleration u). With the exact model the task error obeys ë + Kd ė + Kp e = 0.
H and C come from the controller's own model, whose mass properties may be off (`model_error`).
Needs J square and well conditioned: when cond(J) exceeds `ct_cond_max`, the tick is flagged
`ill_conditioned` and solved by damped least squares instead of producing garbage. Memoryless.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from bridge.params import param
from controller.errors import ConfigError
from controller.law import ControlLaw, LawOutput, register, task_error


@dataclass(frozen=True)
class CtOptions:
    ct_cond_max: float = param(1e6, "float", low=1.0, doc="CT: cond(J) above this is flagged, damped solve")


@register
class ComputedTorque(ControlLaw):
    name = "ct"
    description = "computed torque (model-based, MB), eqs. (4)-(6), with the controller's own model"
    Options = CtOptions

    def __init__(self, model, config):
        super().__init__(model, config)
        if model.ntask != model.nv:
            raise ConfigError("controller.law", f"ct needs as many task axes as joints ({model.nv}), got "
                                                f"{model.ntask}: a square task Jacobian")

    def linear_form(self, m_hat):
        return super().linear_form(m_hat).replace(m_hat=m_hat)

    @classmethod
    def linear_matrices(cls, form, n, dt):
        """F = M̂ (Kp e + Kd ė): Ĉ and J̇q̇ vanish at rest."""
        m_hat = form.m_hat if form.m_hat is not None else np.eye(n)
        pd = np.hstack([np.diag(form.kp), np.diag(form.kd)])
        return np.zeros((0, 0)), np.zeros((0, 2 * n)), np.zeros((n, 0)), m_hat @ pd

    def compute(self, t, q, qd, ref, memory):
        ev = self.model.evaluate(q, qd, dynamics=True)
        e, ed = task_error(ev, ref)
        u = ref.xdd + self.kd * ed + self.kp * e
        rhs = u - ev.Jdot_qd
        cond = np.linalg.cond(ev.J)
        ill = not cond <= self.config.options.ct_cond_max
        if ill:
            s = np.linalg.svd(ev.J, compute_uv=False)
            damping = (s[0] / self.config.options.ct_cond_max) ** 2
            a = ev.J.T @ np.linalg.solve(ev.J @ ev.J.T + damping * np.eye(len(rhs)), rhs)
        else:
            a = np.linalg.solve(ev.J, rhs)
        tau = ev.H @ a + ev.C
        return LawOutput(tau=tau, force=u, x=ev.x, e=e, ed=ed, k=self.zero_k, ill_conditioned=ill), None
