"""The package type-checks: mypy, as configured in pyproject.toml ([tool.mypy]), reports no error."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = pytest.mark.unit

ROOT = Path(__file__).resolve().parents[1]


def test_mypy_reports_no_error():
    # mypy is in the "test" extra; its configuration (files, per-module settings) is pyproject.toml's.
    done = subprocess.run([sys.executable, "-m", "mypy"], cwd=ROOT, capture_output=True, text=True)
    assert done.returncode == 0, f"mypy exited with {done.returncode}:\n{done.stdout}{done.stderr}"
