# Generated from gsvloc._core by pybind11-stubgen: run scripts/gen_stubs.py, do not edit.
"""
gsvloc native core (C++): back-projection and geometry.
"""
from __future__ import annotations
import numpy
import numpy.typing
import typing
__all__: list[str] = ['BundleInit', 'BundleOptions', 'BundleResult', 'Camera', 'Features', 'GsvlocError', 'KvldOptions', 'KvldPyramid', 'KvldResult', 'LocalBundle', 'Matches', 'PnpResult', 'Scene', 'Triangulation', 'backproject', 'build_info', 'enu_direction_from_pano_pixel', 'enu_from_pano', 'enu_from_virtual_cam', 'estimate_camera_pose', 'extract_features', 'kvld_filter', 'match_features', 'pano_pixel_from_enu_direction', 'triangulate_from_panoramas']
class GsvlocError(RuntimeError):
    pass
class Camera:
    """
    Pinhole camera intrinsics (no distortion).
    
    Convention:
        OpenCV pinhole: camera x right, y down, z forward. Pixel centres are at
        integer coordinates; pixel (x, y) has the ray
        ((x - cx) / fx, (y - cy) / fy, 1). fx, fy, cx, cy in pixels; width and
        height in pixels. Instances are immutable.
    
    Args:
        fx, fy: focal lengths in pixels, > 0.
        cx, cy: principal point in pixels.
        width, height: image size in pixels, > 0.
    
    Raises:
        ValueError: on a non-finite value, a non-positive focal length or size.
    """
    @staticmethod
    def from_fov(hfov_deg: typing.SupportsFloat | typing.SupportsIndex, width: typing.SupportsInt | typing.SupportsIndex, height: typing.SupportsInt | typing.SupportsIndex) -> Camera:
        """
        Camera with square pixels and the principal point at the image centre.
        
        fx = fy = (width / 2) / tan(hfov_deg / 2), cx = (width - 1) / 2,
        cy = (height - 1) / 2, so hfov_deg spans the outer pixel edges.
        
        Args:
            hfov_deg: horizontal field of view in degrees, in (0, 180).
            width, height: image size in pixels, > 0.
        
        Raises:
            ValueError: when hfov_deg or a size is out of range.
        """
    def __eq__(self, arg0: Camera) -> bool:
        ...
    def __getstate__(self) -> tuple[float, float, float, float, int, int]:
        ...
    def __hash__(self) -> int:
        ...
    def __init__(self, fx: typing.SupportsFloat | typing.SupportsIndex, fy: typing.SupportsFloat | typing.SupportsIndex, cx: typing.SupportsFloat | typing.SupportsIndex, cy: typing.SupportsFloat | typing.SupportsIndex, width: typing.SupportsInt | typing.SupportsIndex, height: typing.SupportsInt | typing.SupportsIndex) -> None:
        ...
    def __repr__(self) -> str:
        ...
    def __setstate__(self, arg0: tuple) -> None:
        ...
    @property
    def K(self) -> numpy.typing.NDArray[numpy.float64]:
        """
        The 3x3 intrinsic matrix [[fx, 0, cx], [0, fy, cy], [0, 0, 1]] (float64).
        """
    @property
    def cx(self) -> float:
        """
        Principal point x, pixels.
        """
    @property
    def cy(self) -> float:
        """
        Principal point y, pixels.
        """
    @property
    def fx(self) -> float:
        """
        Focal length along x, pixels.
        """
    @property
    def fy(self) -> float:
        """
        Focal length along y, pixels.
        """
    @property
    def height(self) -> int:
        """
        Image height, pixels.
        """
    @property
    def hfov_deg(self) -> float:
        """
        Horizontal field of view between the outer pixel edges, degrees.
        """
    @property
    def vfov_deg(self) -> float:
        """
        Vertical field of view between the outer pixel edges, degrees.
        """
    @property
    def width(self) -> int:
        """
        Image width, pixels.
        """
