"""The CAN engine: the plant and the controller as two nodes on a real bus, supervised.

The engine resolves the bus (``auto``: vcan0 if up, else a fresh interface-local udp_multicast group),
writes the DBC and the resolved scenario the nodes run from (``nodes/scenario.json``), and starts the
two nodes as child processes through the node's own entry point (:func:`mtjsim.engine.node.node_main` on
that file), forked from this process when it has one thread (:mod:`mtjsim.engine.fork`), else spawned;
with ``virtual``, python-can's in-process bus, as two threads of this process. The nodes' progress boards
(:mod:`bridge.progress`, files beside their logs) show progress; the engine is not on the bus itself. It
supervises: a node that dies ends the run (in lockstep at once; in realtime the plant is given its
watchdog's time to apply the safe state), a plant whose loop stops running is a hang, Ctrl-C or SIGTERM
stops both, and no child outlives the engine (PR_SET_PDEATHSIG).

The bus log is merged from what each node itself recorded sending and receiving
(:mod:`bridge.framelog`): complete by construction, and checked (``log_complete``). The nodes' tick
logs are joined into the same TickLog the in-process engine produces.
"""

from __future__ import annotations

import contextlib
import ctypes
import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import TextIO

import numpy as np

from bridge import bus as busmod
from bridge import secoc
from bridge.dbc import NodeFault, NodeState
from bridge.framelog import NOT_LOGGED_KINDS, merge, read_records, write_log
from bridge.nodelog import percentiles_us, read_columns, read_figures, stack
from bridge.progress import BoardReader
from bridge.recorder import wire_bits
from bridge.wiretime import TIMELINE, WireModel
from mtjsim.engine.fork import Forked, can_fork, fork_call
from mtjsim.engine.node import node_main
from mtjsim.engine.nodes import run_node
from mtjsim.engine.plan import RunPlan, bus_wire, key_source, load_scenario, make_plan
from mtjsim.engine.results import TickLog

PR_SET_PDEATHSIG = 1
POLL_S = 0.02
STOP_GRACE_S = 15.0  # a node told to stop has this long to write its logs before it is killed (a loaded machine)
NODE_NAMES = {"plant": "plant", "ctrl": "controller"}
NODE_MODULE = "mtjsim.engine.node"  # a spawned node's entry point (python -m)


def _child_setup() -> None:  # runs in the child after the fork (before the exec, when it is spawned)
    os.setpgrp()  # Ctrl-C in the terminal reaches the runner only; it stops the nodes itself
    ctypes.CDLL("libc.so.6", use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGTERM)


class Boards:
    """What the engine knows of the nodes while they run: their progress boards (:mod:`bridge.progress`),
    read every poll. ``tick`` is the plant's ticks done once it runs (−1 before)."""

    def __init__(self, nodes_dir: Path, clock=time.monotonic_ns) -> None:
        self.readers = {name: BoardReader(nodes_dir / f"{name}.progress", clock) for name in ("plant", "controller")}
        self.seen: dict[str, tuple[int, float, NodeState, NodeFault] | None] = dict.fromkeys(self.readers)

    def poll(self) -> None:
        for name, reader in self.readers.items():
            self.seen[name] = reader.read()

    def state(self, name: str) -> NodeState:
        seen = self.seen[name]
        return NodeState.INIT if seen is None else seen[2]

    @property
    def tick(self) -> int:
        seen = self.seen["plant"]
        return -1 if seen is None or seen[2] in (NodeState.INIT, NodeState.READY) else seen[0]

    def plant_silent_s(self) -> float:
        """Seconds since the plant's loop last ran (0 before it made its board)."""
        seen = self.seen["plant"]
        return 0.0 if seen is None else seen[1]

    def close(self) -> None:
        """After the nodes: the boards are gone with the run (they are no result)."""
        for reader in self.readers.values():
            reader.close()
            reader.path.unlink(missing_ok=True)


