"""Load ``gsvloc._core`` from the file in GSVLOC_CORE_OVERRIDE, when set (``scripts/dev.sh sanitize``).

Imported before gsvloc by tests/conftest.py and by the fuzzer's child processes,
so that the whole package then uses the sanitizer build of the native core.
"""

import importlib.util
import os
import sys


def load() -> None:
    path = os.environ.get("GSVLOC_CORE_OVERRIDE")
    if not path or "gsvloc._core" in sys.modules:
        return
    spec = importlib.util.spec_from_file_location("gsvloc._core", path)
    if spec is None or spec.loader is None:
        raise ImportError(f"GSVLOC_CORE_OVERRIDE: cannot load {path!r}")
    module = importlib.util.module_from_spec(spec)
    sys.modules["gsvloc._core"] = module
    spec.loader.exec_module(module)


load()