class Scene:
    """
    A textured planar scene rendered by ray casting (C++, OpenMP).
    
    The simulator builds street scenes from rectangles (ground, road markings,
    facades) and renders pinhole frames and equirectangular panoramas from the
    same scene, so that both agree geometrically.
    
    Convention:
        ENU world (x east, y north, z up), metres. A quad is the set
        origin + a * edge_u + b * edge_v, a, b in [0, 1], with orthogonal edges;
        its texture repeats repeat_u times along edge_u and repeat_v times along
        edge_v, texture column 0 at a = 0 and row 0 at b = 1 (edge_v pointing up
        shows an image upright). Images are HxWx3 uint8 in the textures' channel
        order. Depth maps are float32 distances along each pixel's ray (metres,
        inf for the sky). Pinhole rendering takes enu_from_cam in OpenCV camera
        axes; panoramas follow docs/conventions.md.
    """
    def __init__(self) -> None:
        ...
    def add_quad(self, origin: typing.Annotated[numpy.typing.ArrayLike, numpy.float64, "[3, 1]"], edge_u: typing.Annotated[numpy.typing.ArrayLike, numpy.float64, "[3, 1]"], edge_v: typing.Annotated[numpy.typing.ArrayLike, numpy.float64, "[3, 1]"], texture: typing.SupportsInt | typing.SupportsIndex, repeat_u: typing.SupportsFloat | typing.SupportsIndex = 1.0, repeat_v: typing.SupportsFloat | typing.SupportsIndex = 1.0, shade: typing.SupportsFloat | typing.SupportsIndex = 1.0) -> int:
        """
        Add a textured rectangle (ENU metres); returns its index.
        """
    def add_texture(self, image: numpy.ndarray) -> int:
        """
        Add an HxWx3 uint8 texture (copied, mipmapped); returns its index.
        """
    def intersect(self, origins: typing.Any, directions: typing.Any) -> tuple[numpy.typing.NDArray[numpy.float64], numpy.typing.NDArray[numpy.int32]]:
        """
        Cast rays; returns (distance_m (N,), quad (N,)), inf and -1 for the sky.
        """
    def render_panorama(self, width: typing.SupportsInt | typing.SupportsIndex, height: typing.SupportsInt | typing.SupportsIndex, center_enu: typing.Annotated[numpy.typing.ArrayLike, numpy.float64, "[3, 1]"], heading_deg: typing.SupportsFloat | typing.SupportsIndex = 0.0, pitch_deg: typing.SupportsFloat | typing.SupportsIndex = 0.0, roll_deg: typing.SupportsFloat | typing.SupportsIndex = 0.0, *, depth: bool = False, num_threads: typing.SupportsInt | typing.SupportsIndex = 0) -> typing.Any:
        """
        Render an equirectangular panorama seen from center_enu.
        
        Its centre column looks along heading_deg; pitch_deg and roll_deg tilt the
        sphere as enu_from_pano() says.
        
        Returns:
            (height, width, 3) uint8 image, or (image, depth) when depth=True.
        """
    def render_pinhole(self, camera: Camera, enu_from_cam: typing.Annotated[numpy.typing.ArrayLike, numpy.float64, "[3, 3]"], center_enu: typing.Annotated[numpy.typing.ArrayLike, numpy.float64, "[3, 1]"], *, depth: bool = False, num_threads: typing.SupportsInt | typing.SupportsIndex = 0) -> typing.Any:
        """
        Render a pinhole frame seen from center_enu with rotation enu_from_cam.
        
        Returns:
            (H, W, 3) uint8 image, or (image, depth) with depth (H, W) float32 metres
            along each ray when depth=True. The GIL is released while rendering.
        """
    def set_sky(self, zenith: typing.Annotated[numpy.typing.ArrayLike, numpy.float64, "[3, 1]"], horizon: typing.Annotated[numpy.typing.ArrayLike, numpy.float64, "[3, 1]"]) -> None:
        """
        Sky colours (3 values in [0, 255], the textures' channel order).
        """
    @property
    def num_quads(self) -> int:
        ...
    @property
    def num_textures(self) -> int:
        ...
class Features:
    """
    Keypoints and descriptors of one image.
    
    Convention:
        xy: (N, 2) float32 OpenCV pixel coordinates (pixel centres at integers).
        scale: (N,) float32 SIFT scale in pixels (half of OpenCV's KeyPoint.size).
        orientation_rad: (N,) float32, OpenCV's KeyPoint.angle in radians (from
        the x axis towards y, clockwise on screen). response: (N,) float32.
        descriptors: (N, 128) float32. Arrays are copies.
    """
    @staticmethod
    def deserialize(data: bytes) -> Features:
        ...
    def __getstate__(self) -> bytes:
        ...
    def __init__(self, xy: typing.Any, scale: typing.Any, orientation_rad: typing.Any, response: typing.Any, descriptors: typing.Any) -> None:
        """
        Features from arrays (N taken from scale).
        """
    def __len__(self) -> int:
        ...
    def __repr__(self) -> str:
        ...
    def __setstate__(self, arg0: bytes) -> None:
        ...
    def serialize(self) -> bytes:
        """
        A byte string for the panorama store's feature cache (Features.deserialize reads it).
        """
    @property
    def descriptors(self) -> numpy.typing.NDArray[numpy.float32]:
        ...
    @property
    def orientation_rad(self) -> numpy.typing.NDArray[numpy.float32]:
        ...
    @property
    def response(self) -> numpy.typing.NDArray[numpy.float32]:
        ...
    @property
    def scale(self) -> numpy.typing.NDArray[numpy.float32]:
        ...
    @property
    def xy(self) -> numpy.typing.NDArray[numpy.float32]:
        ...
