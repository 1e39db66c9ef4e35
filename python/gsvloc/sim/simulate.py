"""The synthetic urban drive: one call from a seed to a dataset folder.

``simulate(out_dir, SimulationOptions(seed=0))`` lays out a route, drives it,
builds a street scene along it, renders Street View-style panoramas every
``pano_spacing_m`` and phone frames at ``frame_rate_hz``, simulates the IMU,
GNSS and ARKit-style poses, perturbs the panorama metadata and writes it all
in dataset format v1 (docs/dataset-format.md).

Each component draws from its own random stream, spawned from the seed, so
the same seed gives the same files, and changing one component's options
leaves the others' randomness unchanged.

Convention:
    Local ENU metres about ``origin``; headings clockwise from north; the
    phone camera's ground truth uses the virtual-camera angles, so that
    ``enu_from_cam = gsvloc.enu_from_virtual_cam(heading, pitch, roll)``.
"""

from __future__ import annotations

import concurrent.futures
import logging
import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

import gsvloc
from gsvloc.dataset import DatasetWriter
from gsvloc.geo import LocalFrame, wrap_deg
from gsvloc.progress import Progress
from gsvloc.readers import PanoramaTruth, quat_wxyz_from_rotation
from gsvloc._options import Options, check_number
from gsvloc.sim.sensors import (ArkitOptions, GpsOptions, ImuOptions, PanoramaErrorOptions, perturb_panoramas,
                                simulate_arkit, simulate_gps, simulate_imu)
from gsvloc.sim.trajectory import RouteOptions, drive, enu_from_body, make_route
from gsvloc.sim.world import (PHOTO_DIR_ENV, PHOTO_FILES, PROCEDURAL, World, WorldOptions, build_world, load_photos,
                              texture_source)
from gsvloc.types import FrameRecord, GeoPoses, PanoramaRecord

# Streams spawned from the seed, one per component (their order is part of the format of a seed).
_STREAMS = ("route", "world", "panoramas", "imu", "gps", "arkit", "metadata")
_CHECKPOINT_FRAMES = 100  # frames.csv is rewritten after every this many frames


@dataclass(frozen=True)
class SimulationOptions(Options):
    """Everything that shapes a simulated drive.

    Convention:
        Metres, seconds, degrees, pixels; WGS-84 origin.
    """

    seed: int = 0
    origin_lat_deg: float = 25.0478  # deg, WGS-84 origin of the local ENU frame
    origin_lon_deg: float = 121.5170  # deg
    origin_alt_m: float = 10.0  # m, ellipsoidal height of the ground at the origin
    pano_width: int = 2048  # px; height is width / 2 (up to 8192)
    pano_spacing_m: float = 10.0  # m along the route between panoramas
    pano_height_m: float = 2.5  # m, camera height of the capture car
    pano_lateral_offset_m: float = 1.5  # m, capture car's offset from the road centre, uniform in +-this
    pano_captured: str = "2019-05"  # capture date written to the metadata
    frame_width: int = 640  # px
    frame_height: int = 480  # px
    frame_hfov_deg: float = 60.0  # deg
    frame_rate_hz: float = 10.0  # Hz
    camera_height_m: float = 1.3  # m, dashboard camera above the ground
    camera_forward_m: float = 1.0  # m, camera ahead of the vehicle's reference point
    mount_yaw_deg: float = 0.0  # deg, camera heading relative to the vehicle (positive right)
    mount_pitch_deg: float = -2.0  # deg, camera pitch relative to the vehicle (positive up)
    frame_format: str = ".jpg"  # ".jpg" or ".png"
    pano_format: str = ".jpg"  # ".jpg" or ".png"
    num_threads: int = 0  # rendering threads; 0 uses OpenMP's default
    route: RouteOptions = field(default_factory=RouteOptions)
    world: WorldOptions = field(default_factory=WorldOptions)
    imu: ImuOptions = field(default_factory=ImuOptions)
    gps: GpsOptions = field(default_factory=GpsOptions)
    arkit: ArkitOptions = field(default_factory=ArkitOptions)
    panoramas: PanoramaErrorOptions = field(default_factory=PanoramaErrorOptions)

    def check(self) -> None:
        check_number(self, "seed", low=0, integer=True)
        check_number(self, "origin_lat_deg", low=-85.0, high=85.0)
        check_number(self, "origin_lon_deg", low=-180.0, high=180.0)
        check_number(self, "origin_alt_m", low=-500.0, high=9000.0)
        check_number(self, "pano_width", low=64, high=8192, integer=True)
        if self.pano_width % 2:
            raise ValueError(f"SimulationOptions: pano_width must be even (got {self.pano_width})")
        check_number(self, "pano_spacing_m", low=0.5)
        check_number(self, "pano_height_m", low=0.1)
        check_number(self, "pano_lateral_offset_m", low=0.0)
        check_number(self, "frame_width", low=16, high=8192, integer=True)
        check_number(self, "frame_height", low=16, high=8192, integer=True)
        check_number(self, "frame_hfov_deg", low=1.0, high=170.0)
        check_number(self, "frame_rate_hz", low=0.1, high=120.0)
        check_number(self, "camera_height_m", low=0.1)
        check_number(self, "camera_forward_m", low=-5.0, high=5.0)
        check_number(self, "mount_yaw_deg", low=-180.0, high=180.0)
        check_number(self, "mount_pitch_deg", low=-80.0, high=80.0)
        check_number(self, "num_threads", low=0, integer=True)
        for name in ("frame_format", "pano_format"):
            if getattr(self, name) not in (".jpg", ".png"):
                raise ValueError(f"SimulationOptions: {name} must be '.jpg' or '.png' (got {getattr(self, name)!r})")
        for sub in (self.route, self.imu, self.gps, self.arkit, self.panoramas, self.world):
            sub.check()

    @classmethod
    def from_dict(cls, values) -> SimulationOptions:
        """Build from a (JSON) dict; nested option groups are dicts too."""
        groups: dict[str, type[Options]] = {"route": RouteOptions, "imu": ImuOptions, "gps": GpsOptions,
                                            "arkit": ArkitOptions, "panoramas": PanoramaErrorOptions}
        values = dict(values)
        for name, kind in groups.items():
            if name in values and isinstance(values[name], dict):
                values[name] = kind.from_dict(values[name])
        if isinstance(values.get("world"), dict):
            values["world"] = WorldOptions(**values["world"])
        return cls(**values)



