"""The co-simulation over CAN: the plant and the controller as two nodes on a real bus, supervised.

The runner resolves the bus (``auto``: vcan0 if up, else a fresh interface-local udp_multicast group),
writes the DBC, starts recording every frame on the bus, and starts the two nodes as child processes
(``mtjsim plant …`` and ``mtjsim controller …``; with ``virtual``, python-can's in-process bus, as
two threads of this process). It waits for both heartbeats, shows progress from the SYNC frames, and
supervises: a node that dies or hangs ends the run (the other is given the time its own watchdog or
stale-sensor timeout needs, then stopped), Ctrl-C stops both, and no child outlives the runner
(PR_SET_PDEATHSIG). The nodes' logs are joined into the same TickLog the in-process loop produces.
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import can
import numpy as np

from bridge import bus as busmod
from bridge.dbc import ID_CTRL_STATUS, ID_PLANT_STATUS, ID_SYNC, STATES
from bridge.link import Link
from bridge.nodelog import read_columns, read_figures, stack
from bridge.recorder import Recorder, log_figures
from controller.node import run_controller_node
from cosim import assembly
from cosim.results import TickLog
from cosim.scenario import Scenario
from plant_fmu.node import run_plant_node

PR_SET_PDEATHSIG = 1
RECORDER_NICE = 10
POLL_S = 0.02


def _child_setup() -> None:  # runs in the child between fork and exec
    os.setpgrp()  # Ctrl-C in the terminal reaches the runner only; it stops the nodes itself
    ctypes.CDLL("libc.so.6", use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGTERM)


class BusWatch:
    """What the runner learns from the bus: the newest SYNC tick and each node's last heartbeat state."""

    def __init__(self) -> None:
        self.tick = -1
        self.tick_time = time.monotonic()
        self.states = {"plant": "INIT", "ctrl": "INIT"}

    def __call__(self, msg: can.Message) -> None:
        data = bytes(msg.data)
        if msg.arbitration_id == ID_SYNC and len(data) >= 6:
            self.tick = int.from_bytes(data[2:6], "little")
            self.tick_time = time.monotonic()
        elif msg.arbitration_id in (ID_PLANT_STATUS, ID_CTRL_STATUS) and len(data) >= 3:
            node = "plant" if msg.arbitration_id == ID_PLANT_STATUS else "ctrl"
            self.states[node] = STATES.get(data[2] & 0x0F, "INIT")


class Node:
    """A node as a child process, or (virtual bus) as a thread."""

    def __init__(self, name: str, log_dir: Path):
        self.name, self.log_dir = name, log_dir
        self.proc: subprocess.Popen | None = None
        self.thread: threading.Thread | None = None
        self.result: tuple[str, dict] | None = None
        self.error: BaseException | None = None

    def start_process(self, argv: list[str]) -> None:
        self.log_dir.mkdir(parents=True, exist_ok=True)
        self._stderr = (self.log_dir / f"{self.name}.stderr").open("w")
        self.proc = subprocess.Popen(argv, stdout=self._stderr, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                     preexec_fn=_child_setup)

    def start_thread(self, target) -> None:
        def body():
            try:
                self.result = target()
            except BaseException as exc:  # reported by the runner, with the node's name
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

    def stop(self, grace: float = 5.0) -> None:
        if self.proc is None or self.proc.poll() is not None:
            return
        self.proc.send_signal(signal.SIGTERM)
        try:
            self.proc.wait(grace)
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
        if hasattr(self, "_stderr"):
            self._stderr.close()


def _node_argv(role: str, s: Scenario, bus: busmod.BusConfig, node_dir: Path, fmu: Path | None) -> list[str]:
    argv = [sys.executable, "-m", "cosim.cli", role, s.source]
    for text in s.overrides:
        argv += ["--set", text]
    argv += ["--set", f"bus.interface={bus.interface}", "--set", f'bus.channel="{bus.channel}"',
             "--set", f"bus.port={bus.port}", "--node-out", str(node_dir)]
    if fmu is not None:
        argv += ["--fmu", str(fmu)]
    return argv


def _lower_priority(notifier: can.Notifier) -> None:
    """The recorder only listens: on a machine with few cores, let the two nodes go first (it reads
    from a socket buffer, so it loses nothing by waiting)."""
    for thread in getattr(notifier, "_readers", []):
        tid = getattr(thread, "native_id", None)
        if tid:
            with contextlib.suppress(OSError):
                os.setpriority(os.PRIO_PROCESS, tid, RECORDER_NICE)


