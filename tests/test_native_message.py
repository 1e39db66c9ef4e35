"""The message of ``import gsvloc`` when the native module does not load: the cause as the loader said, both fixes."""

from __future__ import annotations

import subprocess
import sys

import pytest

from gsvloc._native import native_import_message

pytestmark = [pytest.mark.unit]

TAG = f"cp{sys.version_info.major}{sys.version_info.minor}"


def assert_both_fixes(message: str) -> None:
    wheel, source = (line for line in message.splitlines() if line.lstrip().startswith("- "))
    assert "installed from a wheel" in wheel and "manylinux" in wheel and "scripts/dev.sh wheel" in wheel
    assert "pip install --force-reinstall" in wheel and TAG in wheel  # the wheel for this Python
    assert "source checkout" in source and "`scripts/dev.sh`" in source and "Debian packages" in source
    assert "rebuilds" in source


@pytest.mark.parametrize("loader_said, named", [
    ("libglog.so.1: cannot open shared object file: No such file or directory",
     "the shared library libglog.so.1 that it links is not installed"),
    ("libceres.so.3: cannot open shared object file: No such file or directory",
     "the shared library libceres.so.3 that it links is not installed"),
    ("/lib/x86_64-linux-gnu/libstdc++.so.6: version `GLIBCXX_3.4.32' not found (required by "
     "/venv/lib/python3.11/site-packages/gsvloc/_core.cpython-311-x86_64-linux-gnu.so)",
     "the shared library /lib/x86_64-linux-gnu/libstdc++.so.6 is older than the one it was built against "
     "(version GLIBCXX_3.4.32 not found)"),
    ("/venv/gsvloc/_core.cpython-311-x86_64-linux-gnu.so: undefined symbol: _ZN5ceres6Solver5SolveEv",
     "(undefined symbol _ZN5ceres6Solver5SolveEv)"),
])
def test_the_library_the_loader_named_is_named(loader_said, named):
    message = native_import_message(ImportError(loader_said))
    first = message.splitlines()[0]
    assert first.startswith("gsvloc's native module gsvloc._core did not load: ") and named in first
    assert f"The loader said: {loader_said}" in message
    assert_both_fixes(message)


def test_a_module_built_for_another_python_says_so(tmp_path):
    other = tmp_path / "_core.cpython-39-x86_64-linux-gnu.so"
    other.write_bytes(b"")
    message = native_import_message(ModuleNotFoundError("No module named 'gsvloc._core'"), [tmp_path])
    assert f"({other.name}) was built for another Python" in message.splitlines()[0]
    assert sys.implementation.cache_tag in message.splitlines()[0]
    assert_both_fixes(message)
    # With no module at all it is simply not installed.
    other.unlink()
    message = native_import_message(ModuleNotFoundError("No module named 'gsvloc._core'"), [tmp_path])
    assert "it is not installed beside gsvloc's Python files" in message.splitlines()[0]


def test_import_gsvloc_raises_it_when_a_library_is_missing():
    """The whole path: the loader fails as it does without libglog, and ``import gsvloc`` says so."""
    blocker = (
        "import sys, importlib.abc\n"
        "class Block(importlib.abc.MetaPathFinder):\n"
        "    def find_spec(self, name, path, target=None):\n"
        "        if name == 'gsvloc._core':\n"
        "            raise ImportError('libglog.so.1: cannot open shared object file: No such file or directory')\n"
        "sys.meta_path.insert(0, Block())\n"
        "try:\n"
        "    import gsvloc\n"
        "except ImportError as exc:\n"
        "    print(exc)\n"
        "    sys.exit(3)\n"
    )
    proc = subprocess.run([sys.executable, "-c", blocker], capture_output=True, text=True)
    assert proc.returncode == 3, proc.stderr
    assert "the shared library libglog.so.1 that it links is not installed" in proc.stdout.splitlines()[0]
    assert_both_fixes(proc.stdout)
