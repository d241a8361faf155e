"""The paper's Example 1 cases as ``--set`` overrides of ``mtjsim/scenarios/example1.toml`` (the Fig. 4 MTJ case).

Fig. 2 (ω = 0.05 rad/s) and Fig. 3 (ω = 2 rad/s): TJ with gains twice MTJ's (Kp = 60, Kd = 120)
against MTJ (30, 60). Fig. 4 / Table II (ω = 1 rad/s): TJ (150, 300), MTJ (30, 60), MB case 1 (8, 4)
with the exact model, MB case 2 (30, 60) with every body's mass and inertia +10 %.
"""

from __future__ import annotations

TJ2 = ("controller.law=tj", "controller.kp=[60, 60]", "controller.kd=[120, 120]")
MTJ = ("controller.law=mtj", "controller.kp=[30, 30]", "controller.kd=[60, 60]")

CASES: dict[str, dict[str, tuple[str, ...]]] = {
    "fig2": {"tj": ("trajectory.omega=0.05", *TJ2), "mtj": ("trajectory.omega=0.05", *MTJ)},
    "fig3": {"tj": ("trajectory.omega=2", *TJ2), "mtj": ("trajectory.omega=2", *MTJ)},
    "fig4": {
        "tj": ("trajectory.omega=1", "controller.law=tj", "controller.kp=[150, 150]", "controller.kd=[300, 300]"),
        "mtj": ("trajectory.omega=1", *MTJ),
        "mb1": ("trajectory.omega=1", "controller.law=ct", "controller.kp=[8, 8]", "controller.kd=[4, 4]",
                "controller.model_error=0"),
        "mb2": ("trajectory.omega=1", "controller.law=ct", "controller.kp=[30, 30]", "controller.kd=[60, 60]",
                "controller.model_error=0.1"),
    },
}
