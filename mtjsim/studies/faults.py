"""``mtjsim faults SCENARIO``: the fault matrix — each fault of ``faults.*`` at several rates, against the
fault-free run of the same scenario, over the real bus in lockstep (deterministic for the seed).

Each case is one run through :func:`mtjsim.engine.execute.run` with ``--set`` overrides (listed in the report, so
every row reproduces with ``mtjsim run SCENARIO --set …``). For each: the outcome (``completed``,
``completed, safe state`` when the watchdog applied zero torque at some point, ``stopped safely`` when the
run ended early without a step on a stale command — a crashed node —, or ``failed``), the steady-state
error (RMS of |e| over t ≥ metrics.t_settle) and its ratio to the fault-free run, what was injected and
what the nodes detected and counted (rejections by reason, ticks without a command, lost sensor sets,
repeats, reordered sets, watchdog trips, stuck-sensor ticks, bus-off ticks, resends).

The target (issue 13): with 5 % of the command sets dropped at random, MTJ's steady-state error stays
within 2× of the fault-free run. A command set is the command frame(s) of a tick and, with
authentication on classical CAN, its authenticator frame: losing any frame loses the set, so the
per-frame rate that loses 5 % of the sets is 1 − 0.95^(1/frames). The report says whether the target
holds and, where not, why — with the linearised loop's spectral radius with and without one tick of
delay (:mod:`mtjsim.studies.analyze`), since a dropped command is, to the loop, the last command held a tick longer.

Outputs in ``--out`` (default ``out/<scenario>-faults``): ``faults.json`` (every case, its overrides and
figures), ``faults.md``, ``faults.html`` (self-contained) and ``faults.png`` (steady-state error ratio per
case, log scale, with the 2× line); each case's own run folder under ``runs/``.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from mtjsim.engine.errors import RunFailed
from mtjsim.engine.outdir import make_folder
from mtjsim.engine.plan import load_scenario, make_plan
from mtjsim.engine.report import fmt_value, mm, save_figure
from mtjsim.studies.kit import CaseRunner, ClaimsMatrix, Outcome, judge, md_table, write_report

TARGET_SHARE = 0.05  # of the command sets
TARGET_RATIO = 2.0


@dataclass(frozen=True)
class Case:
    name: str  # the fault
    label: str  # the case, for tables
    sets: tuple[str, ...]
    injected: Callable[[dict], int]
    detected: Callable[[dict], int]
    detected_by: str


def _inj(side: str, *kinds: str) -> Callable[[dict], int]:
    return lambda s: sum(s.get("faults_injected", {}).get(side, {}).get(k, 0) for k in kinds)


def _rej(s: dict) -> int:
    return s.get("e2e_rejected", 0) + s.get("auth_rejected", 0)


def cases(frames_per_command_set: int, quick: bool = False) -> list[Case]:
    """The matrix: each fault at a few rates (quick: one)."""
    per_set = 1 - (1 - TARGET_SHARE) ** (1 / frames_per_command_set)
    drop_rates = [0.01, per_set, 0.1] if not quick else [per_set]
    out = []
    for p in drop_rates:
        label = f"{p:.4g}/frame" + (" (5 % of sets)" if p == per_set else "")
        out.append(Case("command_drop", label, (f"faults.command_drop={p:.6g}",), _inj("controller", "drop"),
                        lambda s: s.get("no_command_ticks", 0), "ticks without a command (NO_COMMAND)"))
    for p in ([0.01, 0.05] if not quick else [0.05]):
        out.append(Case("sensor_drop", f"{p:g}/frame", (f"faults.sensor_drop={p:g}",), _inj("plant", "drop"),
                        lambda s: s.get("sensor_sets_lost", 0), "sensor sets lost (plant holds)"))
        out.append(Case("command_corrupt", f"{p:g}/frame", (f"faults.command_corrupt={p:g}",),
                        _inj("controller", "corrupt"), _rej, "frames rejected (CRC, MAC)"))
    out.append(Case("command_duplicate", "0.05/frame", ("faults.command_duplicate=0.05",),
                    _inj("controller", "duplicate"),
                    lambda s: s.get("frames_repeated", 0) - s.get("frames_retransmitted", 0), "repeats"))
    out.append(Case("command_replay", "0.05/frame", ("faults.command_replay=0.05",), _inj("controller", "replay"),
                    _rej, "frames rejected (freshness, E2E counter)"))
    for p in ([0.01, 0.03] if not quick else [0.03]):
        out.append(Case("command_burst", f"{p:g}/tick × 5 ticks",
                        (f"faults.command_burst={p:g}", "faults.burst_ticks=5"),
                        _inj("controller", "burst"), lambda s: s.get("no_command_ticks", 0),
                        "ticks without a command"))
    out.append(Case("command_delay", "0.05/tick, 2 ticks", ("faults.command_delay=0.05", "faults.delay_ticks=2"),
                    _inj("controller", "delay"), _rej, "late sets refused (freshness, E2E)"))
    out.append(Case("sensor_delay", "0.05/tick, 2 ticks", ("faults.sensor_delay=0.05", "faults.delay_ticks=2"),
                    _inj("plant", "delay"), _rej, "late sets refused (freshness, E2E)"))
    out.append(Case("reorder", "0.3/tick both ways", ("faults.command_reorder=0.3", "faults.sensor_reorder=0.3"),
                    lambda s: _inj("controller", "reorder")(s) + _inj("plant", "reorder")(s),
                    lambda s: s.get("reordered_sets_rx", 0), "sets verified out of order"))
    for span in ([20, 100] if not quick else [20]):
        out.append(Case("bus_off controller", f"{span} ticks at t = 3 s",
                        ("faults.bus_off_node=controller", "faults.bus_off_at=300", f"faults.bus_off_ticks={span}"),
                        lambda s, span=span: span, lambda s: s.get("controller_bus_off_ticks", 0),
                        "ticks without the controller (watchdog)"))
    out.append(Case("bus_off plant", "20 ticks at t = 3 s",
                    ("faults.bus_off_node=plant", "faults.bus_off_at=300", "faults.bus_off_ticks=20"),
                    lambda s: 20, lambda s: s.get("sensor_sets_lost", 0), "sensor sets lost"))
    out.append(Case("stuck sensor", "q1 for 50 ticks at t = 3 s",
                    ("faults.stuck_sensor=1", "faults.stuck_at=300", "faults.stuck_ticks=50"),
                    lambda s: 50, lambda s: s.get("stuck_sensor_ticks", 0), "ticks flagged stuck (no command)"))
    if not quick:
        out.append(Case("stuck sensor", "q1 from t = 3 s on", ("faults.stuck_sensor=1", "faults.stuck_at=300"),
                        lambda s: s.get("ticks", 0) - 300, lambda s: s.get("stuck_sensor_ticks", 0),
                        "ticks flagged stuck (no command)"))
    out.append(Case("controller paused", "SIGSTOP 0.5 s at t = 3 s",
                    ("faults.pause_controller_at=300", "faults.pause_s=0.5"), lambda s: 1,
                    lambda s: s.get("lockstep_resends", 0), "plant resends (it waits)"))
    out.append(Case("controller crash", "SIGKILL at t = 3 s", ("faults.kill_controller_at=300",), lambda s: 1,
                    lambda s: int(bool(s.get("partial"))), "run stopped, no stale step"))
    return out


def outcome(result) -> str:
    s = result.summary
    if result.ok:
        return "completed, safe state" if s.get("watchdog_trips", 0) else "completed"
    if "killed" in (result.failure or "") or "crash" in (result.failure or ""):
        return "stopped safely"
    return "failed"


def frames_per_command_set(plan) -> int:
    codec = plan.codec
    auth = codec.auth is not None and not codec.layout.fd
    return len(codec.command_msgs) + (1 if auth else 0)


def study(scenario: str, out: Path, *, overrides=(), quick: bool = False, laws: tuple[str, ...] = (),
          runner: CaseRunner | None = None) -> dict:
    """Runs the matrix for each law (default: the scenario's); writes the report; returns its data
    (``matrix``: the target claim × the laws)."""
    out.mkdir(parents=True, exist_ok=True)
    runner = runner or CaseRunner("mtjsim faults")
    base_sets = list(overrides)
    first = load_scenario(scenario, base_sets)
    laws = laws or (first.controller.law,)
    results: dict = {"scenario": str(scenario), "overrides": base_sets, "laws": {}, "target": {}}
    matrix = ClaimsMatrix()
    for law in laws:
        law_sets = [*base_sets, f"controller.law={law}"] if law != first.controller.law else base_sets
        plan = make_plan(load_scenario(scenario, law_sets))
        fpc = frames_per_command_set(plan)
        matrix_cases = cases(fpc, quick)
        runner.phase(f"{law} fault matrix", 1 + len(matrix_cases))
        rows = []
        base = runner.run(f"{law}: fault-free", plan, out / "runs" / law / "fault-free")
        if not base.ok:
            raise RunFailed(f"the fault-free {law} run failed: {base.failure}")
        ref = base.summary["rms_error_steady_m"]
        rows.append(_row("none", "fault-free", [], base, ref, 0, 0, "–"))
        for i, case in enumerate(matrix_cases):
            sets = [*law_sets, "faults.seed=1", *case.sets]
            where = out / "runs" / law / f"{i:02d}-{case.name.replace(' ', '_')}"
            r = runner.run(f"{law}: {case.name} {case.label}", make_plan(load_scenario(scenario, sets)), where)
            rows.append(_row(case.name, case.label, list(case.sets), r, ref, case.injected(r.summary),
                             case.detected(r.summary), case.detected_by))
        target = next(r for r in rows if r["fault"] == "command_drop" and "5 %" in r["case"])
        claim = _target_claim(target)
        matrix.add(law, [claim], law.upper())
        results["laws"][law] = {"rows": rows, "frames_per_command_set": fpc, "fault_free_steady_m": ref,
                                "delay_analysis": _delay_analysis(scenario, law_sets, out / "analysis" / law)}
        results["target"][law] = {"case": target["case"], "ratio": target["ratio"], "holds": claim.holds,
                                  "verdict": claim.verdict,
                                  "share_of_ticks_without_command": target["no_command_share"]}
    results["claims_matrix"] = matrix.as_dict()
    _plot(results, out / "faults.png")
    write_report(out, "faults", "mtjsim fault matrix", _markdown(results), results)
    results["matrix"] = matrix
    return results


def _target_claim(target: dict):
    """The target on the matrix's row: its ratio, not measurable when the run did not complete."""
    failed = not target["outcome"].startswith("completed") or target["ratio"] is None  # a partial run: no ratio
    reason = {"5 % of the command sets dropped": f"did not complete ({target['failure']})"} if failed else {}
    return judge("command_drop_5pct", f"5 % of the command sets dropped keep the steady-state error within "
                 f"{TARGET_RATIO:g}× of the fault-free run", criterion=f"ratio ≤ {TARGET_RATIO:g}",
                 unit="steady error / fault-free", measured=target["ratio"],
                 holds=None if target["ratio"] is None else target["ratio"] <= TARGET_RATIO,
                 cases=("5 % of the command sets dropped",), incomplete=reason)


def main(args) -> Outcome:
    """``mtjsim faults SCENARIO``."""
    from mtjsim.studies.registry import default_out

    out = make_folder(Path(args.out) if args.out else default_out(args.scenario, "-faults"))
    laws = tuple(x for x in args.laws.split(",") if x) if args.laws else ()
    print(f"Fault matrix of {args.scenario} -> {out}/ (each case's run folder under {out / 'runs'}/ as it "
          "completes) ...", flush=True)
    r = study(args.scenario, out, overrides=args.set, quick=args.quick, laws=laws)
    notes = []
    for law, t in r["target"].items():
        ratio = "-" if t["ratio"] is None else f"{t['ratio']:.3g}x"
        verdict = {"holds": "holds", "does not hold": "does NOT hold"}.get(t["verdict"], t["verdict"])
        notes.append(f"{law}: 5 % of command sets dropped -> steady error {ratio} the fault-free run "
                     f"(target <= 2x: {verdict})")
    return Outcome(matrix=r["matrix"], notes=notes, report=f"{out / 'faults.md'} (and faults.html, faults.json, "
                   "faults.png)")


def _row(fault: str, label: str, sets: list[str], r, ref: float | None, injected: int, detected: int,
         detected_by: str) -> dict:
    s = r.summary
    steady = s.get("rms_error_steady_m")
    ratio = steady / ref if steady is not None and ref else None
    ticks = max(s.get("ticks", 0), 1)
    return {"fault": fault, "case": label, "set": sets, "outcome": outcome(r), "steady_m": steady, "ratio": ratio,
            "max_m": s.get("max_error_m"), "injected": injected, "detected": detected, "detected_by": detected_by,
            "no_command_share": s.get("no_command_ticks", 0) / ticks, "watchdog_trips": s.get("watchdog_trips", 0),
            "e2e_rejected": s.get("e2e_rejected_by_reason", {}), "auth_rejected": s.get("auth_rejected_by_reason", {}),
            "failure": r.failure, "out": str(r.out)}


def _delay_analysis(scenario: str, sets: list[str], where: Path) -> dict:
    """The linearised loop's spectral radius without and with one tick of delay (mtjsim.studies.analyze)."""
    from mtjsim.studies.analyze import analyse

    s = load_scenario(scenario, sets)
    out = {}
    for delay in (False, True):
        try:
            r = analyse(s, where / ("delay" if delay else "no-delay"), delay=delay, check=False)
            out["with_delay" if delay else "without_delay"] = r["spectral_radius"]
        except Exception as exc:  # the analysis is context for the report, never a reason to lose the matrix
            out["error"] = f"{type(exc).__name__}: {exc}"
    return out


def _ratio_text(x: float | None) -> str:
    return fmt_value(x) + ("×" if x is not None else "")


def _markdown(results: dict) -> list[str]:
    lines = ["# Fault matrix", "", f"Scenario `{results['scenario']}`"
             + (f" with `{' '.join(results['overrides'])}`" if results["overrides"] else "")
             + ", lockstep over the bus, `faults.seed = 1`. Each row reproduces with `mtjsim run SCENARIO --set …` "
               "and the row's overrides. Steady = RMS of the task-space error over t ≥ t_settle.", ""]
    for law, data in results["laws"].items():
        t = results["target"][law]
        verdict = {"holds": "holds", "does not hold": "does NOT hold"}.get(t["verdict"], t["verdict"])
        lines += [f"## {law.upper()}", "",
                  f"Target — 5 % of the command sets dropped keep the steady-state error within "
                  f"{TARGET_RATIO:g}× of the fault-free run: **{verdict}** ({_ratio_text(t['ratio'])}; "
                  f"{t['share_of_ticks_without_command']:.1%} of the ticks had no command; a command set is "
                  f"{data['frames_per_command_set']} frame(s)).", ""]
        da = data["delay_analysis"]
        if "without_delay" in da:
            lines += [f"Linearised loop (mtjsim analyze): spectral radius {da['without_delay']:.4f} without delay, "
                      f"{da.get('with_delay', float('nan')):.4f} with one tick of delay "
                      f"({'stable' if da.get('with_delay', 2) < 1 else 'unstable'} with it). A dropped command is, "
                      "to the loop, the previous command held one tick longer: where the loop is unstable with a "
                      "tick of delay, dropped commands drive it away.", ""]
        lines += md_table(["fault", "case", "outcome", "steady / mm", "× fault-free", "max / mm", "injected",
                           "detected", "by"],
                          ([r["fault"], r["case"], r["outcome"], mm(r["steady_m"]), _ratio_text(r["ratio"]),
                            mm(r["max_m"]), r["injected"], r["detected"], r["detected_by"]] for r in data["rows"]))
        bad = [r for r in data["rows"] if r["ratio"] is not None and r["ratio"] > TARGET_RATIO]
        if bad:
            lines += ["", "Beyond 2× of the fault-free run: " + "; ".join(f"{r['fault']} {r['case']} "
                                                                         f"({_ratio_text(r['ratio'])})" for r in bad)]
        lines += [""]
    lines += ["![steady-state error ratio per case](faults.png)", "",
              "Outcomes: *completed* — every tick ran; *completed, safe state* — the watchdog applied zero torque "
              "for a while (bus-off, stuck sensor, bursts longer than timing.watchdog_ticks); *stopped safely* — "
              "a node crashed and the run ended without a step on a stale command; *failed* — anything else."]
    return lines


def _plot(results: dict, path: Path) -> None:
    import matplotlib.pyplot as plt

    laws = list(results["laws"])
    fig, axes = plt.subplots(len(laws), 1, figsize=(10, 4.5 * len(laws)), squeeze=False)
    for ax, law in zip(axes[:, 0], laws, strict=True):
        rows = [r for r in results["laws"][law]["rows"] if r["fault"] != "none"]
        ratios = [r["ratio"] if r["ratio"] is not None and math.isfinite(r["ratio"]) else float("nan") for r in rows]
        colours = ["tab:green" if (x == x and x <= TARGET_RATIO) else "tab:red" for x in ratios]
        ax.bar(range(len(rows)), [x if x == x else 0 for x in ratios], color=colours)
        ax.axhline(TARGET_RATIO, color="k", ls="--", lw=1, label=f"{TARGET_RATIO:g}× fault-free")
        ax.set_yscale("log")
        ax.set_xticks(range(len(rows)), [f"{r['fault']}\n{r['case']}" for r in rows], rotation=70, ha="right",
                      fontsize=7)
        ax.set_ylabel("steady error / fault-free")
        ax.set_title(f"{law.upper()}: steady-state error under each fault (lockstep, seed 1)")
        ax.legend()
    save_figure(fig, path)