@dataclass(frozen=True)
class SimulationReport:
    """What :func:`simulate` wrote and how long each part took."""

    path: Path
    num_frames: int
    num_panoramas: int
    num_quads: int
    length_m: float
    duration_s: float
    timings_s: dict
    world: World = field(repr=False, compare=False)  # the scene, for checks against the images


def cam_from_device(mount_yaw_deg: float, mount_pitch_deg: float) -> np.ndarray:
    """Rotation taking device (FRD) vectors into the OpenCV camera frame for the given mount."""
    enu_from_cam = gsvloc.enu_from_virtual_cam(mount_yaw_deg, mount_pitch_deg, 0.0)
    return enu_from_cam.T @ enu_from_body(0.0)


def _progress(total: int, desc: str, enabled: bool) -> Progress:
    return Progress(total, desc, "img", enabled=enabled)


def camera_polyline(route_enu: np.ndarray, camera_forward_m: float) -> np.ndarray:
    """The ground-truth polyline of the camera: the route, carried on past its end by the camera's lead.

    The vehicle's reference point drives the route from end to end; a camera
    ``camera_forward_m`` ahead of it starts on the route and ends that far beyond its
    last vertex (a camera behind it starts before the first). The polyline covers
    both, so the truth itself is on it.

    Args:
        route_enu: (M, 2) or (M, 3) route vertices, ENU metres, M >= 2.
        camera_forward_m: the camera's lead along the vehicle's forward axis, metres.

    Returns:
        (M or M + 1, 2) vertices, east/north.
    """
    route = np.asarray(route_enu, float)[:, :2]
    if camera_forward_m == 0 or len(route) < 2:
        return route.copy()
    if camera_forward_m > 0:
        tangent = route[-1] - route[-2]
        return np.vstack([route, route[-1] + camera_forward_m * tangent / np.linalg.norm(tangent)])
    tangent = route[1] - route[0]
    return np.vstack([route[0] + camera_forward_m * tangent / np.linalg.norm(tangent), route])