class Matches:
    """
    Putative matches between two feature sets.
    
    Convention:
        indices: (M, 2) int64, (index into features_a, index into features_b),
        sorted by the first column. distances: (M,) float32 L2 descriptor
        distances.
    """
    def __init__(self, indices: typing.Any, distances: typing.Any) -> None:
        ...
    def __len__(self) -> int:
        ...
    @property
    def distances(self) -> numpy.typing.NDArray[numpy.float32]:
        ...
    @property
    def indices(self) -> numpy.typing.NDArray[numpy.int64]:
        ...
class KvldPyramid:
    """
    The gradient pyramid K-VLD samples, built once per image and reusable.
    
    A panorama view matched against many frames builds its pyramid once.
    
    Args:
        image: HxW or HxWxC (C = 1, 3 BGR, 4 BGRA) uint8 image; grey levels on
            the 0-255 scale.
    """
    def __init__(self, image: typing.Any, *, num_threads: typing.SupportsInt | typing.SupportsIndex = 0) -> None:
        ...
    @property
    def height(self) -> int:
        ...
    @property
    def memory_bytes(self) -> int:
        ...
    @property
    def num_levels(self) -> int:
        ...
    @property
    def width(self) -> int:
        ...
class KvldOptions:
    """
    K-VLD parameters, with the reference implementation's defaults.
    
    Build from keyword arguments or a dict: KvldOptions(k=2) or
    KvldOptions(**values). An unknown key raises TypeError naming the closest
    field; check() raises ValueError on an invalid value.
    
    Fields:
        inlier_rate: expected inlier rate; sets the neighbourhood range
            R = sqrt(3 W H / (pi * inlier_rate * min(num keypoints, num matches))).
        k: gvld-consistent neighbours a match needs.
        vld_threshold: VLD distance under which two matches are gvld-consistent.
        geometric_threshold: relative geometric error for consistency.
        min_dist_px: both keypoint distances of a neighbour exceed this, pixels.
        max_connection: neighbours kept per match.
        max_contrast: VLDs of higher contrast are rejected.
        rescore_fraction, rescore_mean: drop a match when fewer than this
            fraction of its neighbours are under the geometric threshold and
            their mean error exceeds rescore_mean.
        geometric_verification, unique_match: the reference's switches.
        count_all_neighbours: also count every consistent neighbour exactly
            (2-4x the VLD work; the kept set is the same).
        retry, max_retries: rerun with k = 2 and a halved rate while the kept
            fraction is under inlier_rate.
        num_threads: 0 uses OpenMP's default.
    """
    count_all_neighbours: bool
    geometric_verification: bool
    retry: bool
    unique_match: bool
    def __init__(self, **kwargs) -> None:
        ...
    def check(self) -> None:
        """
        Raise ValueError naming the first invalid field.
        """
    @property
    def geometric_threshold(self) -> float:
        ...
    @geometric_threshold.setter
    def geometric_threshold(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> None:
        ...
    @property
    def inlier_rate(self) -> float:
        ...
    @inlier_rate.setter
    def inlier_rate(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> None:
        ...
    @property
    def k(self) -> int:
        ...
    @k.setter
    def k(self, arg0: typing.SupportsInt | typing.SupportsIndex) -> None:
        ...
    @property
    def max_connection(self) -> int:
        ...
    @max_connection.setter
    def max_connection(self, arg0: typing.SupportsInt | typing.SupportsIndex) -> None:
        ...
    @property
    def max_contrast(self) -> float:
        ...
    @max_contrast.setter
    def max_contrast(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> None:
        ...
    @property
    def max_retries(self) -> int:
        ...
    @max_retries.setter
    def max_retries(self, arg0: typing.SupportsInt | typing.SupportsIndex) -> None:
        ...
    @property
    def min_dist_px(self) -> float:
        ...
    @min_dist_px.setter
    def min_dist_px(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> None:
        ...
    @property
    def num_threads(self) -> int:
        ...
    @num_threads.setter
    def num_threads(self, arg0: typing.SupportsInt | typing.SupportsIndex) -> None:
        ...
    @property
    def rescore_fraction(self) -> float:
        ...
    @rescore_fraction.setter
    def rescore_fraction(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> None:
        ...
    @property
    def rescore_mean(self) -> float:
        ...
    @rescore_mean.setter
    def rescore_mean(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> None:
        ...
    @property
    def vld_threshold(self) -> float:
        ...
    @vld_threshold.setter
    def vld_threshold(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> None:
        ...
class KvldResult:
    """
    What K-VLD kept.
    
    Convention:
        kept: (M,) bool per input match. consistent_neighbours: (M,) int32, the
        final count of gvld-consistent neighbours. score: (M,) float64 per match
        (see the C++ header). passes, inlier_rate_used, k_used: the retries run.
        num_vlds: VLDs computed.
    """
    @property
    def consistent_neighbours(self) -> numpy.typing.NDArray[numpy.int32]:
        ...
    @property
    def inlier_rate_used(self) -> float:
        ...
    @property
    def k_used(self) -> int:
        ...
    @property
    def kept(self) -> numpy.typing.NDArray[numpy.bool]:
        ...
    @property
    def num_kept(self) -> int:
        ...
    @property
    def num_vlds(self) -> int:
        ...
    @property
    def passes(self) -> int:
        ...
    @property
    def score(self) -> numpy.typing.NDArray[numpy.float64]:
        ...
class Triangulation:
    """
    A point triangulated from panoramas with fixed poses.
    
    Convention:
        status: "ok", "too_few_rays", "low_parallax", "behind" or "not_converged";
        point_enu only means something when status is "ok". rms_angle_rad is the
        RMS angular error of the rays at the point; parallax_deg the largest
        angle between two rays.
    """
    @property
    def parallax_deg(self) -> float:
        ...
    @property
    def point_enu(self) -> typing.Annotated[numpy.typing.NDArray[numpy.float64], "[3, 1]"]:
        ...
    @property
    def rms_angle_rad(self) -> float:
        ...
    @property
    def status(self) -> str:
        ...
class PnpResult:
    """
    The phone camera's pose from 3D-2D correspondences.
    
    Convention:
        status: "ok", "too_few_points", "degenerate" or "too_few_inliers".
        enu_from_cam: (3, 3) rotation, OpenCV camera axes to ENU; center_enu: the
        camera centre, metres; inliers: indices into the correspondences;
        rms_reprojection_px over the inliers after refinement.
    """
    @property
    def center_enu(self) -> typing.Annotated[numpy.typing.NDArray[numpy.float64], "[3, 1]"]:
        ...
    @property
    def enu_from_cam(self) -> typing.Annotated[numpy.typing.NDArray[numpy.float64], "[3, 3]"]:
        ...
    @property
    def inliers(self) -> numpy.typing.NDArray[numpy.int32]:
        ...
    @property
    def rms_reprojection_px(self) -> float:
        ...
    @property
    def status(self) -> str:
        ...
class BundleOptions:
    """
    Options of the local bundle adjustment (gsvloc.LocalBundle).
    
    Build from keyword arguments or a dict; an unknown key raises TypeError
    naming the closest field; check() raises ValueError on an invalid value.
    
    Fields (units in the names):
        position_bound_m, rotation_bound_deg: Ceres parameter bounds on each
            coordinate of a panorama's change from its metadata (ENU metres; ENU
            rotation-vector components, degrees).
        pano_position_sigma_m, pano_heading_sigma_deg: Gaussian prior of the
            panoramas on their metadata; 0 switches a prior off.
        pano_tilt_sigma_deg: prior on pitch and roll, used when a pano prior is on.
        pixel_sigma_px: sigma of a phone-frame observation.
        bearing_sigma_rad: sigma of a panorama observation (angle on the sphere);
            pixel_sigma_px / f of the virtual view weighs a pixel alike in both.
        tukey_c: Tukey biweight constant on the whitened residual norm (3).
        initial_scale, num_stages: graduated robustness; the Tukey constant
            shrinks geometrically from tukey_c * initial_scale to tukey_c.
        fix_panoramas: hold panoramas at their metadata (fixed-pose BA).
        fix_points: hold points at their initial values.
        linear_solver: "dense_schur", "sparse_schur", "iterative_schur",
            "dense_qr" or "sparse_normal_cholesky".
        max_iterations (per stage), num_threads, compute_covariance.
        min_inliers: fewer inlier tracks is a failure.
        min_depth_m: points nearer the initial phone pose are dropped.
        min_spread_ratio, max_position_sigma_m: degeneracy tests (inliers on a
            line; a centre sigma above this) that give status "degenerate".
        essential_threshold_px, essential_iterations, min_pair_matches, seed:
            the 8-point RANSAC of initialize().
    """
    compute_covariance: bool
    fix_panoramas: bool
    fix_points: bool
    linear_solver: str
    def __init__(self, **kwargs) -> None:
        ...
    def check(self) -> None:
        """
        Raise ValueError naming the first invalid field.
        """
    @property
    def bearing_sigma_rad(self) -> float:
        ...
    @bearing_sigma_rad.setter
    def bearing_sigma_rad(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> None:
        ...
    @property
    def essential_iterations(self) -> int:
        ...
    @essential_iterations.setter
    def essential_iterations(self, arg0: typing.SupportsInt | typing.SupportsIndex) -> None:
        ...
    @property
    def essential_threshold_px(self) -> float:
        ...
    @essential_threshold_px.setter
    def essential_threshold_px(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> None:
        ...
    @property
    def initial_scale(self) -> float:
        ...
    @initial_scale.setter
    def initial_scale(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> None:
        ...
    @property
    def max_iterations(self) -> int:
        ...
    @max_iterations.setter
    def max_iterations(self, arg0: typing.SupportsInt | typing.SupportsIndex) -> None:
        ...
    @property
    def max_position_sigma_m(self) -> float:
        ...
    @max_position_sigma_m.setter
    def max_position_sigma_m(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> None:
        ...
    @property
    def min_depth_m(self) -> float:
        ...
    @min_depth_m.setter
    def min_depth_m(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> None:
        ...
    @property
    def min_inliers(self) -> int:
        ...
    @min_inliers.setter
    def min_inliers(self, arg0: typing.SupportsInt | typing.SupportsIndex) -> None:
        ...
    @property
    def min_pair_matches(self) -> int:
        ...
    @min_pair_matches.setter
    def min_pair_matches(self, arg0: typing.SupportsInt | typing.SupportsIndex) -> None:
        ...
    @property
    def min_spread_ratio(self) -> float:
        ...
    @min_spread_ratio.setter
    def min_spread_ratio(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> None:
        ...
    @property
    def num_stages(self) -> int:
        ...
    @num_stages.setter
    def num_stages(self, arg0: typing.SupportsInt | typing.SupportsIndex) -> None:
        ...
    @property
    def num_threads(self) -> int:
        ...
    @num_threads.setter
    def num_threads(self, arg0: typing.SupportsInt | typing.SupportsIndex) -> None:
        ...
    @property
    def pano_heading_sigma_deg(self) -> float:
        ...
    @pano_heading_sigma_deg.setter
    def pano_heading_sigma_deg(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> None:
        ...
    @property
    def pano_position_sigma_m(self) -> float:
        ...
    @pano_position_sigma_m.setter
    def pano_position_sigma_m(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> None:
        ...
    @property
    def pano_tilt_sigma_deg(self) -> float:
        ...
    @pano_tilt_sigma_deg.setter
    def pano_tilt_sigma_deg(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> None:
        ...
    @property
    def pixel_sigma_px(self) -> float:
        ...
    @pixel_sigma_px.setter
    def pixel_sigma_px(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> None:
        ...
    @property
    def position_bound_m(self) -> float:
        ...
    @position_bound_m.setter
    def position_bound_m(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> None:
        ...
    @property
    def rotation_bound_deg(self) -> float:
        ...
    @rotation_bound_deg.setter
    def rotation_bound_deg(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> None:
        ...
    @property
    def seed(self) -> int:
        ...
    @seed.setter
    def seed(self, arg0: typing.SupportsInt | typing.SupportsIndex) -> None:
        ...
    @property
    def tukey_c(self) -> float:
        ...
    @tukey_c.setter
    def tukey_c(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> None:
        ...
class BundleInit:
    """
    Initial phone pose and points of a local bundle (LocalBundle.initialize).
    
    Convention:
        status: "ok", "too_few_tracks" or "initialization_failed".
        enu_from_cam (3, 3) (OpenCV camera axes) and center_enu (3,), metres.
        points_enu (M, 3) with valid (M,) bool per track; pair_inliers (P,) the
        essential-matrix inliers of each (frame, panorama) pair, 0 where it failed.
        reference_panorama: index of the panorama with the most tracks.
    """
    @property
    def center_enu(self) -> typing.Annotated[numpy.typing.NDArray[numpy.float64], "[3, 1]"]:
        ...
    @property
    def enu_from_cam(self) -> typing.Annotated[numpy.typing.NDArray[numpy.float64], "[3, 3]"]:
        ...
    @property
    def num_observations_used(self) -> int:
        ...
    @property
    def pair_inliers(self) -> numpy.typing.NDArray[numpy.int32]:
        ...
    @property
    def points_enu(self) -> numpy.typing.NDArray[numpy.float64]:
        ...
    @property
    def reference_panorama(self) -> int:
        ...
    @property
    def status(self) -> str:
        ...
    @property
    def valid(self) -> numpy.typing.NDArray[numpy.bool]:
        ...
class BundleResult:
    """
    The solved local bundle.
    
    Convention:
        status: "ok", "too_few_tracks", "solver_failed", "too_few_inliers" or
        "degenerate"; the
        pose means something only when it is "ok". enu_from_cam (3, 3), center_enu
        (3,) ENU metres; center_covariance (3, 3) m^2 (NaN unless covariance_ok;
        conditional on the panoramas unless a pano prior is on).
        pano_centers_enu (P, 3), enu_from_pano (P, 3, 3): adjusted panoramas;
        pano_deltas (P, 6): [ENU rotation vector (rad), centre change (m)].
        points_enu (M, 3); used, inlier (M,) bool; pano_inliers (P,) int.
        rms_reprojection_px over the inlier tracks' phone observations;
        initial_cost, final_cost of the last stage (Ceres' 1/2 sum rho);
        iterations over all stages.
    """
    @property
    def center_covariance(self) -> typing.Annotated[numpy.typing.NDArray[numpy.float64], "[3, 3]"]:
        ...
    @property
    def center_enu(self) -> typing.Annotated[numpy.typing.NDArray[numpy.float64], "[3, 1]"]:
        ...
    @property
    def covariance_ok(self) -> bool:
        ...
    @property
    def enu_from_cam(self) -> typing.Annotated[numpy.typing.NDArray[numpy.float64], "[3, 3]"]:
        ...
    @property
    def enu_from_pano(self) -> numpy.typing.NDArray[numpy.float64]:
        ...
    @property
    def final_cost(self) -> float:
        ...
    @property
    def initial_cost(self) -> float:
        ...
    @property
    def inlier(self) -> numpy.typing.NDArray[numpy.bool]:
        ...
    @property
    def iterations(self) -> int:
        ...
    @property
    def num_inliers(self) -> int:
        ...
    @property
    def pano_centers_enu(self) -> numpy.typing.NDArray[numpy.float64]:
        ...
    @property
    def pano_deltas(self) -> numpy.typing.NDArray[numpy.float64]:
        ...
    @property
    def pano_inliers(self) -> numpy.typing.NDArray[numpy.int32]:
        ...
    @property
    def points_enu(self) -> numpy.typing.NDArray[numpy.float64]:
        ...
    @property
    def rms_reprojection_px(self) -> float:
        ...
    @property
    def status(self) -> str:
        ...
    @property
    def used(self) -> numpy.typing.NDArray[numpy.bool]:
        ...
class LocalBundle:
    """
    A phone frame's local bundle: its tracks and the panoramas that see them.
    
    Args:
        camera: the phone camera (gsvloc.Camera).
        pano_centers_enu: (P, 3) panorama centres from the metadata, ENU metres.
        enu_from_pano: (P, 3, 3) panorama rotations from the metadata
            (gsvloc.enu_from_pano of heading, pitch, roll).
        pixels: (M, 2) phone-frame pixel of each track.
        obs_track, obs_pano: (K,) integer track and panorama of each panorama
            observation; obs_bearings: (K, 3) its unit direction in the
            panorama's own frame (enu_direction_from_pano_pixel(uv, W, H, 0)).
        prior_center_enu: (3,) the phone's prior centre (EKF or GPS), ENU metres;
            it sets each pair's scale in initialize().
        prior_position_sigma_m: > 0 adds a Gaussian prior on the phone's E, N.
    
    Raises:
        ValueError on shapes, non-finite values, non-unit bearings, indices out
        of range or a panorama named twice by one track.
    
    Convention:
        ENU metres about one origin for every input; OpenCV camera axes. See
        docs/conventions.md and gsvloc/bundle.h for the parameterisation,
        residual weighting and bounds.
    """
    def __init__(self, camera: Camera, pano_centers_enu: typing.Any, enu_from_pano: typing.Any, pixels: typing.Any, obs_track: typing.Any, obs_pano: typing.Any, obs_bearings: typing.Any, prior_center_enu: typing.Any, prior_position_sigma_m: typing.SupportsFloat | typing.SupportsIndex = 0.0) -> None:
        ...
    def initialize(self, options: typing.Any = None) -> BundleInit:
        """
        Initial phone pose and points from 8-point essential matrices of each
        (frame, panorama) pair, recoverPose and triangulation; each point keeps its
        estimate with the median distance from the reference panorama.
        
        Returns:
            gsvloc.BundleInit; failures are a status.
        """
    def initialize_from_panoramas(self, options: typing.Any = None) -> BundleInit:
        """
        The fixed-pose strategy's start: tracks seen by two or more panoramas
        triangulated with the panoramas at their metadata, then PnP (RANSAC and
        refinement). ``valid`` marks the PnP inliers.
        
        Returns:
            gsvloc.BundleInit; "too_few_tracks" or "initialization_failed" on failure.
        """
    def solve(self, enu_from_cam: typing.Any, center_enu: typing.Any, points_enu: typing.Any, valid: typing.Any = None, options: typing.Any = None) -> BundleResult:
        """
        Solve the local bundle (Ceres, Tukey loss, bounded panorama poses) from an
        initial phone pose and one point per track.
        
        Args:
            enu_from_cam: (3, 3) initial phone rotation; center_enu: (3,) centre.
            points_enu: (M, 3) initial points; valid: (M,) bool, the tracks to use
                (all when None).
            options: gsvloc.BundleOptions, a dict of its fields, or None.
        
        Returns:
            gsvloc.BundleResult; bad geometry or a failed solve is a status.
        """
    def solve_from(self, init: BundleInit, options: typing.Any = None) -> BundleResult:
        """
        Solve from initialize()'s result, with only the panorama observations its
        essential matrices agree with (the usual path).
        
        Returns:
            gsvloc.BundleResult; bad geometry or a failed solve is a status.
        """
    @property
    def num_observations(self) -> int:
        ...
    @property
    def num_panoramas(self) -> int:
        ...
    @property
    def num_tracks(self) -> int:
        ...
def backproject(pano: typing.Any, camera: Camera, heading_deg: typing.SupportsFloat | typing.SupportsIndex, pitch_deg: typing.SupportsFloat | typing.SupportsIndex = 0.0, roll_deg: typing.SupportsFloat | typing.SupportsIndex = 0.0, pano_heading_deg: typing.SupportsFloat | typing.SupportsIndex = 0.0, *, num_threads: typing.SupportsInt | typing.SupportsIndex = 0) -> numpy.ndarray:
    """
    Render a rectilinear (gnomonic) view of an equirectangular panorama.
    
    Convention:
        World is local ENU (x east, y north, z up); headings are degrees clockwise
        from true north. A direction with azimuth a and elevation e (deg, up
        positive) lands at panorama pixel
        u = wrap(a - pano_heading_deg) / 360 * W + W / 2 - 0.5,
        v = (90 - e) / 180 * H - 0.5, wrap() into [-180, 180), pixel centres at
        integers; row 0 is the zenith side. The camera ray
        ((x - cx) / fx, (y - cy) / fy, 1) is rotated by Rz(roll_deg), then mapped
        to ENU by the columns right = (cos h, -sin h, 0),
        down = -(right x forward), forward = (sin h cos p, cos h cos p, sin p).
        Sampling is bilinear, wraps across the seam and clamps to the edge rows.
        A panorama that is not 2:1 is accepted and sampled with the same formulas
        (its pixels are then not square in angle). Full details and a worked
        example: docs/conventions.md.
    
    Args:
        pano: (H, W) or (H, W, C) array, C in {1, 3, 4}, uint8 or float32, any
            strides.
        camera: gsvloc.Camera of the output view.
        heading_deg: heading of the optical axis, degrees clockwise from north.
        pitch_deg: elevation of the optical axis, degrees, positive looks up.
        roll_deg: roll about the optical axis, degrees.
        pano_heading_deg: heading of the panorama's centre column, degrees.
        num_threads: worker threads; 0 uses OpenMP's default (OMP_NUM_THREADS).
    
    Returns:
        (camera.height, camera.width) or (camera.height, camera.width, C) array
        of the panorama's dtype (uint8 is rounded to nearest). The GIL is released
        while rendering.
    
    Raises:
        ValueError: on a wrong ndim, dtype or channel count, an empty panorama,
            a non-finite angle or an invalid camera.
    """
def build_info() -> dict[str, str]:
    """
    Versions of gsvloc and of the native libraries the core was built against.
    
    Returns:
        dict with keys gsvloc, eigen, ceres, opencv (runtime), flann,
        geographiclib, openmp and compiler.
    """
def enu_direction_from_pano_pixel(uv: typing.Any, pano_width: typing.SupportsInt | typing.SupportsIndex, pano_height: typing.SupportsInt | typing.SupportsIndex, pano_heading_deg: typing.SupportsFloat | typing.SupportsIndex = 0.0) -> numpy.ndarray:
    """
    Unit ENU directions of continuous panorama pixel coordinates.
    
    The inverse of pano_pixel_from_enu_direction().
    
    Args:
        uv: (N, 2) or (2,) pixel coordinates (u, v).
        pano_width, pano_height: panorama size W, H in pixels.
        pano_heading_deg: heading of the panorama's centre column, degrees.
    
    Returns:
        (N, 3) or (3,) float64 unit directions in ENU.
    """
def enu_from_pano(heading_deg: typing.SupportsFloat | typing.SupportsIndex, pitch_deg: typing.SupportsFloat | typing.SupportsIndex = 0.0, roll_deg: typing.SupportsFloat | typing.SupportsIndex = 0.0) -> typing.Annotated[numpy.typing.NDArray[numpy.float64], "[3, 3]"]:
    """
    Rotation from a panorama's own frame (centre column north, row 0 zenith) to
    ENU: enu_from_virtual_cam(h, p, r) @ enu_from_virtual_cam(0, 0, 0).T.
    """
def enu_from_virtual_cam(heading_deg: typing.SupportsFloat | typing.SupportsIndex, pitch_deg: typing.SupportsFloat | typing.SupportsIndex = 0.0, roll_deg: typing.SupportsFloat | typing.SupportsIndex = 0.0) -> numpy.ndarray:
    """
    Rotation mapping virtual-camera rays (OpenCV axes) to ENU, roll included.
    
    Convention:
        Columns of enu_from_cam * Rz(roll)^T are right, down and forward as in
        backproject(); enu_from_cam @ ray_cam gives the ENU direction of a camera
        ray. Angles in degrees.
    
    Returns:
        (3, 3) float64 rotation matrix enu_from_cam.
    """
def estimate_camera_pose(points_enu: typing.Any, pixels: typing.Any, camera: Camera, *, ransac_threshold_px: typing.SupportsFloat | typing.SupportsIndex = 4.0, confidence: typing.SupportsFloat | typing.SupportsIndex = 0.999, max_iterations: typing.SupportsInt | typing.SupportsIndex = 1000, min_inliers: typing.SupportsInt | typing.SupportsIndex = 6) -> PnpResult:
    """
    The camera pose from 3D points (ENU) and their pixels: RANSAC (EPnP) and
    Levenberg-Marquardt refinement on the inliers (OpenCV, in C++).
    
    Returns:
        gsvloc.PnpResult; bad geometry is a status, never an exception.
    """
def extract_features(image: typing.Any, *, max_features: typing.SupportsInt | typing.SupportsIndex = 4000, num_octave_layers: typing.SupportsInt | typing.SupportsIndex = 3, contrast_threshold: typing.SupportsFloat | typing.SupportsIndex = 0.04, edge_threshold: typing.SupportsFloat | typing.SupportsIndex = 10.0, sigma: typing.SupportsFloat | typing.SupportsIndex = 1.6, root_sift: bool = False) -> Features:
    """
    SIFT keypoints and descriptors (OpenCV's SIFT, in C++).
    
    Args:
        image: HxW or HxWxC (C = 1, 3 BGR, 4 BGRA) uint8 image.
        max_features: keep the strongest this many (by response); 0 keeps all.
        num_octave_layers, contrast_threshold, edge_threshold, sigma: SIFT
            parameters (Lowe's defaults).
        root_sift: RootSIFT descriptors (L1-normalised, square-rooted; unit
            L2 norm), which match more reliably under L2 (Arandjelovic and
            Zisserman, CVPR 2012).
    
    Returns:
        gsvloc.Features, strongest first; deterministic.
    """
def kvld_filter(image_a: typing.Any, image_b: typing.Any, features_a: Features, features_b: Features, matches: Matches, options: typing.Any = None) -> KvldResult:
    """
    K-VLD outlier rejection (Liu & Marlet, BMVC 2012) of putative matches.
    
    Args:
        image_a, image_b: the two uint8 images (grey, BGR or BGRA), or their
            gsvloc.KvldPyramid built once for reuse.
        features_a, features_b: the gsvloc.Features the matches index.
        matches: gsvloc.Matches (e.g. from match_features).
        options: gsvloc.KvldOptions, a dict of its fields, or None for the
            reference defaults.
    
    Returns:
        gsvloc.KvldResult; kept[i] says whether matches.indices[i] survives.
    """
def match_features(features_a: Features, features_b: Features, ratio: typing.SupportsFloat | typing.SupportsIndex = 0.8, *, cross_check: bool = False, num_trees: typing.SupportsInt | typing.SupportsIndex = 4, checks: typing.SupportsInt | typing.SupportsIndex = 128, seed: typing.SupportsInt | typing.SupportsIndex = 0, num_threads: typing.SupportsInt | typing.SupportsIndex = 0) -> Matches:
    """
    Nearest-neighbour matching with a FLANN kd-tree forest and Lowe's ratio test.
    
    Args:
        features_a, features_b: gsvloc.Features.
        ratio: keep a match when its distance is below ratio times the second
            best's.
        cross_check: also require that the match is b's best in a.
        num_trees, checks: FLANN forest size and leaves visited per query.
        seed: seeds the forest's randomisation; results are deterministic for
            a seed.
    
    Returns:
        gsvloc.Matches sorted by index into features_a.
    """
def pano_pixel_from_enu_direction(dirs_enu: typing.Any, pano_width: typing.SupportsInt | typing.SupportsIndex, pano_height: typing.SupportsInt | typing.SupportsIndex, pano_heading_deg: typing.SupportsFloat | typing.SupportsIndex = 0.0) -> numpy.ndarray:
    """
    Continuous panorama pixel coordinates of ENU directions.
    
    Convention:
        The panorama convention of backproject(): u in [-0.5, W - 0.5),
        v in [-0.5, H - 0.5], pixel centres at integers. Directions need not be
        unit length.
    
    Args:
        dirs_enu: (N, 3) or (3,) directions in ENU, finite and non-zero.
        pano_width, pano_height: panorama size W, H in pixels.
        pano_heading_deg: heading of the panorama's centre column, degrees.
    
    Returns:
        (N, 2) or (2,) float64 array of (u, v).
    """
def triangulate_from_panoramas(centers_enu: typing.Any, enu_from_pano: typing.Any, bearings: typing.Any, min_parallax_deg: typing.SupportsFloat | typing.SupportsIndex = 1.0) -> Triangulation:
    """
    Triangulate one point seen by panoramas whose poses are fixed.
    
    Minimises the angular error on the panoramas' spheres (Ceres), starting from
    the rays' least-squares midpoint.
    
    Args:
        centers_enu: (N, 3) panorama centres, ENU metres.
        enu_from_pano: (N, 3, 3) rotations from each panorama's own frame to ENU
            (gsvloc.enu_from_pano).
        bearings: (N, 3) unit directions in each panorama's own frame
            (enu_direction_from_pano_pixel(uv, W, H, 0)).
        min_parallax_deg: the largest angle between two rays must exceed this.
    
    Returns:
        gsvloc.Triangulation; bad geometry is a status, never an exception.
    """
__version__: str = '0.1.0'
