"""The INS / error-state EKF under its former module name; it lives in :mod:`gsvloc.fusion`.

Every name this module had is re-exported from there, unchanged.
"""

from __future__ import annotations

from gsvloc.fusion import (
    GRAVITY_M_S2,
    MIN_START_SPEED_M_S,
    CleaningReport,
    FusedTrack,
    InsEkf,
    InsOptions,
    InsRunner,
    UpdateReport,
    clean_samples,
    course_from_fixes,
    fuse_imu_gnss,
)
from gsvloc.geometry import enu_from_body, exp_so3, heading_deg_of

_exp = exp_so3  # the former private name

__all__ = ["CleaningReport", "GRAVITY_M_S2", "FusedTrack", "InsEkf", "InsOptions", "InsRunner", "MIN_START_SPEED_M_S",
           "UpdateReport", "clean_samples", "course_from_fixes", "enu_from_body", "fuse_imu_gnss", "heading_deg_of"]
