# Generated from gsvloc._core by pybind11-stubgen: run scripts/gen_stubs.py, do not edit.
"""
gsvloc native core (C++): back-projection and geometry.
"""
from __future__ import annotations
import numpy
import numpy.typing
import typing
__all__: list[str] = ['BundleInit', 'BundleOptions', 'BundleResult', 'Camera', 'Features', 'GsvlocError', 'KvldOptions', 'KvldPyramid', 'KvldResult', 'LocalBundle', 'MatchIndex', 'MatchOptions', 'Matches', 'PnpOptions', 'PnpResult', 'Scene', 'SiftOptions', 'Triangulation', 'TriangulationOptions', 'backproject', 'build_info', 'ecef_from_geodetic', 'enu_direction_from_pano_pixel', 'enu_from_geodetic', 'enu_from_pano', 'enu_from_virtual_cam', 'estimate_camera_pose', 'extract_features', 'geodetic_from_ecef', 'geodetic_from_enu', 'kvld_filter', 'match_features', 'pano_pixel_from_enu_direction', 'refine_relative_motion', 'triangulate_from_panoramas']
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
    def __reduce__(*args, **kwargs):
        """
        (self: object) -> object
        """
    @staticmethod
    def __reduce_ex__(*args, **kwargs):
        """
        (self: object, protocol: typing.SupportsInt | typing.SupportsIndex) -> object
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
    @staticmethod
    def __reduce__(*args, **kwargs):
        """
        (self: object) -> object
        """
    @staticmethod
    def __reduce_ex__(*args, **kwargs):
        """
        (self: object, protocol: typing.SupportsInt | typing.SupportsIndex) -> object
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
    def __reduce__(*args, **kwargs):
        """
        (self: object) -> object
        """
    @staticmethod
    def __reduce_ex__(*args, **kwargs):
        """
        (self: object, protocol: typing.SupportsInt | typing.SupportsIndex) -> object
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
    @staticmethod
    def __reduce__(*args, **kwargs):
        """
        (self: object) -> object
        """
    @staticmethod
    def __reduce_ex__(*args, **kwargs):
        """
        (self: object, protocol: typing.SupportsInt | typing.SupportsIndex) -> object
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
class SiftOptions:
    """
    Options of extract_features (OpenCV's SIFT), with Lowe's defaults.
    
    Build from keyword arguments or a dict: SiftOptions(root_sift=True). An
    unknown key raises TypeError naming the closest field; check() raises
    ValueError on an invalid value. OpenCV's SIFT always doubles the image first.
    """
    __hash__: typing.ClassVar[None] = None
    @staticmethod
    def __reduce__(*args, **kwargs):
        """
        (self: object) -> object
        """
    @staticmethod
    def __reduce_ex__(*args, **kwargs):
        """
        (self: object, protocol: typing.SupportsInt | typing.SupportsIndex) -> object
        """
    def __eq__(self, arg0: typing.Any) -> typing.Any:
        ...
    def __getstate__(self) -> dict:
        ...
    def __init__(self, **kwargs) -> None:
        ...
    def __repr__(self) -> str:
        ...
    def __setstate__(self, arg0: dict) -> None:
        ...
    def check(self) -> None:
        """
        Raise ValueError naming the first invalid field.
        """
    def to_dict(self) -> dict:
        """
        The fields as a dict (JSON-ready); the class accepts it back as keyword arguments.
        """
    @property
    def contrast_threshold(self) -> float:
        """
        Threshold on the DoG, images scaled to [0, 1] (Lowe: 0.04).
        """
    @contrast_threshold.setter
    def contrast_threshold(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> None:
        ...
    @property
    def edge_threshold(self) -> float:
        """
        Limit of the principal-curvature ratio (Lowe: 10).
        """
    @edge_threshold.setter
    def edge_threshold(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> None:
        ...
    @property
    def max_features(self) -> int:
        """
        Keep the strongest this many keypoints (by response); 0 keeps all.
        """
    @max_features.setter
    def max_features(self, arg0: typing.SupportsInt | typing.SupportsIndex) -> None:
        ...
    @property
    def num_octave_layers(self) -> int:
        """
        Layers per octave (Lowe: 3).
        """
    @num_octave_layers.setter
    def num_octave_layers(self, arg0: typing.SupportsInt | typing.SupportsIndex) -> None:
        ...
    @property
    def num_threads(self) -> int:
        """
        1: the whole image in one pass (OpenCV's keypoints exactly). More, or 0 (OpenMP's default): the image cut into that many strips across its longer side, one thread each, each reading tile_overlap_px beyond its own part; keypoints near a cut may differ from the one pass'. Either way OpenCV's own parallel loops run inside each pass, over the cores it sees.
        """
    @num_threads.setter
    def num_threads(self, arg0: typing.SupportsInt | typing.SupportsIndex) -> None:
        ...
    @property
    def root_sift(self) -> bool:
        """
        RootSIFT descriptors (L1-normalised, square-rooted; unit L2 norm), which match more reliably under L2 (Arandjelovic and Zisserman, CVPR 2012).
        """
    @root_sift.setter
    def root_sift(self, arg0: bool) -> None:
        ...
    @property
    def sigma(self) -> float:
        """
        Base blur of octave 0, pixels (1.6).
        """
    @sigma.setter
    def sigma(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> None:
        ...
    @property
    def tile_overlap_px(self) -> int:
        """
        Pixels each strip reads beyond its own part when num_threads > 1 (96).
        """
    @tile_overlap_px.setter
    def tile_overlap_px(self, arg0: typing.SupportsInt | typing.SupportsIndex) -> None:
        ...
class MatchOptions:
    """
    Options of match_features: a FLANN kd-tree forest and Lowe's ratio test.
    
    Build from keyword arguments or a dict: MatchOptions(ratio=0.8). An unknown
    key raises TypeError naming the closest field; check() raises ValueError on
    an invalid value.
    """
    __hash__: typing.ClassVar[None] = None
    @staticmethod
    def __reduce__(*args, **kwargs):
        """
        (self: object) -> object
        """
    @staticmethod
    def __reduce_ex__(*args, **kwargs):
        """
        (self: object, protocol: typing.SupportsInt | typing.SupportsIndex) -> object
        """
    def __eq__(self, arg0: typing.Any) -> typing.Any:
        ...
    def __getstate__(self) -> dict:
        ...
    def __init__(self, **kwargs) -> None:
        ...
    def __repr__(self) -> str:
        ...
    def __setstate__(self, arg0: dict) -> None:
        ...
    def check(self) -> None:
        """
        Raise ValueError naming the first invalid field.
        """
    def to_dict(self) -> dict:
        """
        The fields as a dict (JSON-ready); the class accepts it back as keyword arguments.
        """
    @property
    def checks(self) -> int:
        """
        FLANN leaves visited per query (accuracy).
        """
    @checks.setter
    def checks(self, arg0: typing.SupportsInt | typing.SupportsIndex) -> None:
        ...
    @property
    def cross_check(self) -> bool:
        """
        Also require that the match is b's nearest neighbour in a (mutual best).
        """
    @cross_check.setter
    def cross_check(self, arg0: bool) -> None:
        ...
    @property
    def num_threads(self) -> int:
        """
        Worker threads; 0 uses OpenMP's default.
        """
    @num_threads.setter
    def num_threads(self, arg0: typing.SupportsInt | typing.SupportsIndex) -> None:
        ...
    @property
    def num_trees(self) -> int:
        """
        FLANN randomised kd-trees.
        """
    @num_trees.setter
    def num_trees(self, arg0: typing.SupportsInt | typing.SupportsIndex) -> None:
        ...
    @property
    def ratio(self) -> float:
        """
        Keep a match when its distance is below ratio times the second best's, in (0, 1].
        """
    @ratio.setter
    def ratio(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> None:
        ...
    @property
    def seed(self) -> int:
        """
        Seeds the forest's randomisation; results are deterministic for a seed.
        """
    @seed.setter
    def seed(self, arg0: typing.SupportsInt | typing.SupportsIndex) -> None:
        ...
class MatchIndex:
    """
    A feature set with the FLANN kd-tree forests that matching searches in it.
    
    match_features builds a forest over each side's descriptors on every call.
    A MatchIndex keeps them: a set matched many times (a frame against several
    panoramas' views, a cached view against many frames) pays for its forest
    once, on first use. A forest depends only on MatchOptions' num_trees and
    seed, so options that differ in either get a forest each. The matches are bit
    for bit those on the bare features. Any number of threads may match against
    one index at once. Pickling keeps the features; the forests are rebuilt on
    first use.
    
    Args:
        features: gsvloc.Features (copied).
    """
    @staticmethod
    def __reduce__(*args, **kwargs):
        """
        (self: object) -> object
        """
    @staticmethod
    def __reduce_ex__(*args, **kwargs):
        """
        (self: object, protocol: typing.SupportsInt | typing.SupportsIndex) -> object
        """
    def __getstate__(self) -> bytes:
        ...
    def __init__(self, features: Features) -> None:
        ...
    def __len__(self) -> int:
        ...
    def __repr__(self) -> str:
        ...
    def __setstate__(self, arg0: bytes) -> None:
        ...
    @property
    def features(self) -> Features:
        """
        The indexed gsvloc.Features (read-only).
        """
    @property
    def num_forests(self) -> int:
        """
        How many forests were built so far: one per (num_trees, seed) matched with.
        """
class KvldPyramid:
    """
    The gradient pyramid K-VLD samples, built once per image and reusable.
    
    A panorama view matched against many frames builds its pyramid once.
    
    Args:
        image: HxW or HxWxC (C = 1, 3 BGR, 4 BGRA) uint8 image; grey levels on
            the 0-255 scale.
    """
    @staticmethod
    def __reduce__(*args, **kwargs):
        """
        (self: object) -> object
        """
    @staticmethod
    def __reduce_ex__(*args, **kwargs):
        """
        (self: object, protocol: typing.SupportsInt | typing.SupportsIndex) -> object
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
    field; check() raises ValueError on an invalid value. Each field's docstring
    says what it does.
    """
    __hash__: typing.ClassVar[None] = None
    @staticmethod
    def __reduce__(*args, **kwargs):
        """
        (self: object) -> object
        """
    @staticmethod
    def __reduce_ex__(*args, **kwargs):
        """
        (self: object, protocol: typing.SupportsInt | typing.SupportsIndex) -> object
        """
    def __eq__(self, arg0: typing.Any) -> typing.Any:
        ...
    def __getstate__(self) -> dict:
        ...
    def __init__(self, **kwargs) -> None:
        ...
    def __repr__(self) -> str:
        ...
    def __setstate__(self, arg0: dict) -> None:
        ...
    def check(self) -> None:
        """
        Raise ValueError naming the first invalid field.
        """
    def to_dict(self) -> dict:
        """
        The fields as a dict (JSON-ready); the class accepts it back as keyword arguments.
        """
    @property
    def count_all_neighbours(self) -> bool:
        """
        Count every match's consistent neighbours up to max_connection, as the reference reports them (2-4x the VLD work; the kept set is the same).
        """
    @count_all_neighbours.setter
    def count_all_neighbours(self, arg0: bool) -> None:
        ...
    @property
    def geometric_threshold(self) -> float:
        """
        Relative geometric error (error / vector length) under which two matches are geometrically consistent.
        """
    @geometric_threshold.setter
    def geometric_threshold(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> None:
        ...
    @property
    def geometric_verification(self) -> bool:
        """
        Gate VLDs by geometric consistency and re-score by geometry (the reference's geometry flag); off: purely photometric.
        """
    @geometric_verification.setter
    def geometric_verification(self, arg0: bool) -> None:
        ...
    @property
    def inlier_rate(self) -> float:
        """
        Expected inlier rate in (0, 1]; sets each image's neighbourhood range R = sqrt(3 W H / (pi * inlier_rate * n)), px, n = min(its keypoints, the matches).
        """
    @inlier_rate.setter
    def inlier_rate(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> None:
        ...
    @property
    def k(self) -> int:
        """
        gvld-consistent neighbours a match needs (>= 1).
        """
    @k.setter
    def k(self, arg0: typing.SupportsInt | typing.SupportsIndex) -> None:
        ...
    @property
    def max_connection(self) -> int:
        """
        At most this many consistent neighbours are counted per match, the nearest ones (>= k).
        """
    @max_connection.setter
    def max_connection(self, arg0: typing.SupportsInt | typing.SupportsIndex) -> None:
        ...
    @property
    def max_contrast(self) -> float:
        """
        A VLD whose contrast (grey levels per level pixel of segment length) is above this, or <= 0, is rejected.
        """
    @max_contrast.setter
    def max_contrast(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> None:
        ...
    @property
    def max_matches_per_feature(self) -> int:
        """
        A feature of either image takes part in at most this many matches (its first ones, in input order); the later ones are not kept. Bounds the graph's cost on many-to-many matches.
        """
    @max_matches_per_feature.setter
    def max_matches_per_feature(self, arg0: typing.SupportsInt | typing.SupportsIndex) -> None:
        ...
    @property
    def max_retries(self) -> int:
        """
        At most this many reruns (the reference's loop: 4).
        """
    @max_retries.setter
    def max_retries(self, arg0: typing.SupportsInt | typing.SupportsIndex) -> None:
        ...
    @property
    def min_dist_px(self) -> float:
        """
        Two matches are neighbours only if their keypoints are further apart than this in both images, pixels.
        """
    @min_dist_px.setter
    def min_dist_px(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> None:
        ...
    @property
    def num_threads(self) -> int:
        """
        Worker threads; 0 uses OpenMP's default. Results do not depend on it.
        """
    @num_threads.setter
    def num_threads(self, arg0: typing.SupportsInt | typing.SupportsIndex) -> None:
        ...
    @property
    def rescore_fraction(self) -> float:
        """
        Re-scoring: a match is dropped when fewer than this fraction of its neighbours are under geometric_threshold and their mean error exceeds rescore_mean.
        """
    @rescore_fraction.setter
    def rescore_fraction(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> None:
        ...
    @property
    def rescore_mean(self) -> float:
        """
        Re-scoring: the mean relative geometric error over the neighbours above which a match may be dropped.
        """
    @rescore_mean.setter
    def rescore_mean(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> None:
        ...
    @property
    def retry(self) -> bool:
        """
        While the kept fraction is under the pass's inlier rate, run again with the rate halved and k = min(k, 2).
        """
    @retry.setter
    def retry(self, arg0: bool) -> None:
        ...
    @property
    def unique_match(self) -> bool:
        """
        Resolve matches that share a point (the reference's uniqueMatch).
        """
    @unique_match.setter
    def unique_match(self, arg0: bool) -> None:
        ...
    @property
    def vld_threshold(self) -> float:
        """
        VLD distance under which two matches are VLD-consistent (distances are about 0..2; 128 marks a rejected VLD).
        """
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
    @staticmethod
    def __reduce__(*args, **kwargs):
        """
        (self: object) -> object
        """
    @staticmethod
    def __reduce_ex__(*args, **kwargs):
        """
        (self: object, protocol: typing.SupportsInt | typing.SupportsIndex) -> object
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
    @staticmethod
    def __reduce__(*args, **kwargs):
        """
        (self: object) -> object
        """
    @staticmethod
    def __reduce_ex__(*args, **kwargs):
        """
        (self: object, protocol: typing.SupportsInt | typing.SupportsIndex) -> object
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
class TriangulationOptions:
    """
    Options of triangulate_from_panoramas. Build from keyword arguments or a dict.
    """
    __hash__: typing.ClassVar[None] = None
    @staticmethod
    def __reduce__(*args, **kwargs):
        """
        (self: object) -> object
        """
    @staticmethod
    def __reduce_ex__(*args, **kwargs):
        """
        (self: object, protocol: typing.SupportsInt | typing.SupportsIndex) -> object
        """
    def __eq__(self, arg0: typing.Any) -> typing.Any:
        ...
    def __getstate__(self) -> dict:
        ...
    def __init__(self, **kwargs) -> None:
        ...
    def __repr__(self) -> str:
        ...
    def __setstate__(self, arg0: dict) -> None:
        ...
    def check(self) -> None:
        """
        Raise ValueError naming the first invalid field.
        """
    def to_dict(self) -> dict:
        """
        The fields as a dict (JSON-ready); the class accepts it back as keyword arguments.
        """
    @property
    def max_iterations(self) -> int:
        """
        Ceres iterations of the angular refinement.
        """
    @max_iterations.setter
    def max_iterations(self, arg0: typing.SupportsInt | typing.SupportsIndex) -> None:
        ...
    @property
    def min_parallax_deg(self) -> float:
        """
        The largest angle between two rays must exceed this, degrees.
        """
    @min_parallax_deg.setter
    def min_parallax_deg(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> None:
        ...
class PnpResult:
    """
    The phone camera's pose from 3D-2D correspondences.
    
    Convention:
        status: "ok", "too_few_points", "degenerate_geometry" or "too_few_inliers".
        enu_from_cam: (3, 3) rotation, OpenCV camera axes to ENU; center_enu: the
        camera centre, metres; inliers: indices into the correspondences;
        rms_reprojection_px over the inliers after refinement.
    """
    @staticmethod
    def __reduce__(*args, **kwargs):
        """
        (self: object) -> object
        """
    @staticmethod
    def __reduce_ex__(*args, **kwargs):
        """
        (self: object, protocol: typing.SupportsInt | typing.SupportsIndex) -> object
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
class PnpOptions:
    """
    Options of estimate_camera_pose (LO-RANSAC with 3-point P3P samples, or
    OpenCV's EPnP RANSAC, then Levenberg-Marquardt on the inliers). Build from
    keyword arguments or a dict.
    """
    __hash__: typing.ClassVar[None] = None
    @staticmethod
    def __reduce__(*args, **kwargs):
        """
        (self: object) -> object
        """
    @staticmethod
    def __reduce_ex__(*args, **kwargs):
        """
        (self: object, protocol: typing.SupportsInt | typing.SupportsIndex) -> object
        """
    def __eq__(self, arg0: typing.Any) -> typing.Any:
        ...
    def __getstate__(self) -> dict:
        ...
    def __init__(self, **kwargs) -> None:
        ...
    def __repr__(self) -> str:
        ...
    def __setstate__(self, arg0: dict) -> None:
        ...
    def check(self) -> None:
        """
        Raise ValueError naming the first invalid field.
        """
    def to_dict(self) -> dict:
        """
        The fields as a dict (JSON-ready); the class accepts it back as keyword arguments.
        """
    @property
    def confidence(self) -> float:
        """
        RANSAC confidence, in (0, 1): the adaptive stopping rule's.
        """
    @confidence.setter
    def confidence(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> None:
        ...
    @property
    def local_iterations(self) -> int:
        """
        p3p: Gauss-Newton refits of each new best model on its inliers, kept while they lower the MSAC cost (0: plain MSAC).
        """
    @local_iterations.setter
    def local_iterations(self, arg0: typing.SupportsInt | typing.SupportsIndex) -> None:
        ...
    @property
    def max_iterations(self) -> int:
        """
        RANSAC iterations at most.
        """
    @max_iterations.setter
    def max_iterations(self, arg0: typing.SupportsInt | typing.SupportsIndex) -> None:
        ...
    @property
    def min_inliers(self) -> int:
        """
        Fewer inliers is status too_few_inliers.
        """
    @min_inliers.setter
    def min_inliers(self, arg0: typing.SupportsInt | typing.SupportsIndex) -> None:
        ...
    @property
    def minimal_solver(self) -> str:
        """
        'p3p': P3P (Grunert's) on 3-point samples in an LO-MSAC loop with the adaptive stopping rule (default); 'epnp': OpenCV's solvePnPRansac with EPnP on 5-point samples.
        """
    @minimal_solver.setter
    def minimal_solver(self, arg1: str) -> None:
        ...
    @property
    def ransac_threshold_px(self) -> float:
        """
        Reprojection error of a RANSAC inlier, pixels.
        """
    @ransac_threshold_px.setter
    def ransac_threshold_px(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> None:
        ...
    @property
    def seed(self) -> int:
        """
        p3p: sampling seed; results are deterministic.
        """
    @seed.setter
    def seed(self, arg0: typing.SupportsInt | typing.SupportsIndex) -> None:
        ...
class BundleOptions:
    """
    Options of the local bundle adjustment (gsvloc.LocalBundle), with the
    paper's defaults (no panorama prior).
    
    Build from keyword arguments or a dict; an unknown key raises TypeError
    naming the closest field; check() raises ValueError on an invalid value.
    Each field's docstring gives its units.
    """
    __hash__: typing.ClassVar[None] = None
    @staticmethod
    def __reduce__(*args, **kwargs):
        """
        (self: object) -> object
        """
    @staticmethod
    def __reduce_ex__(*args, **kwargs):
        """
        (self: object, protocol: typing.SupportsInt | typing.SupportsIndex) -> object
        """
    def __eq__(self, arg0: typing.Any) -> typing.Any:
        ...
    def __getstate__(self) -> dict:
        ...
    def __init__(self, **kwargs) -> None:
        ...
    def __repr__(self) -> str:
        ...
    def __setstate__(self, arg0: dict) -> None:
        ...
    def check(self) -> None:
        """
        Raise ValueError naming the first invalid field.
        """
    def to_dict(self) -> dict:
        """
        The fields as a dict (JSON-ready); the class accepts it back as keyword arguments.
        """
    @property
    def bearing_sigma_rad(self) -> float:
        """
        Sigma of a panorama observation (angle on the sphere), radians; pixel_sigma_px / f of the view weighs a pixel alike in both.
        """
    @bearing_sigma_rad.setter
    def bearing_sigma_rad(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> None:
        ...
    @property
    def compute_covariance(self) -> bool:
        """
        Compute the phone centre's covariance (ceres::Covariance).
        """
    @compute_covariance.setter
    def compute_covariance(self, arg0: bool) -> None:
        ...
    @property
    def essential_iterations(self) -> int:
        """
        initialize(): RANSAC iterations per (frame, panorama) pair.
        """
    @essential_iterations.setter
    def essential_iterations(self, arg0: typing.SupportsInt | typing.SupportsIndex) -> None:
        ...
    @property
    def essential_threshold_px(self) -> float:
        """
        initialize(): Sampson error of an 8-point RANSAC inlier, pixels in the phone frame.
        """
    @essential_threshold_px.setter
    def essential_threshold_px(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> None:
        ...
    @property
    def fix_panoramas(self) -> bool:
        """
        Hold the panoramas at their metadata (the fixed-pose bundle).
        """
    @fix_panoramas.setter
    def fix_panoramas(self, arg0: bool) -> None:
        ...
    @property
    def fix_points(self) -> bool:
        """
        Hold the points at their initial values.
        """
    @fix_points.setter
    def fix_points(self, arg0: bool) -> None:
        ...
    @property
    def initial_scale(self) -> float:
        """
        Graduated robustness: the first stage's Tukey constant is tukey_c * initial_scale.
        """
    @initial_scale.setter
    def initial_scale(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> None:
        ...
    @property
    def linear_solver(self) -> str:
        """
        Ceres linear solver: 'dense_schur', 'sparse_schur', 'iterative_schur', 'dense_qr' or 'sparse_normal_cholesky'.
        """
    @linear_solver.setter
    def linear_solver(self, arg1: str) -> None:
        ...
    @property
    def max_iterations(self) -> int:
        """
        Ceres iterations per stage.
        """
    @max_iterations.setter
    def max_iterations(self, arg0: typing.SupportsInt | typing.SupportsIndex) -> None:
        ...
    @property
    def max_position_sigma_m(self) -> float:
        """
        Degeneracy: the centre's largest 1-sigma (when the covariance is computed) must not exceed this, metres.
        """
    @max_position_sigma_m.setter
    def max_position_sigma_m(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> None:
        ...
    @property
    def max_start_prior_sigmas(self) -> float:
        """
        initialize(): a start further from the phone prior than this many of its sigmas (horizontally) is not used (PnP falls back to the best pair's start, else the initialisation fails); 3.72 is the 99.9 % gate of 2 degrees of freedom; 0: off.
        """
    @max_start_prior_sigmas.setter
    def max_start_prior_sigmas(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> None:
        ...
    @property
    def min_depth_m(self) -> float:
        """
        Points nearer the initial phone pose (or behind it) are dropped, metres.
        """
    @min_depth_m.setter
    def min_depth_m(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> None:
        ...
    @property
    def min_inliers(self) -> int:
        """
        Fewer inlier tracks is status too_few_inliers.
        """
    @min_inliers.setter
    def min_inliers(self, arg0: typing.SupportsInt | typing.SupportsIndex) -> None:
        ...
    @property
    def min_pair_matches(self) -> int:
        """
        initialize(): a pair needs this many tracks (and inliers) for an essential matrix.
        """
    @min_pair_matches.setter
    def min_pair_matches(self, arg0: typing.SupportsInt | typing.SupportsIndex) -> None:
        ...
    @property
    def min_spread_ratio(self) -> float:
        """
        Degeneracy: the inliers' second principal spread (pixels in the frame, points in 3D) must be at least this fraction of the first.
        """
    @min_spread_ratio.setter
    def min_spread_ratio(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> None:
        ...
    @property
    def num_stages(self) -> int:
        """
        Graduated robustness: solves whose Tukey constant shrinks geometrically to tukey_c (1: one solve at tukey_c).
        """
    @num_stages.setter
    def num_stages(self, arg0: typing.SupportsInt | typing.SupportsIndex) -> None:
        ...
    @property
    def num_threads(self) -> int:
        """
        Ceres threads.
        """
    @num_threads.setter
    def num_threads(self, arg0: typing.SupportsInt | typing.SupportsIndex) -> None:
        ...
    @property
    def pano_heading_sigma_deg(self) -> float:
        """
        Gaussian prior of the panorama headings on their metadata, degrees; 0 switches it off.
        """
    @pano_heading_sigma_deg.setter
    def pano_heading_sigma_deg(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> None:
        ...
    @property
    def pano_position_cauchy_sigmas(self) -> float:
        """
        > 0: a Cauchy loss on the panorama position prior, its scale in sigmas (a panorama whose metadata is metres off then weighs little and follows its rays); 0: Gaussian.
        """
    @pano_position_cauchy_sigmas.setter
    def pano_position_cauchy_sigmas(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> None:
        ...
    @property
    def pano_position_sigma_m(self) -> float:
        """
        Gaussian prior of the panorama centres on their metadata, metres; 0 switches it off.
        """
    @pano_position_sigma_m.setter
    def pano_position_sigma_m(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> None:
        ...
    @property
    def pano_tilt_sigma_deg(self) -> float:
        """
        Prior on panorama pitch and roll, degrees; used when a panorama prior is on.
        """
    @pano_tilt_sigma_deg.setter
    def pano_tilt_sigma_deg(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> None:
        ...
    @property
    def pixel_sigma_px(self) -> float:
        """
        Sigma of a phone-frame observation, pixels.
        """
    @pixel_sigma_px.setter
    def pixel_sigma_px(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> None:
        ...
    @property
    def position_bound_m(self) -> float:
        """
        Ceres bound on each ENU coordinate of a panorama centre's change from its metadata, metres.
        """
    @position_bound_m.setter
    def position_bound_m(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> None:
        ...
    @property
    def rotation_bound_deg(self) -> float:
        """
        Ceres bound on each component of a panorama's rotation change (ENU rotation vector), degrees.
        """
    @rotation_bound_deg.setter
    def rotation_bound_deg(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> None:
        ...
    @property
    def scale_covariance(self) -> bool:
        """
        Weigh the image observations in the covariance with the variance of unit weight their residuals show (BundleResult.covariance_scale), not with pixel_sigma_px and bearing_sigma_rad as given; the priors keep their sigmas.
        """
    @scale_covariance.setter
    def scale_covariance(self, arg0: bool) -> None:
        ...
    @property
    def seed(self) -> int:
        """
        RANSAC seed; results are deterministic.
        """
    @seed.setter
    def seed(self, arg0: typing.SupportsInt | typing.SupportsIndex) -> None:
        ...
    @property
    def tukey_c(self) -> float:
        """
        Tukey biweight constant on the whitened residual norm, in sigmas (3).
        """
    @tukey_c.setter
    def tukey_c(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> None:
        ...
    @property
    def variance_prior_dof(self) -> float:
        """
        scale_covariance: the given sigmas count as this many degrees of freedom next to the fit's redundancy r: covariance_scale = (dof + r * variance_factor) / (dof + r).
        """
    @variance_prior_dof.setter
    def variance_prior_dof(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> None:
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
    @staticmethod
    def __reduce__(*args, **kwargs):
        """
        (self: object) -> object
        """
    @staticmethod
    def __reduce_ex__(*args, **kwargs):
        """
        (self: object, protocol: typing.SupportsInt | typing.SupportsIndex) -> object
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
        "degenerate_geometry"; the
        pose means something only when it is "ok". enu_from_cam (3, 3), center_enu
        (3,) ENU metres; center_covariance (3, 3) m^2 (NaN unless covariance_ok;
        conditional on the panoramas unless a pano prior is on).
        pano_centers_enu (P, 3), enu_from_pano (P, 3, 3): adjusted panoramas;
        pano_deltas (P, 6): [ENU rotation vector (rad), centre change (m)].
        pano_center_sensitivity (P, 3, 3): d center_enu / d each panorama's
        metadata centre, linearised at the solution (zero for a panorama with no
        observation; NaN unless covariance_ok with a pano position prior).
        points_enu (M, 3); used, inlier (M,) bool; pano_inliers (P,) int.
        rms_reprojection_px over the inlier tracks' phone observations;
        variance_factor: the variance of unit weight of the inliers' image
        observations (their squared whitened residuals over the redundancy,
        corrected for Tukey's cut; 1 when the noise is as the sigmas say, NaN
        without redundancy); redundancy: observations minus unknowns;
        covariance_scale: the factor the image observations' variances carry in
        center_covariance (1 unless scale_covariance);
        initial_cost, final_cost of the last stage (Ceres' 1/2 sum rho);
        iterations over all stages.
    """
    @staticmethod
    def __reduce__(*args, **kwargs):
        """
        (self: object) -> object
        """
    @staticmethod
    def __reduce_ex__(*args, **kwargs):
        """
        (self: object, protocol: typing.SupportsInt | typing.SupportsIndex) -> object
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
    def covariance_scale(self) -> float:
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
    def pano_center_sensitivity(self) -> numpy.typing.NDArray[numpy.float64]:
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
    def redundancy(self) -> int:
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
    @property
    def variance_factor(self) -> float:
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
    @staticmethod
    def __reduce__(*args, **kwargs):
        """
        (self: object) -> object
        """
    @staticmethod
    def __reduce_ex__(*args, **kwargs):
        """
        (self: object, protocol: typing.SupportsInt | typing.SupportsIndex) -> object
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
def ecef_from_geodetic(points: typing.Any) -> numpy.ndarray:
    """
    Earth-centred, Earth-fixed metres of WGS-84 (lat_deg, lon_deg, alt_m) rows
    (GeographicLib's Geocentric).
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
def enu_from_geodetic(points: typing.Any, origin: typing.Any) -> numpy.ndarray:
    """
    Local East-North-Up coordinates of WGS-84 points (GeographicLib's LocalCartesian).
    
    Args:
        points: (N, 3) or (3,) rows of (lat_deg, lon_deg, alt_m), alt ellipsoidal.
        origin: (lat_deg, lon_deg, alt_m) of the frame's origin.
    
    Returns:
        (N, 3) or (3,) ENU metres. A row with a non-finite value gives NaN; a
        latitude outside [-90, 90] raises ValueError.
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
def estimate_camera_pose(points_enu: typing.Any, pixels: typing.Any, camera: Camera, options: typing.Any = None) -> PnpResult:
    """
    The camera pose from 3D points (ENU) and their pixels: RANSAC (by default
    LO-MSAC on 3-point P3P samples with the adaptive stopping rule) and
    Levenberg-Marquardt refinement on the inliers (C++).
    Inliers on a line are status degenerate_geometry.
    
    Args:
        points_enu: (N, 3) points, ENU metres. pixels: (N, 2) their pixels.
        camera: gsvloc.Camera.
        options: gsvloc.PnpOptions, a dict of its fields, or None (defaults).
    
    Returns:
        gsvloc.PnpResult; bad geometry is a status, never an exception.
    """
def extract_features(image: typing.Any, options: typing.Any = None) -> Features:
    """
    SIFT keypoints and descriptors (OpenCV's SIFT, in C++).
    
    Args:
        image: HxW or HxWxC (C = 1, 3 BGR, 4 BGRA) uint8 image.
        options: gsvloc.SiftOptions, a dict of its fields, or None (defaults).
    
    Returns:
        gsvloc.Features, strongest first; deterministic.
    """
def geodetic_from_ecef(ecef: typing.Any) -> numpy.ndarray:
    """
    WGS-84 (lat_deg, lon_deg, alt_m) rows of ECEF points: the inverse of
    ecef_from_geodetic.
    """
def geodetic_from_enu(enu: typing.Any, origin: typing.Any) -> numpy.ndarray:
    """
    WGS-84 (lat_deg, lon_deg, alt_m) rows of local ENU points: the inverse of
    enu_from_geodetic.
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
def match_features(features_a: typing.Any, features_b: typing.Any, options: typing.Any = None) -> Matches:
    """
    Nearest-neighbour matching with a FLANN kd-tree forest and Lowe's ratio test.
    
    Args:
        features_a, features_b: gsvloc.Features, or gsvloc.MatchIndex to reuse
            the forests it holds (each side's own choice; the matches are the
            same either way).
        options: gsvloc.MatchOptions, a dict of its fields, or None (defaults:
            ratio 0.8, no cross check).
    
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
def refine_relative_motion(rotation: typing.Any, translation_dir: typing.Any, xy_a: typing.Any, xy_b: typing.Any, camera: Camera, max_error_px: typing.SupportsFloat | typing.SupportsIndex = 1.0, max_rounds: typing.SupportsInt | typing.SupportsIndex = 10) -> tuple[typing.Annotated[numpy.typing.NDArray[numpy.float64], "[3, 3]"], typing.Annotated[numpy.typing.NDArray[numpy.float64], "[3, 1]"], numpy.typing.NDArray[numpy.bool]]:
    """
    A relative motion refined on all its inliers: least squares on the Sampson
    distances in pixels (C++; gsvloc.vo.refine_relative_motion checks the inputs
    and documents the method).
    
    Args:
        rotation, translation_dir: (3, 3) and (3,) the starting cam_b_from_cam_a.
        xy_a, xy_b: (N, 2) pixels of the tracks in images a and b.
        camera: gsvloc.Camera.
        max_error_px: Sampson distance of an inlier, pixels (> 0).
        max_rounds: at most this many rounds of inlier selection (>= 0).
    
    Returns:
        (rotation (3, 3), unit translation (3,), inliers (N,) bool).
    """
def triangulate_from_panoramas(centers_enu: typing.Any, enu_from_pano: typing.Any, bearings: typing.Any, options: typing.Any = None) -> Triangulation:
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
        options: gsvloc.TriangulationOptions, a dict of its fields, or None.
    
    Returns:
        gsvloc.Triangulation; bad geometry is a status, never an exception.
    """
__version__: str = '0.1.0'
