"""The mtjsim command line: fmu build, the default demo, exit statuses."""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

from inproc_helpers import assert_tables_consistent
from inproc_helpers import mtjsim as _mtjsim


def mtjsim(*args: str, env_cache: Path | None = None) -> subprocess.CompletedProcess:
    return _mtjsim(*args, env={"MTJSIM_CACHE": str(env_cache)} if env_cache else None, timeout=300, check=False)


def test_fmu_build_prints_the_path(tmp_path):
    proc = mtjsim("fmu", "build", "two_link", "--out", str(tmp_path / "out"))
    assert proc.returncode == 0, proc.stderr
    path = Path(proc.stdout.strip())
    assert path == tmp_path / "out" / "two_link.fmu" and path.is_file()


def test_unknown_model_exits_2_naming_it(tmp_path):
    proc = mtjsim("fmu", "build", "nope", "--out", str(tmp_path))
    assert proc.returncode == 2
    assert "unknown model 'nope'" in proc.stderr and "two_link" in proc.stderr
    assert "Traceback" not in proc.stderr
    assert not any(tmp_path.iterdir())  # nothing half-written


def test_bad_arguments_exit_2():
    proc = mtjsim("fmu", "explode")
    assert proc.returncode == 2 and "invalid choice" in proc.stderr


def test_default_demo_runs(tmp_path):
    proc = mtjsim("demo", "--duration", "1", "--out", str(tmp_path / "demo"), env_cache=tmp_path / "cache")
    assert proc.returncode == 0, proc.stderr
    lines = {line.split()[0]: line for line in proc.stdout.splitlines()[2:6]}
    assert set(lines) == {"tj", "mtj", "mb1", "mb2"}
    assert "unstable" in lines["tj"]  # Table II's TJ gains at a 10 ms hold: reported, not hidden
    assert "bus: udp_multicast ff11:" in proc.stdout or "bus: socketcan vcan0" in proc.stdout  # a real bus
    for law in ("mtj", "mb1", "mb2"):
        summary = json.loads((tmp_path / "demo" / law / "summary.json").read_text())
        assert summary["frames_logged"] > 0 and (tmp_path / "demo" / law / "bus.blf").is_file()
    md = (tmp_path / "demo" / "demo.md").read_text()  # the same table, through the study kit's report writer
    assert_tables_consistent(md)
    rows = json.loads((tmp_path / "demo" / "demo.json").read_text())["rows"]
    assert {row[0].split()[0] for row in rows} == set(lines) and "unstable" in rows[0][0]
