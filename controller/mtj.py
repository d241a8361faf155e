"""Modified Transpose-Jacobian control, eq. (16) with the regulating factor of eqs. (14)/(15b).

    F_n = Kp e_n + Kd ė_n + K_n F_{n−1},   Q_n = J_nᵀ F_n                       (mtj_memory = "force")

F is the task-space force, the paper's Q̂ = J⁻ᵀQ of eq. (3b): storing F itself (the project's reading)
is eq. (13)'s h(t) = k Q̂|_{t−Δt} without ever inverting J. K = diag(k_ii) per task axis, by `k_mode`:

- ``exp``    (15b)  k_ii = exp(−(|e_i|/e_max_i + |ė_i|/ė_max_i))
- ``switch`` (14)   k_ii = 1 if |e_i| < e_max_i and |ė_i| < ė_max_i, else 0
- ``one``           k ≡ 1: F is then a running sum of the PD force, a discrete integrator
- ``zero``          k ≡ 0: exactly TJ, eq. (8)
- ``const``         k ≡ ``k_const``: a constant regulating factor (the linear analysis' k, for sweeps
                    that draw stability from simulation over the same k as ``mtjsim analyze``'s maps)

and K = 0 at the first step, as the paper says (the first command is TJ's). ``k_scale`` < 1 multiplies
K (a leaky memory: with ``k_mode = "one"`` a constant k = k_scale, F a leaky sum of the PD force). The other reading,
``mtj_memory = "torque"``, keeps the previous joint command instead and adds it in joint space,

    Q_n = J_nᵀ (Kp e_n + Kd ė_n) + k̄_n Q_{n−1},   k̄_n = Π_i k_ii  (eq. 15a with the L1 norms),

which differs from the force reading only where J changes between ticks. With ``accel_term`` the
bracket gains eq. (12a)'s ë, estimated as (ė_n − ė_{n−1})/Δt (0 at the first step). The memory is the
one the caller hands in: the last evaluation's (sampled), or Δt_n old (``timing.memory_delay``, e.g. the
continuous reading's F(t − Δt_n)); Δt is the law's ``config.dt``, the memory's age.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from bridge.params import param
from controller.errors import ConfigError
from controller.law import ControlLaw, LawOutput, register, task_error

K_MODES = ("exp", "switch", "one", "zero", "const")
MEMORY_MODES = ("force", "torque")


@dataclass(frozen=True)
class MtjOptions:
    k_mode: str = param("exp", "str", choices=K_MODES,
                        doc="MTJ regulating factor: eq. (15b), (14), k ≡ 1, k ≡ 0, k ≡ k_const")
    e_max: list = param([1e3], "floats", size="ntask", low=0.0, low_open=True, unit="m",
                        doc="MTJ threshold on |e| (eq. 15b)")
    edot_max: list = param([1e3], "floats", size="ntask", low=0.0, low_open=True, unit="m/s",
                           doc="MTJ threshold on |ė| (eq. 15b)")
    mtj_memory: str = param("force", "str", choices=MEMORY_MODES,
                            doc="MTJ stored quantity: task force F or joint torque Q")
    accel_term: bool = param(False, "bool", doc="MTJ with eq. (12a)'s finite-difference ë")
    k_const: float = param(1.0, "float", low=0.0, high=2.0, doc="MTJ k of k_mode = const (0: TJ, 1: k_mode = one)")
    k_scale: float = param(1.0, "float", low=0.0, high=1.0,
                           doc="MTJ: the regulating factor times this; below 1 a leaky memory (k_mode = one: "
                               "k ≡ k_scale)")


@dataclass(frozen=True)
class MtjMemory:
    force: np.ndarray  # F_{n−1} (task space)
    tau: np.ndarray  # Q_{n−1} (joint space)
    ed: np.ndarray  # ė_{n−1}, for the acceleration estimate


def regulating_factor(mode: str, e: np.ndarray, ed: np.ndarray, e_max: np.ndarray,
                      edot_max: np.ndarray, k_const: float = 1.0) -> np.ndarray:
    if mode == "exp":
        return np.exp(-(np.abs(e) / e_max + np.abs(ed) / edot_max))
    if mode == "switch":
        return ((np.abs(e) < e_max) & (np.abs(ed) < edot_max)).astype(float)
    if mode == "one":
        return np.ones_like(e)
    if mode == "zero":
        return np.zeros_like(e)
    if mode == "const":
        return np.full_like(e, k_const, dtype=float)
    raise ValueError(f"unknown k_mode {mode!r}; valid: {', '.join(K_MODES)}")


@register
class ModifiedTransposeJacobian(ControlLaw):
    name = "mtj"
    description = "modified transpose Jacobian, eq. (16): TJ plus k times the last task force"
    Options = MtjOptions
    has_regulating_factor = True

    def __init__(self, model, config):
        super().__init__(model, config)
        o = self.config.options
        if o.k_mode not in K_MODES:
            raise ConfigError("controller.k_mode", f"unknown k_mode {o.k_mode!r}; valid: {', '.join(K_MODES)}")
        if o.mtj_memory not in MEMORY_MODES:
            raise ConfigError("controller.mtj_memory",
                              f"unknown mtj_memory {o.mtj_memory!r}; valid: {', '.join(MEMORY_MODES)}")
        n = model.ntask
        self.e_max = np.broadcast_to(np.asarray(o.e_max, dtype=float), (n,))
        self.edot_max = np.broadcast_to(np.asarray(o.edot_max, dtype=float), (n,))
        if np.any(self.e_max <= 0) or np.any(self.edot_max <= 0):
            raise ConfigError("controller.e_max", "e_max and edot_max must be > 0")
        self.k_mode, self.memory_mode, self.accel_term = o.k_mode, o.mtj_memory, o.accel_term
        self.k_const = float(o.k_const)
        self.k_scale = o.k_scale

    def linear_form(self, m_hat):
        """k at e = 0: exp and switch are 1 there (δk multiplies F = 0, so it drops out); zero is 0;
        const is k_const; all times k_scale."""
        k = {"zero": 0.0, "const": self.k_const}.get(self.k_mode, 1.0)
        return super().linear_form(m_hat).replace(k=k * self.k_scale)

    @classmethod
    def linear_matrices(cls, form, n, dt):
        """ξ = [F_{n−1}] (+ [ė_{n−1}] with the acceleration term): F_n = Kp e + Kd ė (+ ë) + k F_{n−1}."""
        pd = np.hstack([np.diag(form.kp), np.diag(form.kd)])
        accel = form.options.accel_term
        if form.k == 0 and not accel:
            return np.zeros((0, 0)), np.zeros((0, 2 * n)), np.zeros((n, 0)), pd
        k = form.k
        dc, cc, ac, bc = pd.copy(), k * np.eye(n), k * np.eye(n), pd.copy()
        if accel:
            ev = np.hstack([np.zeros((n, n)), np.eye(n)])  # picks ė out of w
            dc = dc + ev / dt
            cc = np.hstack([cc, -np.eye(n) / dt])
            ac = np.block([[k * np.eye(n), -np.eye(n) / dt], [np.zeros((n, n)), np.zeros((n, n))]])
            bc = np.vstack([pd + ev / dt, ev])
        return ac, bc, cc, dc

    def compute(self, t, q, qd, ref, memory: MtjMemory | None):
        ev = self.model.evaluate(q, qd)
        e, ed = task_error(ev, ref)
        bracket = self.kp * e + self.kd * ed
        if self.accel_term and memory is not None:
            bracket = bracket + (ed - memory.ed) / self.config.dt
        if memory is None:  # first step: k = 0, the TJ command
            k = self.zero_k
            force, tau = bracket, ev.J.T @ bracket
        else:
            k = regulating_factor(self.k_mode, e, ed, self.e_max, self.edot_max, self.k_const)
            if self.k_scale != 1.0:
                k = self.k_scale * k
            if self.memory_mode == "force":
                force = bracket + k * memory.force
                tau = ev.J.T @ force
            else:
                force = bracket
                tau = ev.J.T @ bracket + np.prod(k) * memory.tau
        out = LawOutput(tau=tau, force=force, x=ev.x, e=e, ed=ed, k=k)
        return out, MtjMemory(force=force, tau=tau, ed=ed)
