"""Bad input never crashes the host: each case runs in its own interpreter and must return an error."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

PROBE = Path(__file__).with_name("fmu_probe.py")
FMI2_ERROR = 3

CASES = {
    # case: (expected result, a word the logged message must contain)
    "missing_resources": ("NULL", "cannot load model"),
    "broken_model": ("NULL", "cannot load model"),
    "wrong_model": ("NULL", "built for nq=2 nv=2"),
    "not_a_uri": ("NULL", "not a file: URI"),
    "wrong_guid": ("NULL", "GUID mismatch"),
    "model_exchange": ("NULL", "Co-Simulation only"),
    "step_before_init": (FMI2_ERROR, "not allowed in state instantiated"),
    "get_before_init": (FMI2_ERROR, "not allowed in state instantiated"),
    "nan_torque": (FMI2_ERROR, "not finite"),
    "inf_torque": (FMI2_ERROR, "not finite"),
    "unknown_vr_get": (FMI2_ERROR, "unknown value reference 9999"),
    "unknown_vr_set": (FMI2_ERROR, "unknown value reference 9999"),
    "set_output": (FMI2_ERROR, "is an output"),
    "parameter_after_init": (FMI2_ERROR, "fixed parameter"),
    "nonpositive_h": (FMI2_ERROR, "must be > 0"),
    "wrong_time": (FMI2_ERROR, "differs from the FMU's time"),
    "negative_step": (FMI2_ERROR, "invalid step"),
    "nan_step": (FMI2_ERROR, "invalid step"),
    "huge_torque": (FMI2_ERROR, "diverged"),
    "integer_vr": (FMI2_ERROR, "Real variables only"),
    "double_init": (FMI2_ERROR, "not allowed in state stepComplete"),
    "terminate_then_step": (FMI2_ERROR, "not allowed in state terminated"),
    "rejected_set_changes_nothing": (0, "not finite"),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_bad_input_is_an_error_not_a_crash(two_link_fmu, case):
    proc = subprocess.run([sys.executable, str(PROBE), str(two_link_fmu), case], capture_output=True, text=True,
                          timeout=120, check=False)
    assert proc.returncode == 0, f"the host process died (rc={proc.returncode}): {proc.stderr[-2000:]}"
    outcome = json.loads(proc.stdout.strip().splitlines()[-1])
    expected, word = CASES[case]
    assert outcome["result"] == expected, outcome
    assert any(word in m for m in outcome["log"]), outcome["log"]