class Node:
    """A node as a child process, or (virtual bus) as a thread."""

    def __init__(self, name: str, log_dir: Path):
        self.name, self.log_dir = name, log_dir
        self.proc: subprocess.Popen | Forked | None = None
        self.thread: threading.Thread | None = None
        self.result: tuple[str, dict] | None = None
        self.error: BaseException | None = None
        self._stderr: TextIO | None = None

    def start_process(self, scenario_json: Path, plan: RunPlan | None = None) -> None:
        """Runs this node of the resolved scenario as a child process, through the node's entry point
        (:mod:`mtjsim.engine.node`): forked from this one if it can be (no imports to pay for, and `plan`, the
        nodes' plan made once from `scenario_json`, inherited: :mod:`mtjsim.engine.fork`), else spawned as
        ``python -m mtjsim.engine.node ROLE SCENARIO --out DIR``, which makes its plan from the file."""
        self._stderr = stderr = (self.log_dir / f"{self.name}.stderr").open("w")
        if can_fork():
            source = plan if plan is not None else scenario_json
            self.proc = fork_call(lambda: node_main(self.name, source, self.log_dir), stderr.fileno(),
                                  _child_setup)
        else:
            self.proc = subprocess.Popen([sys.executable, "-m", NODE_MODULE, self.name, str(scenario_json),
                                          "--out", str(self.log_dir)], stdout=stderr,
                                         stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, preexec_fn=_child_setup)

    def start_thread(self, target) -> None:
        def body():
            try:
                self.result = target()
            except BaseException as exc:  # reported by the engine, with the node's name
                self.error = exc

        self.thread = threading.Thread(target=body, name=self.name, daemon=True)
        self.thread.start()

    def alive(self) -> bool:
        if self.proc is not None:
            return self.proc.poll() is None
        return self.thread is not None and self.thread.is_alive()

    def exit_status(self) -> str:
        if self.proc is not None:
            rc = self.proc.returncode
            if rc is None:
                return "running"
            if rc < 0:
                return f"killed by {signal.Signals(-rc).name}"
            return f"exit status {rc}"
        if self.error is not None:
            return f"failed: {type(self.error).__name__}: {self.error}"
        return "finished" if not self.alive() else "running"

    def ok(self) -> bool:
        if self.proc is not None:
            return self.proc.returncode == 0
        return self.error is None and self.result is not None and self.result[0] == "done"

    def signal_stop(self) -> None:
        """SIGTERM: the node stops cleanly (its logs written, marked partial), if it is still running."""
        if self.proc is not None and self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)

    def reap(self, deadline: float) -> None:
        """Waits for the node's process to end until `deadline` (time.monotonic), then kills it."""
        if self.proc is None:
            return
        try:
            self.proc.wait(max(deadline - time.monotonic(), 0.0))
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()

    def stderr_tail(self, lines: int = 6) -> str:
        path = self.log_dir / f"{self.name}.stderr"
        if not path.exists():
            return ""
        text = path.read_text(errors="replace").strip().splitlines()
        return " | ".join(text[-lines:])

    def close(self) -> None:
        if self._stderr is not None:
            self._stderr.close()


def node_scenario(plan: RunPlan, config: busmod.BusConfig) -> dict:
    """The resolved scenario the nodes run from: this run's bus, the FMU already built."""
    d = plan.scenario.to_dict()
    d["bus"].update(interface=config.interface, channel=config.channel, port=config.port)
    d["plant"].update(fmu=str(plan.spec.fmu), model=str(plan.spec.mjcf), edits=[])  # both are the edited ones
    return d


def node_plan(path: Path) -> RunPlan:
    """A node's plan from the resolved scenario.json the engine wrote (nothing re-parsed from --set)."""
    return make_plan(load_scenario(path))


