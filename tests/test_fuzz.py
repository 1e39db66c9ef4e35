"""Fuzzing the native core: no input crashes it or raises anything but ValueError, TypeError, GsvlocError.

Each entry point of tests/fuzz_native.py runs its cases in a child process, so a
crash fails one test and names the case to replay. The budget is set by the
environment: GSVLOC_FUZZ_CASES cases per entry point (default 200) from seed
GSVLOC_FUZZ_SEED (default 0). A failure prints the command that replays it.
"""

import os
import subprocess
import sys
from pathlib import Path

import pytest

from fuzz_native import ENTRY_POINTS

pytestmark = pytest.mark.bindings

CASES = int(os.environ.get("GSVLOC_FUZZ_CASES", "200"))
SEED = int(os.environ.get("GSVLOC_FUZZ_SEED", "0"))
SCRIPT = Path(__file__).with_name("fuzz_native.py")


@pytest.mark.parametrize("entry_point", sorted(ENTRY_POINTS))
def test_fuzzed_calls_fail_cleanly(entry_point):
    command = [sys.executable, str(SCRIPT), entry_point, str(CASES), str(SEED)]
    run = subprocess.run(command, capture_output=True, text=True, timeout=60 + 2 * CASES)
    lines = run.stdout.splitlines()
    started = [int(line.split()[1]) for line in lines if line.startswith("case ")]
    finished = [line for line in lines if line.startswith("ok ")]
    last = started[-1] if started else 0
    assert run.returncode == 0, (f"{entry_point}: the child died ({run.returncode}) in case {last}; replay it with "
                                 f"python {SCRIPT} {entry_point} {last + 1} {SEED}\n{run.stderr[-3000:]}")
    assert len(finished) == CASES, run.stdout[-2000:]
    unexpected = [line for line in finished if " UNEXPECTED " in line]
    assert not unexpected, "\n".join(unexpected[:10])
