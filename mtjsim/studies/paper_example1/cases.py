"""The paper's Example 1 cases as ``--set`` overrides of ``mtjsim/scenarios/example1.toml`` (the Fig. 4 MTJ
case), their names, and the one map of which cases each claim needs.

Fig. 2 (ω = 0.05 rad/s) and Fig. 3 (ω = 2 rad/s): TJ with gains twice MTJ's (Kp = 60, Kd = 120)
against MTJ (30, 60). Fig. 4 / Table II (ω = 1 rad/s): TJ (150, 300), MTJ (30, 60), MB case 1 (8, 4)
with the exact model, MB case 2 (30, 60) with every body's mass and inertia +10 %.
"""

from __future__ import annotations

from mtjsim import scenarios

SCENARIO = scenarios.path("example1")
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
OMEGA = {"fig2": 0.05, "fig3": 2.0, "fig4": 1.0}
PAPER_ENERGY_J = {"tj": 153.0, "mtj": 156.0, "mb1": 153.0, "mb2": 154.0}
LABELS = {"tj": "TJ", "mtj": "MTJ", "mb1": "MB, case 1", "mb2": "MB, case 2"}
NOISE = ("noise.q_std=2e-5", "noise.qd_std=2e-3")  # an encoder of ~18 bits a turn, a velocity from it
CUTOFF_HZ = 10.0
TRACKING = "rms_error_tracking_m"  # the claims' error: RMS |e| over t ≥ readings.TRACK_FROM_S
READINGS = ("sampled", "continuous", "identified")
READING_LABELS = {"sampled": "sampled 10 ms controller", "continuous": "continuous, memory F(t − 10 ms)",
                  "identified": "identified parameters"}


def key(fig: str, law: str) -> str:
    """A case's name: ``fig4/tj``."""
    return f"{fig}/{law}"


def label(case: str) -> str:
    """ "TJ of fig4" for ``fig4/tj``."""
    fig, law = case.split("/")
    return f"{LABELS.get(law, law)} of {fig}"


# Which cases each claim's figure is taken from: the one map (the claims, the "why" of each reading).
CLAIM_CASES: dict[str, tuple[str, ...]] = {
    "fig2": (key("fig2", "tj"), key("fig2", "mtj")),
    "fig3": (key("fig3", "tj"), key("fig3", "mtj")),
    "fig4": (key("fig4", "tj"), key("fig4", "mtj")),
    "fig4_mb2": (key("fig4", "mtj"), key("fig4", "mb2")),
    **{f"energy_{law}": (key("fig4", law),) for law in PAPER_ENERGY_J},
    "fig4_peaks": tuple(key("fig4", law) for law in CASES["fig4"]),
}

