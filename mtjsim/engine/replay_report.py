"""A replay's report (:mod:`mtjsim.engine.replay`): ``replay.md``, ``replay.json`` and ``replay.png`` in its folder,
staged like a run's (:mod:`mtjsim.engine.outdir`)."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from mtjsim.engine.outdir import staged
from mtjsim.engine.report import fmt_value, md_row, save_figure

if TYPE_CHECKING:
    from mtjsim.engine.replay import ReplayResult


def plot_replay(result: ReplayResult, path: Path) -> str:
    """Recorded vs replayed of the diverging signal (without a divergence: the one with the largest error relative
    to its resolution) over the ticks, and every signal's error in steps of its resolution."""
    import matplotlib.pyplot as plt

    c = result.comparison
    err_steps = c.error / c.resolution
    if result.divergence is not None:
        j = c.names.index(result.divergence.signal)
    else:
        j = int(np.argmax(err_steps.max(axis=0))) if err_steps.size else 0
    ticks = np.arange(len(c.recorded))
    fig, (top, bottom) = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    unit = f" [{c.units[j]}]" if c.units[j] else ""
    top.plot(ticks, c.recorded[:, j], label="recorded", lw=2.0, color="0.6")
    top.plot(ticks, c.replayed[:, j], label="replayed", lw=1.0, color="C0")
    if result.divergence is not None:
        top.axvline(result.divergence.tick, color="C3", ls="--", lw=0.8,
                    label=f"first divergence (tick {result.divergence.tick})")
    top.set_ylabel(f"{c.names[j]}{unit}")
    top.legend(loc="best", fontsize=8)
    top.set_title(f"replay --role {result.role}: {c.names[j]}, recorded vs replayed")
    for k, name in enumerate(c.names):
        bottom.plot(ticks, err_steps[:, k], lw=1.0, label=name)
    bottom.axhline(1.0, color="0.3", ls=":", lw=0.8, label="one resolution step")
    bottom.set_xlabel("tick")
    bottom.set_ylabel("|replayed − recorded| / resolution")
    bottom.legend(loc="best", fontsize=8, ncol=min(len(c.names) + 1, 4))
    fig.tight_layout()
    name = save_figure(fig, path)
    plt.close(fig)
    return name


def replay_markdown(result: ReplayResult, figure: str | None) -> str:
    data, c, div = result.data, result.comparison, result.divergence
    lines = [f"# Replay --role {result.role}", "",
             f"- log: `{result.log}`", f"- scenario: `{result.scenario}`"
             + (f" with {', '.join(f'`--set {o}`' for o in result.overrides)}" if result.overrides else ""),
             f"- ticks: {data['ticks']}",
             f"- verdict: {'within tolerance (exit 0)' if result.ok else 'diverged (exit 1)'}", ""]
    if div is None:
        lines.append("No divergence: every signal within its tolerance at every tick.")
    else:
        lines += ["## First divergence", "", md_row(["tick", "signal", "recorded", "replayed", "error", "tolerance"]),
                  md_row(["---"] * 6),
                  md_row([div.tick, div.signal, "no command" if div.recorded is None else fmt_value(div.recorded, 9),
                          "no command" if div.replayed is None else fmt_value(div.replayed, 9),
                          "-" if div.error is None else fmt_value(div.error, 4), fmt_value(div.tolerance, 4)])]
    lines += ["", "## Per signal", "", md_row(["signal", "unit", "max error", "resolution", "tolerance",
                                                "ticks beyond"]), md_row(["---"] * 6)]
    beyond = c.beyond
    maxes = c.max_error()
    for j, name in enumerate(c.names):
        lines.append(md_row([name, c.units[j] or "-", fmt_value(maxes[name], 4), fmt_value(float(c.resolution[j]), 4),
                             fmt_value(float(c.tolerance[j]), 4), int(beyond[:, j].sum())]))
    if result.frames_identical is not None:
        lines += ["", "Frames: " + ("identical to the recorded ones, byte for byte (E2E and MAC included)."
                                    if result.frames_identical else f"differ from the recorded ones: "
                                                                    f"{result.frames_difference}.")]
    if figure:
        lines += ["", f"![recorded vs replayed, and every signal's error in resolution steps]({figure})"]
    return "\n".join(lines) + "\n"


def write_replay_report(result: ReplayResult, out: Path, *, plots: bool = True) -> None:
    from mtjsim.engine.replay import dumps

    with staged(out) as tmp:
        figure = plot_replay(result, tmp / "replay.png") if plots else None
        (tmp / "replay.json").write_text(dumps(result.data))
        (tmp / "replay.md").write_text(replay_markdown(result, figure))