def simulate(out_dir: str | os.PathLike[str], options: SimulationOptions = SimulationOptions(), *,
             progress: bool = True, photo_dir: str | os.PathLike[str] | None = None,
             log: Callable[[str], None] | None = None) -> SimulationReport:
    """Simulate a drive and write it as a dataset folder.

    Args:
        out_dir: the dataset folder to create; it must not exist or be empty.
        options: everything that shapes the drive (the seed included).
        progress: show progress bars (tqdm) while rendering.
        photo_dir: folder of the real photographs used for the unique facades, or
            ``"procedural"`` (:data:`gsvloc.sim.world.PROCEDURAL`) to draw them; None
            looks as :func:`gsvloc.sim.world.texture_source` says and draws them when
            it finds no photographs (and says so in one line). dataset.json records
            which (``generator.textures``).
        log: called with one line per stage, or None (then the line about drawn
            facades goes to the ``logging`` logger of this module).

    Returns:
        A report of what was written.

    Raises:
        ValueError: invalid options, or a photo folder given (photo_dir or
            $GSVLOC_PHOTO_DIR) that is missing or holds no photographs.
        FileExistsError: out_dir exists and is not empty.
    """
    options.check()
    say = log or (lambda line: None)
    source, photo_root = texture_source(photo_dir)  # before minutes of work: a bad folder fails now
    timings: dict[str, float] = {}
    t_start = time.perf_counter()
    streams = dict(zip(_STREAMS, (np.random.default_rng(s)
                                  for s in np.random.SeedSequence(options.seed).spawn(len(_STREAMS)))))
    frame = LocalFrame(options.origin_lat_deg, options.origin_lon_deg, options.origin_alt_m)

    route = make_route(options.route, streams["route"])
    trajectory = drive(route, options.route, streams["route"])
    say(f"route: {route.length_m:.0f} m, {len(route.turn_angles_deg)} turns, {len(route.stop_s)} stop(s), "
        f"drive {trajectory.duration_s:.1f} s")

    if source == PROCEDURAL and photo_dir is None and not os.environ.get(PHOTO_DIR_ENV):
        (log or logging.getLogger(__name__).info)(
            f"textures: procedural facades (no photographs found in ../shared/data; --photos DIR or "
            f"${PHOTO_DIR_ENV} uses a folder of them)")
    photos = load_photos(photo_root) if photo_root is not None else None
    textures: dict = {"source": source}
    if photo_root is not None:
        textures["photo_files"] = [name for name in PHOTO_FILES if (photo_root / name).is_file()]
    world = build_world(route.polyline_enu, streams["world"], photos, options.world, stop_s=list(route.stop_s))
    scene = world.scene
    timings["scene_s"] = time.perf_counter() - t_start
    unique = (f"{world.num_photo_textures} photo" if photos is not None
              else f"{world.num_procedural_textures} procedural")
    say(f"scene: {scene.num_quads} rectangles, {unique} and {world.num_window_textures} window-grid facades")

    camera = gsvloc.Camera.from_fov(options.frame_hfov_deg, options.frame_width, options.frame_height)
    device_to_cam = cam_from_device(options.mount_yaw_deg, options.mount_pitch_deg)
    writer = DatasetWriter(
        out_dir, camera=camera, enu_origin=frame,
        rates_hz={"frames": options.frame_rate_hz, "imu": options.imu.rate_hz, "gps": options.gps.rate_hz,
                  "arkit": options.frame_rate_hz},
        cam_from_device_quat_wxyz=quat_wxyz_from_rotation(device_to_cam),
        cam_from_device_translation_m=(0.0, 0.0, 0.0),
        noise={"imu": options.imu.to_dict(), "gps": options.gps.to_dict(), "arkit": options.arkit.to_dict(),
               "panoramas": options.panoramas.to_dict()},
        name=f"sim-seed-{options.seed}",
        generator={"name": "gsvloc simulate", "version": gsvloc.__version__, "seed": options.seed,
                   "options": options.to_dict(), "textures": textures})

    # Encode and write images on a worker thread while the next one renders.
    with concurrent.futures.ThreadPoolExecutor(max_workers=1) as pool:
        pending: list[concurrent.futures.Future] = []

        def submit(fn, *args):
            pending.append(pool.submit(fn, *args))
            while len(pending) > 4:
                pending.pop(0).result()

        # Panoramas along the route, from a capture car somewhere in the road.
        t0 = time.perf_counter()
        rng = streams["panoramas"]
        s_pano = np.arange(0.0, route.length_m, options.pano_spacing_m)
        xy = route.position_at(s_pano)
        heading = route.heading_deg_at(s_pano)
        h = np.radians(heading)
        left = np.stack([-np.cos(h), np.sin(h)], axis=1)  # unit vector to the left of travel
        offset = rng.uniform(-options.pano_lateral_offset_m, options.pano_lateral_offset_m, len(s_pano))
        pano_enu = np.column_stack([xy + left * offset[:, None], np.full(len(s_pano), options.pano_height_m)])
        pano_heading = wrap_deg(heading) % 360.0
        width, height = options.pano_width, options.pano_width // 2
        ids = [f"sim{options.seed:04d}p{i:05d}" for i in range(len(s_pano))]
        files = []
        with _progress(len(ids), "panoramas", progress) as bar:
            for i, pano_id in enumerate(ids):
                image = scene.render_panorama(width, height, pano_enu[i], float(pano_heading[i]),
                                              num_threads=options.num_threads)
                files.append(f"{pano_id}{options.pano_format}")
                submit(writer.write_panorama_image, pano_id, image, options.pano_format)
                bar.update()
        for future in pending:
            future.result()
        pending.clear()
        timings["panoramas_s"] = time.perf_counter() - t0

        lat, lon, alt = frame.to_geodetic(pano_enu)
        truth = [PanoramaRecord(pano_id, f, float(a), float(b), float(c), float(hd), 0.0, 0.0, options.pano_captured)
                 for pano_id, f, a, b, c, hd in zip(ids, files, lat, lon, alt, pano_heading)]
        noisy_enu, noisy_heading, outlier = perturb_panoramas(pano_enu, pano_heading, options.panoramas,
                                                              streams["metadata"])
        nlat, nlon, nalt = frame.to_geodetic(noisy_enu)
        noisy = [PanoramaRecord(pano_id, f, float(a), float(b), float(c), float(hd), 0.0, 0.0, options.pano_captured)
                 for pano_id, f, a, b, c, hd in zip(ids, files, nlat, nlon, nalt, noisy_heading)]
        writer.write_panoramas(noisy)
        writer.write_panoramas_truth(PanoramaTruth(truth, outlier))

        # Phone frames along the drive.
        t0 = time.perf_counter()
        t_frames = np.arange(0.0, trajectory.duration_s + 1e-9, 1.0 / options.frame_rate_hz)
        state = trajectory.state_at(t_frames)
        body = state.enu_from_body()
        cam_offset = np.array([options.camera_forward_m, 0.0, -options.camera_height_m])  # FRD
        cam_enu = state.position_enu + body @ cam_offset
        cam_heading = (state.heading_deg + options.mount_yaw_deg) % 360.0
        cam_pitch = np.full(len(t_frames), options.mount_pitch_deg)
        cam_roll = np.zeros(len(t_frames))
        enu_from_cam = np.stack([gsvloc.enu_from_virtual_cam(hd, p, r)
                                 for hd, p, r in zip(cam_heading, cam_pitch, cam_roll)])
        records = []
        with _progress(len(t_frames), "frames", progress) as bar:
            for i, t in enumerate(t_frames):
                image = scene.render_pinhole(camera, enu_from_cam[i], cam_enu[i], num_threads=options.num_threads)
                records.append(FrameRecord(i, float(t), f"{i:06d}{options.frame_format}"))
                submit(writer.write_frame_image, i, image, options.frame_format)
                bar.update()
                if (i + 1) % _CHECKPOINT_FRAMES == 0:
                    # An interrupted run keeps the frames written so far listed in frames.csv.
                    for future in pending:
                        future.result()
                    pending.clear()
                    writer.write_frames(records)
        for future in pending:
            future.result()
        timings["frames_s"] = time.perf_counter() - t0
    writer.write_frames(records)
    clat, clon, calt = frame.to_geodetic(cam_enu)
    writer.write_ground_truth(GeoPoses(np.arange(len(t_frames)), t_frames, clat, clon, calt, cam_heading, cam_pitch,
                                       cam_roll))
    plat, plon, _ = frame.to_geodetic(camera_polyline(route.polyline_enu, options.camera_forward_m))
    writer.write_polyline(np.column_stack([plat, plon]))

    t0 = time.perf_counter()
    imu, _ = simulate_imu(trajectory, options.imu, streams["imu"])
    writer.write_imu(imu)
    gps, _ = simulate_gps(trajectory, frame, options.gps, streams["gps"], antenna_frd_m=cam_offset)  # the phone's
    writer.write_gps(gps)
    arkit, _ = simulate_arkit(t_frames, cam_enu, enu_from_cam, options.arkit, streams["arkit"])
    writer.write_arkit(arkit)
    timings["sensors_s"] = time.perf_counter() - t0
    timings["total_s"] = time.perf_counter() - t_start
    say(f"wrote {len(records)} frames and {len(ids)} panoramas to {writer.path} in {timings['total_s']:.1f} s")
    return SimulationReport(writer.path, len(records), len(ids), scene.num_quads, float(route.length_m),
                            float(trajectory.duration_s), timings, world)