def run_cosim(s: Scenario, spec: assembly.PlantSpec, out: Path, progress=None) -> tuple[TickLog, dict]:
    """Runs the scenario over the bus; returns the joined log and the run's figures (with ``failure``
    when it did not complete)."""
    codec = assembly.codec(s, spec)
    config = busmod.resolve(assembly.bus_config(s))
    dbc_path = out / "bus.dbc"
    dbc_path.write_text(codec.text)
    nodes_dir = out / "nodes"
    nodes_dir.mkdir(parents=True, exist_ok=True)
    log_path = out / f"bus.{s.bus.log}"
    watch = BusWatch()
    record_bus = busmod.open_bus(config)
    recorder = Recorder(log_path)
    recorder.callbacks.append(watch)
    notifier = can.Notifier(record_bus, [recorder], timeout=0.05)
    _lower_priority(notifier)
    plant = Node("plant", nodes_dir)
    ctrl = Node("controller", nodes_dir)
    failure: str | None = None
    links: list[Link] = []
    wall0 = time.perf_counter()
    try:
        if config.interface == "virtual":
            law, trajectory = assembly.make_controller(s, spec)
            plant_link = Link(busmod.open_bus(config, codec.ctrl_ids), codec, codec.ctrl_ids,
                              assembly.frame_faults(s, "plant"))
            ctrl_link = Link(busmod.open_bus(config, codec.plant_ids), codec, codec.plant_ids,
                             assembly.frame_faults(s, "controller"))
            links += [plant_link, ctrl_link]
            plant.start_thread(lambda: run_plant_node(assembly.plant_node_config(s, spec, nodes_dir), codec,
                                                      plant_link))
            ctrl.start_thread(lambda: run_controller_node(assembly.controller_node_config(s, nodes_dir), codec,
                                                          ctrl_link, law, trajectory))
        else:
            ctrl.start_process(_node_argv("controller", s, config, nodes_dir, None))
            plant.start_process(_node_argv("plant", s, config, nodes_dir, spec.fmu))
        failure = _supervise(s, plant, ctrl, watch, progress)
    except KeyboardInterrupt:
        failure = f"interrupted at tick {max(watch.tick, 0)}"
    finally:
        for node in (plant, ctrl):
            node.stop()
        for node in (plant, ctrl):
            if node.thread is not None:
                node.thread.join(s.timing.stale_timeout + s.timing.cmd_timeout * s.timing.watchdog_ticks + 5)
            node.close()
        for link in links:
            link.bus.shutdown()
        time.sleep(0.05)  # the last frames reach the recorder
        notifier.stop()
        recorder.stop()
        record_bus.shutdown()
    wall = time.perf_counter() - wall0
    log, figures = _join(s, spec, nodes_dir)
    figures.update(_bus_figures(s, recorder, figures, log, config, wall))
    figures["interface"] = busmod.describe(config)
    figures["can_log"] = log_path.name
    plant_fig, ctrl_fig = figures.get("plant", {}), figures.get("controller", {})
    if failure is None and not (plant.ok() and ctrl.ok()):
        failure = _explain(plant, ctrl, plant_fig, ctrl_fig)
    if failure is None and log.rows < s.ticks:
        failure = f"only {log.rows} of {s.ticks} ticks were run"
    if failure:
        figures["failure"] = failure
    return log, figures


