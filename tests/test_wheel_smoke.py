"""tests/wheel_smoke.py, the clean-room check of the portable wheel, run against this build.

The clean room itself (scripts/dev.sh wheel-test) builds and installs the wheel and is too slow for every
run; this keeps its smoke test working with the current API, on the development build.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

import gsvloc

pytestmark = [pytest.mark.integration]

SMOKE = Path(__file__).with_name("wheel_smoke.py")


def run_smoke(tmp_path: Path, *args: str) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "GSVLOC_PHOTO_DIR": "procedural", "MPLBACKEND": "Agg"}
    return subprocess.run([sys.executable, str(SMOKE), "--build", gsvloc.build_info()["build"], *args],
                          cwd=tmp_path, env=env, capture_output=True, text=True, timeout=600)


def test_native_only_check_loads_the_module_without_the_package(tmp_path):
    proc = run_smoke(tmp_path, "--native-only")
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "ok   native module" in proc.stdout
    assert "ok   C++ exception becomes ValueError" in proc.stdout


def test_smoke_test_passes_every_stage_on_procedural_facades(tmp_path):
    proc = run_smoke(tmp_path)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    for stage in ("import gsvloc", "simulated street", "back-projection", "SIFT", "FLANN + K-VLD",
                  "localize_frame (Ceres local bundle)"):
        assert f"ok   {stage}" in proc.stdout, proc.stdout
    assert "FAIL" not in proc.stdout


def test_smoke_test_fails_on_the_other_build_kind(tmp_path):
    other = "portable" if gsvloc.build_info()["build"] == "system" else "system"
    proc = subprocess.run([sys.executable, str(SMOKE), "--native-only", "--build", other],
                          cwd=tmp_path, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 1
    assert "FAIL native module" in proc.stdout
