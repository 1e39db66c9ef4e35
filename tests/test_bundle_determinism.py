"""The local bundle is a pure function of its inputs: the same problem solved again gives the same bits.

This is what lets `gsvloc batch` write, in its worker processes, the frames.csv and updates.csv that `gsvloc run`
writes, byte for byte: the street-view fix's covariance enters the filter, which carries any difference in its
last bits into every later row. The problem here is solved again and again in one process with the heap laid out
differently each time (Python buffers held between the solves), as it is from one process to another.
"""

from __future__ import annotations

import numpy as np
import pytest

from gsvloc import _core
from gsvloc import baseline as bl

pytestmark = [pytest.mark.bindings]

SOLVES = 20


def test_the_centre_covariance_does_not_depend_on_the_heap_layout():
    # Noisy pixels: some tracks that the solve uses end as outliers, whose points leave the problem before the
    # covariance is computed.
    synthetic = bl.synthetic_bundle(120, seed=2, pixel_noise_px=3.0)
    rng = np.random.default_rng(0)
    held: list[bytearray] = []
    centres, covariances, removed = set(), set(), []
    for _ in range(SOLVES):
        held.extend(bytearray(int(n)) for n in rng.integers(1, 4000, int(rng.integers(1, 60))))
        bundle = synthetic.problem.local_bundle()
        result = bundle.solve_from(bundle.initialize(), _core.BundleOptions())
        assert result.status == "ok" and result.covariance_ok
        centres.add(np.asarray(result.center_enu).tobytes())
        covariances.add(np.asarray(result.center_covariance).tobytes())
        removed.append(int(np.sum(np.asarray(result.used, bool) & ~np.asarray(result.inlier, bool))))
    assert min(removed) > 0  # the case that matters: points removed before the covariance
    assert len(centres) == 1
    assert len(covariances) == 1, f"{len(covariances)} different covariances in {SOLVES} solves of one problem"
