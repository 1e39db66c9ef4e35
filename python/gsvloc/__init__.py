"""gsvloc: localize a car from one smartphone against Street View panoramas.

The geometry and image kernels live in the native module ``gsvloc._core``
(C++: Eigen, Ceres, OpenCV, FLANN, GeographicLib); this package re-exports
them and adds thin Python orchestration on top. Every frame and angle
convention is in docs/conventions.md.
"""

try:
    from gsvloc import _core
except ImportError as exc:  # pragma: no cover - exercised in a subprocess test
    from gsvloc._native import native_import_message

    raise ImportError(native_import_message(exc, __path__)) from exc

from gsvloc._core import (
    BundleInit,
    BundleOptions,
    BundleResult,
    Camera,
    Features,
    GsvlocError,
    KvldOptions,
    KvldPyramid,
    KvldResult,
    LocalBundle,
    MatchIndex,
    Matches,
    MatchOptions,
    PnpOptions,
    PnpResult,
    Scene,
    SiftOptions,
    Triangulation,
    TriangulationOptions,
    backproject,
    build_info,
    ecef_from_geodetic,
    enu_direction_from_pano_pixel,
    enu_from_geodetic,
    enu_from_pano,
    enu_from_virtual_cam,
    estimate_camera_pose,
    extract_features,
    geodetic_from_ecef,
    geodetic_from_enu,
    kvld_filter,
    match_features,
    pano_pixel_from_enu_direction,
    triangulate_from_panoramas,
)

from gsvloc.dataset import Dataset, DatasetWriter  # noqa: E402
from gsvloc.geo import LocalFrame  # noqa: E402
from gsvloc.localize import (  # noqa: E402
    FrameFeatures,
    FrameResult,
    LocalizeOptions,
    Panorama,
    PanoramaUse,
    Prior,
    clear_view_cache,
    extract_frame_features,
    localize_frame,
    localize_frame_variants,
    virtual_cam_angles,
)
from gsvloc.readers import read_arkit_csv, read_arkit_logger, read_comma2k19, read_kitti_poses  # noqa: E402
from gsvloc.store import ImportReport, PanoramaStore, StoredPanorama, import_source  # noqa: E402
from gsvloc import evaluate, headings, ins, plots, protocol, report, vo  # noqa: E402  (gsvloc.vo.relative_motion, gsvloc.ins.InsEkf)
from gsvloc.sequence import SequenceOptions, SequenceResult, localize_sequence  # noqa: E402

__version__ = _core.__version__

__all__ = [
    "BundleInit",
    "BundleOptions",
    "BundleResult",
    "Camera",
    "Dataset",
    "DatasetWriter",
    "Features",
    "FrameFeatures",
    "FrameResult",
    "GsvlocError",
    "ImportReport",
    "KvldOptions",
    "KvldPyramid",
    "KvldResult",
    "LocalBundle",
    "MatchIndex",
    "LocalFrame",
    "LocalizeOptions",
    "Matches",
    "MatchOptions",
    "Panorama",
    "PanoramaStore",
    "PanoramaUse",
    "PnpOptions",
    "PnpResult",
    "Prior",
    "Scene",
    "SiftOptions",
    "SequenceOptions",
    "SequenceResult",
    "StoredPanorama",
    "Triangulation",
    "TriangulationOptions",
    "__version__",
    "backproject",
    "build_info",
    "ecef_from_geodetic",
    "clear_view_cache",
    "enu_direction_from_pano_pixel",
    "enu_from_geodetic",
    "enu_from_pano",
    "enu_from_virtual_cam",
    "estimate_camera_pose",
    "extract_features",
    "extract_frame_features",
    "geodetic_from_ecef",
    "geodetic_from_enu",
    "import_source",
    "kvld_filter",
    "localize_frame",
    "localize_frame_variants",
    "localize_sequence",
    "match_features",
    "pano_pixel_from_enu_direction",
    "read_arkit_csv",
    "read_arkit_logger",
    "read_comma2k19",
    "read_kitti_poses",
    "triangulate_from_panoramas",
    "virtual_cam_angles",
    "evaluate",
    "headings",
    "ins",
    "plots",
    "protocol",
    "report",
    "vo",
]
