"""Why the native module gsvloc._core did not load, and what to do about it.

``import gsvloc`` turns the loader's ImportError into one message that names
the cause as the loader reported it (a missing shared library, a library
older than the one the module was built against, a module built for another
Python) and gives the fix for each kind of installation: a wheel, or a source
checkout. Nothing here needs the native module.
"""

from __future__ import annotations

import importlib.machinery
import re
import sys
from pathlib import Path
from typing import Iterable

# "libglog.so.1: cannot open shared object file: No such file or directory"
_MISSING = re.compile(r"([^\s:()'\"]+\.so[^\s:()'\"]*): cannot open shared object file")
# "/lib/x86_64-linux-gnu/libstdc++.so.6: version `GLIBCXX_3.4.32' not found (required by ...)"
_TOO_OLD = re.compile(r"([^\s:()'\"]+\.so[^\s:()'\"]*): version [`'](\S+?)' not found")
# ".../_core.cpython-311-x86_64-linux-gnu.so: undefined symbol: _ZN5ceres..."
_UNDEFINED = re.compile(r"undefined symbol: (\S+)")


def _other_builds(package_dirs: Iterable[str | Path]) -> list[str]:
    """Files of gsvloc._core in the package folders that this Python cannot load (built for another one)."""
    loadable = {"_core" + suffix for suffix in importlib.machinery.EXTENSION_SUFFIXES}
    found = []
    for folder in package_dirs:
        for path in sorted(Path(folder).glob("_core.*")):
            if path.suffix in (".so", ".pyd") and path.name not in loadable:
                found.append(path.name)
    return found


def native_import_message(exc: BaseException, package_dirs: Iterable[str | Path] = ()) -> str:
    """The message of the ImportError that ``import gsvloc`` raises when gsvloc._core does not load.

    Args:
        exc: the loader's ImportError.
        package_dirs: the gsvloc package's folders (its ``__path__``), searched for
            builds of the module for another Python.

    Returns:
        Several lines: the cause named as the loader reported it, the loader's own
        words, and the fixes for a wheel installation and for a source checkout.
    """
    text = str(exc)
    python = f"Python {sys.version_info.major}.{sys.version_info.minor}"
    tag = f"cp{sys.version_info.major}{sys.version_info.minor}"
    if match := _MISSING.search(text):
        cause = (f"the shared library {match.group(1)} that it links is not installed (or not on the "
                 f"loader's path)")
    elif match := _TOO_OLD.search(text):
        cause = (f"the shared library {match.group(1)} is older than the one it was built against "
                 f"(version {match.group(2)} not found)")
    elif match := _UNDEFINED.search(text):
        cause = (f"a shared library it links is another version than the one it was built against "
                 f"(undefined symbol {match.group(1)})")
    elif isinstance(exc, ModuleNotFoundError) or "No module named" in text:
        others = _other_builds(package_dirs)
        cause = "it is not installed beside gsvloc's Python files"
        if others:
            cause = (f"the module installed ({', '.join(others)}) was built for another Python, and this is "
                     f"{python} ({sys.implementation.cache_tag})")
    else:
        cause = "the loader refused it"
    return (
        f"gsvloc's native module gsvloc._core did not load: {cause}.\n"
        f"The loader said: {text}\n"
        f"To fix it:\n"
        f"  - installed from a wheel: install the portable manylinux wheel (dist/gsvloc-*-{tag}-*manylinux*.whl, "
        f"built by `scripts/dev.sh wheel`), which carries its own copies of these libraries: "
        f"`pip install --force-reinstall <that wheel>`. A wheel loads only in the Python it was built for (its "
        f"cpXY tag): reinstall the one built for this {python} ({tag}).\n"
        f"  - from a source checkout: run `scripts/dev.sh`, which installs the Debian packages the build needs "
        f"(third_party_notes.md) and rebuilds the module into the checkout's .venv; `pip install .` rebuilds "
        f"it once those packages are installed."
    )


__all__ = ["native_import_message"]