def run_can(plan: RunPlan, out: Path, progress=None) -> tuple[TickLog, dict]:
    """Runs the plan over the bus; returns the joined log and the run's figures (with ``failure`` when it
    did not complete)."""
    s = plan.scenario
    codec = plan.codec
    config = busmod.resolve(plan.bus)
    (out / "bus.dbc").write_text(codec.text)
    nodes_dir = out / "nodes"
    nodes_dir.mkdir(parents=True, exist_ok=True)
    scenario_json = nodes_dir / "scenario.json"
    node_s = node_scenario(plan, config)
    key_dir = ephemeral_key(plan, node_s)
    scenario_json.write_text(json.dumps(node_s, indent=2) + "\n")  # the key's path, never the key
    watch = Boards(nodes_dir)
    plant, ctrl = Node("plant", nodes_dir), Node("controller", nodes_dir)
    pause: dict = {}
    failure: str | None = None
    interrupted = False
    wall0 = time.perf_counter()
    try:
        if config.interface == "virtual":
            child = node_plan(scenario_json)
            ctrl.start_thread(lambda: run_node(child, "controller", nodes_dir, config))
            plant.start_thread(lambda: run_node(child, "plant", nodes_dir, config))
        else:
            inherited = node_plan(scenario_json) if can_fork() else None  # made once here, for both forks
            for node in (ctrl, plant):
                node.start_process(scenario_json, inherited)
        failure = _supervise(plan, plant, ctrl, watch, progress, pause)
    except KeyboardInterrupt:
        interrupted = True
        failure = f"interrupted at tick {max(watch.tick, 0)}"
    finally:
        if pause.get("stopped") and ctrl.proc is not None:  # never leave it stopped (SIGTERM waits for SIGCONT)
            with contextlib.suppress(ProcessLookupError):
                os.kill(ctrl.proc.pid, signal.SIGCONT)
        for node in (plant, ctrl):  # both told at once, then given STOP_GRACE_S together to write their logs
            node.signal_stop()
        deadline = time.monotonic() + STOP_GRACE_S
        for node in (plant, ctrl):
            node.reap(deadline)
        for node in (plant, ctrl):
            if node.thread is not None:
                node.thread.join(s.timing.stale_timeout + s.timing.cmd_timeout + 5)
            node.close()
        watch.close()
        if key_dir is not None:
            shutil.rmtree(key_dir, ignore_errors=True)  # the run's key lives as long as the run
    wall = time.perf_counter() - wall0
    log, figures = collect(plan, nodes_dir, out / f"bus.{s.bus.log}", config, wall, ephemeral_key=key_dir is not None)
    if pause.get("at_tick") is not None:
        figures["controller_paused"] = {"at_tick": pause["at_tick"], "s": pause.get("s")}
    figures["interface"] = busmod.describe(config)
    figures["can_log"] = f"bus.{s.bus.log}"
    if failure is None and not (plant.ok() and ctrl.ok()):
        failure = _explain(plant, ctrl, figures.get("plant", {}), figures.get("controller", {}))
    if failure is None and log.rows < s.ticks:
        failure = f"only {log.rows} of {s.ticks} ticks were run"
    if failure:
        figures["failure"] = failure
    if interrupted:
        figures["interrupted"] = True
    return log, figures


def collect(plan: RunPlan, nodes_dir: Path, log_path: Path, config: busmod.BusConfig, wall: float, *,
            ephemeral_key: bool = False) -> tuple[TickLog, dict]:
    """What the engine makes of what the nodes left in `nodes_dir` once they are done: their tick logs joined,
    the bus log merged from their records and written to `log_path`, the bus and security figures."""
    log, figures = _join(plan, nodes_dir)
    figures.update(_bus_figures(plan, figures, log, config, nodes_dir, log_path, wall))
    figures.update(_security_figures(plan, figures, ephemeral_key))
    figures.update(hostile_figures(figures))
    return log, figures


def _by_key(nodes: list[dict], name: str) -> dict:
    total: dict = {}
    for fig in nodes:
        for key, n in fig.get(name, {}).items():
            total[key] = total.get(key, 0) + n
    return total


def hostile_figures(figures: dict) -> dict:
    """What the nodes refused of what the bus brought, over both (bridge.rxguard, bridge.link): malformations by
    reason, frames of a third party on a node's own IDs and, on the streams that carry no MAC, a second sender
    (``under_attack``: frames of the run may be a third party's; with ``--strict`` the run fails)."""
    nodes = [figures[name] for name in ("plant", "controller") if name in figures]
    malformed = _by_key(nodes, "malformed_rx")
    conflicts = _by_key(nodes, "sender_conflicts")
    return {"malformed_rx": malformed, "malformed_rx_total": sum(malformed.values()),
            "foreign_frames": _by_key(nodes, "foreign_frames"), "sender_conflicts": conflicts,
            "under_attack": sum(conflicts.values()) > 0}


def ephemeral_key(plan: RunPlan, node_s: dict) -> Path | None:
    """With authentication on and no key given, a fresh key for this run only, in a private folder (0700,
    the file 0600): its path goes into the nodes' scenario; the folder is removed after the run."""
    s = plan.scenario
    if s.security.auth != "secoc" or key_source(s) is not None:
        return None
    key_dir = Path(tempfile.mkdtemp(prefix="mtjsim-key-"))
    node_s["security"]["key_file"] = str(secoc.new_key_file(key_dir / "run.key", s.security.mac))
    return key_dir