def _supervise(s: Scenario, plant: Node, ctrl: Node, watch: BusWatch, progress) -> str | None:
    t0 = time.monotonic()
    started = False
    hang = max(5.0, 3 * s.timing.cmd_timeout * s.timing.watchdog_ticks)
    while plant.alive() or ctrl.alive():
        time.sleep(POLL_S)
        now = time.monotonic()
        if not started:
            if watch.tick >= 0:
                started = True
            elif not plant.alive() or not ctrl.alive():
                dead = plant if not plant.alive() else ctrl
                return f"{dead.name} node ended before the run started ({dead.exit_status()}): {dead.stderr_tail()}"
            elif now - t0 > s.timing.startup_timeout:
                return (f"the nodes did not start within {s.timing.startup_timeout:g} s "
                        f"(heartbeats: plant {watch.states['plant']}, controller {watch.states['ctrl']})")
            continue
        if progress is not None and watch.tick >= 0:
            progress(watch.tick + 1)
        for dead, other, grace in ((ctrl, plant, s.timing.cmd_timeout * s.timing.watchdog_ticks + 2.0),
                                   (plant, ctrl, s.timing.stale_timeout + 2.0)):
            if not dead.alive() and other.alive() and not dead.ok():
                # the other node should notice by itself (watchdog / stale sensors): give it that time
                deadline = now + grace
                while other.alive() and time.monotonic() < deadline:
                    time.sleep(POLL_S)
                return None  # _explain says what happened, from both nodes' own accounts
        if plant.alive() and now - watch.tick_time > hang:
            return f"plant node hangs: no SYNC frame for {hang:g} s after tick {watch.tick}"
    if progress is not None and watch.tick >= 0:
        progress(watch.tick + 1)
    return None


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


def _join(s: Scenario, spec: assembly.PlantSpec, nodes_dir: Path) -> tuple[TickLog, dict]:
    """The nodes' logs joined by tick into one TickLog (task columns filled by the caller)."""
    figures: dict = {}
    ntask = len(s.controller.task_axes)
    log = TickLog(ticks=s.ticks, nq=spec.nq, nv=spec.nv, ntask=ntask, dt=s.timing.dt)
    plant_csv, ctrl_csv = nodes_dir / "plant_ticks.csv", nodes_dir / "controller_ticks.csv"
    for name, path in (("plant", nodes_dir / "plant.json"), ("controller", nodes_dir / "controller.json")):
        if path.exists():
            figures[name] = read_figures(path)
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
    if ctrl_csv.exists():
        c = read_columns(ctrl_csv)
        k_by_tick = {int(t): i for i, t in enumerate(c["tick"])}
        k = stack(c, "k", ntask) if len(c["tick"]) else None
        for n, tick in enumerate(p["cmd_tick"].astype(int)):
            i = k_by_tick.get(tick)
            if i is not None:
                d["k"][n] = k[i]
    log.rows = rows
    final = figures.get("plant", {}).get("final_qd")
    log.final_qd = None if final is None else np.array(final)
    return log, figures


def _bus_figures(s: Scenario, recorder: Recorder, figures: dict, log: TickLog, config: busmod.BusConfig,
                 wall: float) -> dict:
    plant, ctrl = figures.get("plant", {}), figures.get("controller", {})
    logged, bits = log_figures(recorder.path)
    sim_s = max(log.rows, 1) * s.timing.dt
    rejected = {}
    for fig in (plant, ctrl):
        for reason, n in fig.get("e2e", {}).get("rejected", {}).items():
            rejected[reason] = rejected.get(reason, 0) + n
    return {
        "frames_tx": plant.get("frames_tx", 0) + ctrl.get("frames_tx", 0),
        "frames_rx": plant.get("frames_rx", 0) + ctrl.get("frames_rx", 0),
        "frames_logged": logged,  # read back from the log file
        "frames_recorded": recorder.frames,  # seen by the recorder while running
        "e2e_rejected": sum(rejected.values()),
        "e2e_rejected_by_reason": rejected,
        "frames_lost": plant.get("e2e", {}).get("lost", 0) + ctrl.get("e2e", {}).get("lost", 0),
        "deadline_misses": plant.get("deadline_misses", 0) + ctrl.get("deadline_misses", 0),
        # the traffic at real-time rate: bits per simulated second over the nominal bitrate
        "bus_load": bits / (sim_s * config.bitrate),
        "bus_bits": bits,
        "run_wall_s": wall,
        "wall_s": plant.get("loop_wall_s", wall),
        "timing": {"latency_us": plant.get("latency_us", {}),
                   "plant_tick_lateness_us": plant.get("tick_lateness_us", {}),
                   "controller_wake_lateness_us": ctrl.get("wake_lateness_us", {}),
                   "sample_age_us": ctrl.get("sample_age_us", {}), "controller_compute_us": ctrl.get("compute_us", {}),
                   "controller_skipped_ticks": ctrl.get("skipped_ticks", 0)},
        "watchdog_trips": plant.get("watchdog_trips", 0),
        "cmd_clipped_ticks": ctrl.get("cmd_clipped_ticks", 0),
        "sensor_clipped_ticks": plant.get("sensor_clipped_ticks", 0),
    }
