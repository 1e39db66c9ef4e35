"""Write python/gsvloc/_core.pyi, the type stubs of the native core, from the built module.

    python scripts/gen_stubs.py            # regenerate the checked-in stub
    python scripts/gen_stubs.py --check    # exit 1 if the checked-in stub is not current

The stub is pybind11-stubgen's output for ``gsvloc._core`` (signatures and docstrings
as the bindings declare them), behind a one-line header. tests/test_package.py runs
the check, so a binding change without a regenerated stub fails the tests.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
from pathlib import Path

STUB = Path(__file__).resolve().parents[1] / "python" / "gsvloc" / "_core.pyi"
HEADER = "# Generated from gsvloc._core by pybind11-stubgen: run scripts/gen_stubs.py, do not edit.\n"


def generate() -> str:
    """The stub text for the gsvloc._core that this interpreter imports."""
    with tempfile.TemporaryDirectory() as out:
        subprocess.run([sys.executable, "-m", "pybind11_stubgen", "gsvloc._core", "-o", out,
                        "--numpy-array-wrap-with-annotated"], check=True, capture_output=True, text=True)
        return HEADER + (Path(out) / "gsvloc" / "_core.pyi").read_text()


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--check", action="store_true", help="compare instead of writing")
    args = parser.parse_args(argv)
    text = generate()
    if args.check:
        if not STUB.is_file() or STUB.read_text() != text:
            print(f"{STUB} is not current: run python scripts/gen_stubs.py", file=sys.stderr)
            return 1
        return 0
    STUB.write_text(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