def _security_figures(plan: RunPlan, figures: dict, ephemeral: bool) -> dict:
    """What the summary says of authentication: on or off, how, and every rejection by reason."""
    plant, ctrl = figures.get("plant", {}), figures.get("controller", {})
    described = plant.get("security") or ctrl.get("security") or {"auth": plan.scenario.security.auth}
    if ephemeral and described.get("auth") == "secoc":
        described = {**described, "key": "ephemeral per run"}
    rejected: dict = {}
    for fig in (plant, ctrl):
        for reason, n in fig.get("auth", {}).get("rejected", {}).items():
            rejected[reason] = rejected.get(reason, 0) + n
    return {"security": described, "auth_rejected": sum(rejected.values()), "auth_rejected_by_reason": rejected,
            "auth_verified": plant.get("auth", {}).get("verified", 0) + ctrl.get("auth", {}).get("verified", 0),
            "reordered_sets_rx": sum(f.get("auth", {}).get("reordered_sets", 0) for f in (plant, ctrl))}


def _pause_controller(s, ctrl: Node, watch: Boards, pause: dict) -> None:
    """faults.pause_controller_at: SIGSTOP the controller when the plant reaches that tick, SIGCONT pause_s later."""
    at = s.faults.pause_controller_at
    if at < 0 or ctrl.proc is None or ctrl.proc.poll() is not None:
        return
    now = time.monotonic()
    if "at_tick" not in pause and watch.tick >= at:
        os.kill(ctrl.proc.pid, signal.SIGSTOP)
        pause.update(at_tick=watch.tick, since=now, stopped=True)
    elif pause.get("stopped") and now - pause["since"] >= s.faults.pause_s:
        os.kill(ctrl.proc.pid, signal.SIGCONT)
        pause.update(stopped=False, s=now - pause["since"])


def _supervise(plan: RunPlan, plant: Node, ctrl: Node, watch: Boards, progress, pause: dict) -> str | None:
    s = plan.scenario
    t0 = time.monotonic()
    hang = s.timing.cmd_timeout + 10.0  # the plant resends an unanswered tick at least every 0.5 s
    realtime_grace = s.timing.watchdog_ticks * s.timing.dt + 2.0
    while plant.alive() or ctrl.alive():
        time.sleep(POLL_S)
        watch.poll()
        _pause_controller(s, ctrl, watch, pause)
        now = time.monotonic()
        if progress is not None and watch.tick >= 0:
            progress(watch.tick)
        # each node gives up by itself startup_timeout after it is up; starting (imports) can take long on a
        # busy or emulated machine, so the engine only steps in well after that
        if watch.tick < 0 and now - t0 > 2 * s.timing.startup_timeout + 30.0 and plant.alive() and ctrl.alive():
            return (f"the nodes did not start within {s.timing.startup_timeout:g} s (states: plant "
                    f"{watch.state('plant').name}, controller {watch.state('controller').name})")
        if not ctrl.alive() and plant.alive() and not ctrl.ok():
            if s.timing.mode == "realtime":  # the rig goes on alone: let its watchdog apply the safe state
                _wait(plant, realtime_grace)
            return None  # _explain says what happened, from both nodes' own accounts
        if not plant.alive() and ctrl.alive() and not plant.ok():
            _wait(ctrl, 2.0)
            return None
        if plant.alive() and watch.tick >= 0 and watch.plant_silent_s() > hang:
            return f"plant node hangs: its loop has not run for {hang:g} s, after tick {watch.tick}"
    watch.poll()
    if progress is not None and watch.tick >= 0:
        progress(watch.tick)
    return None


def _wait(node: Node, seconds: float) -> None:
    deadline = time.monotonic() + seconds
    while node.alive() and time.monotonic() < deadline:
        time.sleep(POLL_S)


def _explain(plant: Node, ctrl: Node, plant_fig: dict, ctrl_fig: dict) -> str:
    parts = []
    for node, fig in ((ctrl, ctrl_fig), (plant, plant_fig)):
        ending = fig.get("ending", "no log written")
        if not node.ok():
            tail = node.stderr_tail(3) if node.proc is not None and not fig else ""
            parts.append(f"{node.name} node {node.exit_status()}: {ending}" + (f" ({tail})" if tail else ""))
        else:
            parts.append(f"{node.name}: {ending}")
    return "; ".join(parts)


