"""A new user's first hour, through the installed console script: mistakes get exit 2 naming the path or
key and what to do, output folders hold one run whole, help and docs say what is there."""

from __future__ import annotations

import json
import re
import subprocess
import threading
import time
from pathlib import Path

import pytest
from inproc_helpers import MTJSIM, assert_tables_consistent, mtjsim, user_env

from bridge.bus import interface_up
from mtjsim.engine.scenario import keys_markdown, schema

FAST = ["--set", "engine=inproc", "--set", "timing.duration=0.5"]


def _exit2(proc: subprocess.CompletedProcess, *words: str) -> None:
    assert proc.returncode == 2, (proc.returncode, proc.stderr)
    assert "Traceback" not in proc.stderr and "internal error" not in proc.stderr, proc.stderr
    for w in words:
        assert w in proc.stderr, (w, proc.stderr)


def test_a_network_interface_named_as_the_bus_is_explained(tmp_path):
    _exit2(mtjsim("run", "example1", "--set", "bus.interface=vcan0", "--out", str(tmp_path / "o")),
           "bus.interface", "vcan0 is a network interface: use bus.interface=socketcan with bus.channel=vcan0")
    _exit2(mtjsim("run", "example1", "--set", "bus.interface=nope", "--out", str(tmp_path / "o")),
           "unknown interface 'nope'", "udp_multicast")
    assert not (tmp_path / "o").exists()


@pytest.mark.skipif(interface_up("vcan0"), reason="this machine has vcan0")
def test_socketcan_without_vcan0_says_how_to_create_it(tmp_path):
    _exit2(mtjsim("run", "example1", "--set", "bus.interface=socketcan", "--out", str(tmp_path / "o")),
           "no network interface 'vcan0'", "ip link add vcan0 type vcan")


@pytest.mark.parametrize("command", [["run", "example1", *FAST], ["fmu", "build", "two_link"],
                                     ["analyze", "example1", "--no-check"]])
def test_out_below_a_file_or_unwritable(tmp_path, command):
    afile = tmp_path / "a_file"
    afile.write_text("mine\n")
    _exit2(mtjsim(*command, "--out", str(afile / "sub")), str(afile), "is a file, not a folder")
    assert afile.read_text() == "mine\n"
    _exit2(mtjsim(*command, "--out", "/proc/mtjsim-test"), "/proc/mtjsim-test", "cannot create it")


def test_dbc_out_creates_its_folder(tmp_path):
    target = tmp_path / "new" / "dir" / "bus.dbc"
    proc = mtjsim("dbc", "two_link", "--out", str(target))
    assert proc.returncode == 0, proc.stderr
    assert target.read_text().startswith('VERSION "mtjsim"')
    _exit2(mtjsim("dbc", "two_link", "--out", str(tmp_path)), "is a folder")


def test_an_existing_folder_of_other_files_is_not_replaced(tmp_path):
    (tmp_path / "notes.txt").write_text("keep me\n")
    _exit2(mtjsim("run", "example1", *FAST, "--out", str(tmp_path)), "not an mtjsim output folder")
    assert (tmp_path / "notes.txt").read_text() == "keep me\n"


def test_a_reused_folder_holds_one_run_whole(tmp_path):
    out = tmp_path / "run"
    assert mtjsim("run", "example1", "--set", "bus.interface=udp_multicast", "--set", "timing.duration=0.3",
                  "--out", str(out)).returncode == 0
    assert (out / "bus.blf").exists() and (out / "nodes").is_dir()
    assert mtjsim("run", "example1", *FAST, "--out", str(out)).returncode == 0
    names = {p.name for p in out.iterdir()}
    assert "bus.blf" not in names and "nodes" not in names and "bus.dbc" not in names
    assert json.loads((out / "summary.json").read_text())["engine"] == "inproc"
    assert not list(tmp_path.glob(".mtjsim-staging-*"))  # nothing left beside it


def test_two_runs_into_one_folder_at_once(tmp_path):
    out = tmp_path / "same"
    procs = [subprocess.Popen([*MTJSIM, "run", "example1", "--set", "bus.interface=udp_multicast",
                               "--set", f"timing.duration={d}", "--out", str(out)], env=user_env(),
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True) for d in (0.5, 0.7)]
    for p in procs:
        _, err = p.communicate(timeout=300)
        assert p.returncode == 0, err
    summary = json.loads((out / "summary.json").read_text())
    rows = (out / "ticks.csv").read_text().splitlines()
    assert summary["ticks"] in (50, 70) and len(rows) == summary["ticks"] + 1  # one run, whole
    assert (out / "nodes" / "plant_ticks.csv").read_text().count("\n") == summary["ticks"] + 1
    assert not list(tmp_path.glob(".mtjsim-staging-*"))


