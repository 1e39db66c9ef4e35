"""Shared fixtures. Real data is read in place from ../shared/data."""

from __future__ import annotations

from pathlib import Path
from typing import Callable

import core_override  # noqa: F401  (first: it may swap in the sanitizer build of gsvloc._core)
import cv2
import numpy as np
import pytest

from gsvloc.sim.simulate import SimulationOptions, simulate

ROOT = Path(__file__).resolve().parents[1]
SHARED_DATA = ROOT.parent / "shared" / "data"
TAIPEI_PANO = SHARED_DATA / "equirect" / "taipei_street_6656x3328.jpg"


TIERS = ("unit", "bindings", "integration", "realdata", "cli")


def pytest_collection_modifyitems(config, items):
    """Every test belongs to a tier (a module's ``pytestmark``), so that ``-m`` selects whole tiers."""
    untiered = sorted({item.module.__name__ for item in items
                       if not any(item.get_closest_marker(t) for t in TIERS)})
    if untiered:
        raise pytest.UsageError(f"test modules without a tier marker ({', '.join(TIERS)}): {', '.join(untiered)}")


def shared_file(path: Path) -> Path:
    """Return ``path``, failing loudly (never skipping) when the shared data is absent."""
    if not path.is_file():
        pytest.fail(f"shared test data is missing: {path} (lay ../shared beside the repository)")
    return path


@pytest.fixture(scope="session")
def taipei_pano() -> np.ndarray:
    """The real 6656x3328 street panorama, uint8 BGR."""
    image = cv2.imread(str(shared_file(TAIPEI_PANO)), cv2.IMREAD_COLOR)
    assert image is not None and image.shape == (3328, 6656, 3)
    return image


@pytest.fixture(scope="session")
def taipei_small(taipei_pano) -> np.ndarray:
    """The real panorama reduced to 2048x1024 for the many-pose tests."""
    return cv2.resize(taipei_pano, (2048, 1024), interpolation=cv2.INTER_AREA)


@pytest.fixture(scope="session")
def simulated_drive(tmp_path_factory) -> Callable[[SimulationOptions], Path]:
    """``simulated_drive(options)``: the folder of the drive ``options`` simulates, made once per session.

    Modules asking for the same options share one folder: treat it as read-only.
    """
    drives: dict[str, Path] = {}

    def folder(options: SimulationOptions) -> Path:
        key = repr(options)
        if key not in drives:
            out = tmp_path_factory.mktemp("drive") / "drive"
            simulate(out, options, progress=False, photo_dir=SHARED_DATA)
            drives[key] = out
        return drives[key]

    return folder