def _join(plan: RunPlan, nodes_dir: Path) -> tuple[TickLog, dict]:
    """The nodes' logs joined by tick into one TickLog (task columns filled by the caller)."""
    s, spec = plan.scenario, plan.spec
    figures: dict = {}
    ntask = plan.ntask
    log = TickLog(ticks=s.ticks, nq=spec.nq, nv=spec.nv, ntask=ntask, dt=s.timing.dt,
                  timeline=plan.plant_node.wire is not None)
    plant_csv, ctrl_csv = nodes_dir / "plant_ticks.csv", nodes_dir / "controller_ticks.csv"
    for name in ("plant", "controller"):
        node_figures = read_figures(nodes_dir / f"{name}.json")
        if node_figures is not None:
            figures[name] = node_figures
    if not plant_csv.exists():
        return log, figures
    p = read_columns(plant_csv)
    rows = len(p["t"])
    d = log.data
    d["t"][:rows] = p["t"]
    for name, n in (("q", spec.nq), ("qd", spec.nv), ("q_meas", spec.nq), ("qd_meas", spec.nv),
                    ("tau_cmd", spec.nv), ("tau", spec.nv)):
        d[name][:rows] = stack(p, name, n)
    d["cmd_age"][:rows] = p["cmd_age"].astype(int)
    for name in TIMELINE:
        if name in d:
            d[name][:rows] = p[name]
    if ctrl_csv.exists():
        c = read_columns(ctrl_csv)
        k_by_tick = {int(t): i for i, t in enumerate(c["tick"])}
        k = stack(c, "k", ntask) if len(c["tick"]) else np.zeros((0, ntask))  # (no ticks: none looked up)
        for n, tick in enumerate(p["cmd_tick"].astype(int)):
            i = k_by_tick.get(tick)
            if i is not None:
                d["k"][n] = k[i]
    log.rows = rows
    final = figures.get("plant", {}).get("final_qd")
    log.final_qd = None if final is None else np.array(final)
    return log, figures


def modelled_latency(plan: RunPlan, log: TickLog) -> dict:
    """A realtime run's sensor-to-command latency as a wire at ``bus.bitrate`` would give it for the same layout and
    the same values (the frames of each row's readings and command, :class:`bridge.wiretime.WireModel` with
    ``timing.compute``): beside the measured ``latency_us``, what the transport it ran on (no bit time; its own
    scheduling and the nodes' work instead) stands for."""
    s = plan.scenario
    model = WireModel(plan.codec, bus_wire(s), s.timing.compute, s.timing.dt)
    d = log.data
    arrivals = [model.tick(n, d["q_meas"][n], d["qd_meas"][n], d["tau_cmd"][n]).commands for n in range(log.rows)]
    return {**percentiles_us(arrivals), "bitrate": s.bus.bitrate, "compute_us": s.timing.compute * 1e6}