def test_version_help_and_the_keys():
    proc = mtjsim("--version")
    assert proc.returncode == 0 and re.match(r"mtjsim \d+\.\d+", proc.stdout)
    help_text = mtjsim("run", "--help").stdout
    for row in schema():
        assert row["key"] in help_text, row["key"]
    assert "udp_multicast" in help_text and "socketcan" in help_text
    for command in ("run", "analyze", "plant", "controller", "dbc"):
        text = mtjsim(command, "--help").stdout
        assert re.search(r"--set KEY=VALUE\s+override a scenario key", text), command
    assert "Fig. 4" in mtjsim("--help").stdout  # demo says what it is
    readme = (Path(__file__).resolve().parents[1] / "mtjsim" / "scenarios" / "README.md").read_text()
    generated = readme.split("<!-- keys:begin -->\n", 1)[1].split("<!-- keys:end -->", 1)[0]
    assert generated == keys_markdown(), "mtjsim/scenarios/README.md's keys: regenerate with mtjsim scenarios --keys"


def test_a_tick_that_does_not_divide_the_duration_is_warned_about(tmp_path):
    proc = mtjsim("run", "example1", "--set", "engine=inproc", "--set", "timing.dt=5", "--out", str(tmp_path / "o"))
    assert proc.returncode == 0, proc.stderr
    assert "warning: timing.dt = 5 s is a very slow controller" in proc.stderr
    proc = mtjsim("run", "example1", "--set", "engine=inproc", "--set", "timing.duration=0.105",
                  "--out", str(tmp_path / "p"))
    assert "is not a whole number of ticks" in proc.stderr


def test_every_ticks_column_has_a_unit(tmp_path):
    assert mtjsim("run", "example1", *FAST, "--out", str(tmp_path)).returncode == 0
    header = (tmp_path / "ticks.csv").read_text().splitlines()[0].split(",")
    units = json.loads((tmp_path / "ticks.units.json").read_text())
    assert list(units) == header and units["q[1]"] == "rad" and units["tau[1]"] == "N.m" and units["t"] == "s"


def test_reports_read_right(tmp_path):
    assert mtjsim("run", "example1", *FAST, "--out", str(tmp_path / "run")).returncode == 0
    report = (tmp_path / "run" / "report.md").read_text()
    assert_tables_consistent(report)
    assert "{'" not in report and "['" not in report  # no raw Python values
    assert mtjsim("analyze", "example1", "--set", "controller.law=tj", "--set", "controller.kp=[60,60]",
                  "--set", "controller.kd=[120,120]", "--out", str(tmp_path / "an")).returncode == 0
    analysis = (tmp_path / "an" / "analysis.md").read_text()
    assert_tables_consistent(analysis)
    assert "['" not in analysis and "–°" not in analysis


def test_analyze_with_delay_compares_like_with_like(tmp_path):
    proc = mtjsim("analyze", "example1", "--delay", "--out", str(tmp_path))
    assert proc.returncode == 0, proc.stderr
    r = json.loads((tmp_path / "analysis.json").read_text())
    assert r["delay_ticks"] == 1 and r["checks"]["perturbation"]["within_10_percent"], r["checks"]
    assert "disagree" not in proc.stderr


def test_nodes_by_hand_say_when_they_start_and_end_and_two_pairs_are_named(tmp_path):
    key = tmp_path / "pair.key"
    assert mtjsim("key", str(key)).returncode == 0  # nodes started by hand share a key (authentication on)
    group = ["--set", "bus.interface=udp_multicast", "--set", "bus.channel=ff11::4d54:4a53:fe:1",
             "--set", "bus.port=47311", "--set", "timing.duration=0.5", "--set", "timing.startup_timeout=20",
             "--set", f"security.key_file={key}"]
    ctrl = subprocess.Popen([*MTJSIM, "controller", "example1", *group], env=user_env(), stderr=subprocess.PIPE,
                            text=True)
    plant = subprocess.run([*MTJSIM, "plant", "example1", *group], env=user_env(), capture_output=True, text=True,
                           timeout=120)
    _, ctrl_err = ctrl.communicate(timeout=60)
    assert plant.returncode == 0 and ctrl.returncode == 0, (plant.stderr, ctrl_err)
    assert "waiting for the controller" in plant.stderr and "mtjsim plant: done, 50 ticks" in plant.stderr
    assert "mtjsim controller: done" in ctrl_err
    # two controllers on one group: each names the other instead of ending in a watchdog
    twins = [subprocess.Popen([*MTJSIM, "controller", "example1", *group], env=user_env(), stderr=subprocess.PIPE,
                              text=True) for _ in range(2)]
    errors = []

    def collect(p):
        errors.append(p.communicate(timeout=60)[1])

    threads = [threading.Thread(target=collect, args=(p,)) for p in twins]
    for t in threads:
        t.start()
        time.sleep(0.2)
    for t in threads:
        t.join()
    assert all(p.returncode == 1 for p in twins), errors
    assert all("another controller is on this bus" in e for e in errors), errors