def _bus_figures(plan: RunPlan, figures: dict, log: TickLog, config: busmod.BusConfig, nodes_dir: Path,
                 log_path: Path, wall: float) -> dict:
    s = plan.scenario
    plant, ctrl = figures.get("plant", {}), figures.get("controller", {})
    records = {name: read_records(nodes_dir / f"{name}_frames.bin") for name in ("plant", "controller")}
    merged = merge(records)
    logged = write_log(log_path, merged.frames)
    frames_tx = plant.get("frames_tx", merged.sent_by["plant"]) + ctrl.get("frames_tx", merged.sent_by["controller"])
    not_logged = frames_not_logged(plant, ctrl)
    accounted = merged.sent == frames_tx and all(name in figures for name in ("plant", "controller"))
    complete = accounted and not any(not_logged.values())
    bits = sum(wire_bits(r.arbitration_id, r.data, fd=r.is_fd) for r in merged.frames if r.tx)  # base IDs, as logged
    sim_s = max(log.rows, 1) * s.timing.dt
    rejected: dict = {}
    for fig in (plant, ctrl):
        for reason, n in fig.get("e2e", {}).get("rejected", {}).items():
            rejected[reason] = rejected.get(reason, 0) + n
    out = {
        "frames_tx": frames_tx,
        "frames_rx": plant.get("frames_rx", 0) + ctrl.get("frames_rx", 0),
        "frames_logged": logged,
        "frames_foreign": merged.foreign,
        "log_complete": complete,
        "frames_not_logged": not_logged,
        "frames_not_logged_total": sum(not_logged.values()),
        "foreign_log_max": s.bus.foreign_log_max,
        "e2e_rejected": sum(rejected.values()),
        "e2e_rejected_by_reason": rejected,
        "frames_lost": plant.get("e2e", {}).get("lost", 0) + ctrl.get("e2e", {}).get("lost", 0),
        "frames_repeated": plant.get("repeats_rx", 0) + ctrl.get("repeats_rx", 0),
        "frames_retransmitted": plant.get("retransmitted_tx", 0) + ctrl.get("retransmitted_tx", 0),
        "transport_discarded": plant.get("transport_discarded", 0) + ctrl.get("transport_discarded", 0),
        "lockstep_resends": plant.get("resends", 0),
        "deadline_misses": plant.get("deadline_misses", 0) + ctrl.get("deadline_misses", 0),
        # the traffic the nodes sent at real-time rate: bits per simulated second over the nominal bitrate
        "bus_load": bits / (sim_s * config.bitrate),
        "bus_bits": bits,
        "run_wall_s": wall,
        "wall_s": plant.get("loop_wall_s", wall),
        "timing": {"latency_us": plant.get("latency_us", {}),
                   "plant_tick_lateness_us": plant.get("tick_lateness_us", {}),
                   "controller_wake_lateness_us": ctrl.get("wake_lateness_us", {}),
                   "sample_age_us": ctrl.get("sample_age_us", {}), "controller_compute_us": ctrl.get("compute_us", {}),
                   "controller_skipped_ticks": ctrl.get("skipped_ticks", 0),
                   **({"modelled_latency_us": modelled_latency(plan, log)} if s.timing.mode == "realtime" else {})},
        "watchdog_trips": plant.get("watchdog_trips", 0),
        "late_commands": plant.get("late_commands", 0),
        **({"wire": plant["wire"]} if "wire" in plant else {}),
        "no_command_ticks": plant.get("no_command_ticks", 0),
        "sensor_sets_lost": plant.get("sensor_sets_lost", 0),
        "cmd_clipped_ticks": ctrl.get("cmd_clipped_ticks", 0),
        "sensor_clipped_ticks": plant.get("sensor_clipped_ticks", 0),
        "nonfinite_commands": ctrl.get("nonfinite_commands", 0),
        "nonfinite_first_tick": ctrl.get("nonfinite_first_tick"),
        "nonfinite_since_tick": ctrl.get("nonfinite_since_tick"),
        # the faults of the modelled bus and the rig, and what the nodes detected of them
        "faults_injected": {"plant": plant.get("faults_injected", {}), "controller": ctrl.get("faults_injected", {})},
        "controller_bus_off_ticks": plant.get("controller_bus_off_ticks", 0),
        "stuck_sensor_ticks": ctrl.get("stuck_sensor_ticks", 0),
        "stuck_sensor_detected_at": ctrl.get("stuck_sensor_detected_at"),
        "longest_command_gap_ticks": plant.get("longest_command_gap_ticks", 0),
    }
    if not complete:
        missing = [name for name in ("plant", "controller") if name not in figures]
        if missing:
            reason = (f"{' and '.join(missing)} left no account of what it sent (crashed): its last frames may be "
                      "missing")
        elif not accounted:
            reason = f"the nodes sent {frames_tx} frames, their records hold {merged.sent}"
        else:
            reason = not_logged_reason(not_logged, s.bus.foreign_log_max)
        out["log_incomplete_reason"] = reason
    return out


def frames_not_logged(plant: dict, ctrl: dict) -> dict[str, int]:
    """What is on the bus but not in the log, by kind: third-party frames beyond the nodes' cap (``outside_dbc``:
    on IDs outside the DBC, or extended, remote or error frames; ``unverified``: on the run's IDs, never
    verified), and datagrams the kernel dropped unread at a node's socket (``dropped_by_kernel``: its receive
    buffer full, a flood; a genuine frame among them is in the log from its sender, a third party's is not)."""
    out = dict.fromkeys((*NOT_LOGGED_KINDS, "dropped_by_kernel"), 0)
    for fig in (plant, ctrl):
        for kind, n in fig.get("frame_records", {}).get("not_logged", {}).items():
            out[kind] = out.get(kind, 0) + n
        out["dropped_by_kernel"] += fig.get("kernel_dropped_rx") or 0
    return out


def not_logged_reason(not_logged: dict[str, int], cap: int) -> str:
    words = {"outside_dbc": "third-party frames on IDs outside the DBC", "unverified":
             "frames on the run's IDs that never verified", "dropped_by_kernel": "datagrams the nodes' sockets "
             "dropped unread (their receive buffers full)"}
    parts = [f"{n} {words.get(kind, kind)}" for kind, n in not_logged.items() if n]
    capped = not_logged.get("outside_dbc") or not_logged.get("unverified")
    beyond = f" (beyond bus.foreign_log_max = {cap} a node)" if capped else ""
    return "not logged: " + ", ".join(parts) + beyond

