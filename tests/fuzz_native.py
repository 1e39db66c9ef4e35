"""A seeded fuzzer of the native core's entry points (run by tests/test_fuzz.py).

    python tests/fuzz_native.py ENTRY_POINT NUM_CASES SEED

Each case calls one entry point of ``gsvloc._core`` with arguments drawn from a
seeded generator: for each argument, either a plausible value (so that the call
gets past the first check and exercises what follows) or a hostile one: arrays of
random shapes, dtypes and strides, NaN, infinities and extreme values, random
bytes, wrong types, and objects made by ``__new__`` without a constructor. Before
each case the child prints ``case I``; after it, ``ok I NAME`` with the name of
the exception raised (``-`` for none). A crash leaves the last ``case I`` without
its ``ok``, so the parent knows which case to replay: the same entry point, seed
and case index draw the same arguments.
"""

from __future__ import annotations

import sys
from typing import Any, Callable

import numpy as np

import core_override  # noqa: F401  (first: it may swap in the sanitizer build of gsvloc._core)
import gsvloc
from gsvloc import _core

_DTYPES = (np.uint8, np.int8, np.uint16, np.int32, np.int64, np.float16, np.float32, np.float64, np.bool_,
           np.complex64, object)
_SCALARS = (0, -1, 1, 3, 2**31, -(2**31) - 1, 2**63, -(2**63), 2**64, float("nan"), float("inf"), float("-inf"),
            1e-300, 1e300, -1e300, 5e-324, True, None, "x", b"\x00", [], {}, (), object())


class Draw:
    """The random choices of one case."""

    def __init__(self, seed: int, case: int) -> None:
        self.rng = np.random.default_rng([seed, case])
        # One argument of the call (by the order they are drawn) is hostile, the others mostly plausible:
        # a call then gets past the checks of its other arguments.
        self._slot = 0
        self._hostile = int(self.rng.integers(0, 6))

    def chance(self, p: float) -> bool:
        return bool(self.rng.random() < p)

    def pick(self, options):
        return options[int(self.rng.integers(len(options)))]

    def scalar(self):
        return self.pick(_SCALARS) if self.chance(0.7) else float(self.rng.normal(0.0, 10.0 ** self.rng.integers(-3, 9)))

    def array(self, max_size: int = 4096) -> Any:
        ndim = int(self.rng.integers(0, 5))
        shape = tuple(int(self.pick((0, 1, 2, 3, 4, 5, 8, 16, 33, 64))) for _ in range(ndim))
        while int(np.prod(shape)) > max_size:
            shape = tuple(max(1, s // 2) for s in shape)
        return self.fill(shape, self.pick(_DTYPES))

    def fill(self, shape: tuple[int, ...], dtype) -> np.ndarray:
        kind = self.pick(("random", "zeros", "nan", "inf", "huge", "negative", "mixed"))
        if dtype is object:
            out = np.empty(shape, object)
            out.flat[:] = [self.scalar() for _ in range(out.size)]
            return out
        values = self.rng.normal(0.0, 100.0, shape)
        if kind == "zeros":
            values = np.zeros(shape)
        elif kind == "nan":
            values[...] = np.nan
        elif kind == "inf":
            values[...] = np.inf
        elif kind == "huge":
            values[...] = 1e308
        elif kind == "negative":
            values = -np.abs(values) - 1.0
        elif kind == "mixed" and values.size:
            values.flat[self.rng.integers(values.size, size=max(1, values.size // 4))] = self.pick((np.nan, np.inf, -1e300))
        with np.errstate(all="ignore"):
            if np.issubdtype(np.dtype(dtype), np.integer) or dtype is np.bool_:
                values = np.nan_to_num(values, nan=0.0, posinf=1e18, neginf=-1e18)
                info = np.iinfo(np.dtype(dtype)) if dtype is not np.bool_ else None
                if info is not None:
                    values = np.clip(values, info.min, info.max)
            out = np.asarray(values).astype(dtype)
        if out.ndim >= 1 and out.shape[0] > 1 and self.chance(0.2):
            out = out[::2]  # a strided view
        if out.ndim >= 2 and self.chance(0.2):
            out = out.swapaxes(0, 1)  # a transposed, non-contiguous view
        return out

    def image(self, plausible: bool) -> Any:
        if not plausible:
            return self.array()
        h, w = int(self.pick((1, 2, 16, 32, 48, 64))), int(self.pick((1, 2, 16, 32, 64, 96, 128)))
        shape = (h, w) if self.chance(0.5) else (h, w, int(self.pick((1, 3, 4))))
        return self.rng.integers(0, 256, shape).astype(self.pick((np.uint8, np.uint8, np.float32)))

    def value(self, plausible: Callable[[], Any], p_plausible: float = 0.9) -> Any:
        slot, self._slot = self._slot, self._slot + 1
        if slot != self._hostile and self.chance(p_plausible):
            return plausible()
        roll = self.rng.random()
        if roll < 0.45:
            return self.array()
        if roll < 0.8:
            return self.scalar()
        if roll < 0.9:
            return self.unconstructed()
        return bytes(self.rng.integers(0, 256, int(self.rng.integers(0, 200))).astype(np.uint8))

    def unconstructed(self) -> Any:
        cls = self.pick((_core.Camera, _core.Features, _core.Matches, _core.KvldPyramid, _core.SiftOptions,
                         _core.BundleOptions, _core.Scene, _core.LocalBundle, _core.BundleInit))
        return cls.__new__(cls)

    # Plausible values of the core's types.
    def camera(self) -> Any:
        if self.chance(0.8):
            return _core.Camera.from_fov(float(self.pick((1.0, 60.0, 90.0, 170.0))), int(self.pick((1, 16, 64))),
                                         int(self.pick((1, 16, 48))))
        return _core.Camera(self.scalar(), self.scalar(), self.scalar(), self.scalar(), self.scalar(), self.scalar())

    def features(self) -> Any:
        if self.chance(0.5):
            return _core.extract_features(_textured(self.rng, (48, 64)))
        n = int(self.pick((0, 1, 5, 40)))
        return _core.Features(self.rng.normal(20.0, 10.0, (n, 2)), np.abs(self.rng.normal(2.0, 1.0, n)),
                              self.rng.normal(0.0, 2.0, n), self.rng.random(n), self.rng.random((n, 128)))

    def matches(self, n: int = 40) -> Any:
        k = int(self.pick((0, 1, 8, 50, 400)))
        return _core.Matches(self.rng.integers(-1 if self.chance(0.05) else 0, n, (k, 2)), self.rng.random(k))

    def rotations(self, n: int) -> np.ndarray:
        out = np.stack([_core.enu_from_pano(float(h)) for h in self.rng.uniform(0, 360, n)]) if n else np.zeros((0, 3, 3))
        return out if self.chance(0.9) else out * 2.0

    def options(self, cls) -> Any:
        if self.chance(0.5):
            return None
        fields = list(cls().to_dict())
        values = {}
        for _ in range(int(self.rng.integers(1, 4))):
            name = self.pick(fields) if self.chance(0.9) else "no_such_field"
            values[name] = self.scalar() if self.chance(0.6) else cls().to_dict().get(name, 0)
        return values if self.chance(0.5) else _construct(cls, values)


def _textured(rng, shape) -> np.ndarray:
    """A blurred random image: SIFT finds features in it (in white noise it finds hardly any)."""
    import cv2

    return cv2.GaussianBlur(rng.integers(0, 256, shape).astype(np.uint8), (0, 0), 1.5)


def _construct(cls, values):
    try:
        return cls(**values)
    except (ValueError, TypeError):
        return cls()


def _kvld_case(d: Draw):
    image_a, image_b = d.image(d.chance(0.9)), d.image(d.chance(0.9))
    pyr = lambda image: _core.KvldPyramid(image) if d.chance(0.9) else d.unconstructed()  # noqa: E731
    def call():
        a, b = d.value(d.features), d.value(d.features)
        n = min(len(a), len(b)) if isinstance(a, _core.Features) and isinstance(b, _core.Features) else 40
        return _core.kvld_filter(pyr(image_a), pyr(image_b), a, b, d.value(lambda: d.matches(max(n, 1))),
                                 d.options(_core.KvldOptions))
    return call


def _bundle(d: Draw):
    num_panos, num_obs, num_tracks = int(d.pick((0, 1, 2, 4))), int(d.pick((0, 3, 20))), int(d.pick((0, 2, 8)))
    centers = d.value(lambda: d.rng.normal(0.0, 10.0, (num_panos, 3)))
    rotations = d.value(lambda: d.rotations(num_panos))
    pixels = d.value(lambda: d.rng.uniform(0.0, 64.0, (num_tracks, 2)))
    obs_track = d.value(lambda: d.rng.integers(0, max(num_tracks, 1), num_obs))
    obs_pano = d.value(lambda: d.rng.integers(0, max(num_panos, 1), num_obs))
    bearings = d.value(lambda: d.rng.normal(0.0, 1.0, (num_obs, 3)))
    return _core.LocalBundle(d.value(d.camera, 0.8), centers, rotations, pixels, obs_track, obs_pano, bearings,
                             d.value(lambda: d.rng.normal(0.0, 5.0, 3)), d.value(lambda: 5.0))


def _bundle_case(d: Draw):
    def call():
        bundle = _bundle(d)
        options = d.options(_core.BundleOptions)
        if d.chance(0.5):
            init = bundle.initialize(options)
            return bundle.solve_from(init if d.chance(0.9) else d.unconstructed(), options)
        return bundle.solve(d.value(lambda: np.eye(3)), d.value(lambda: np.zeros(3)),
                            d.value(lambda: d.rng.normal(0.0, 10.0, (bundle.num_tracks, 3))), None, options)
    return call


def _scene_case(d: Draw):
    def call():
        scene = _core.Scene()
        if d.chance(0.8):
            scene.add_texture(d.image(d.chance(0.8)))
        scene.add_quad(d.value(lambda: np.zeros(3)), d.value(lambda: np.array([1.0, 0, 0])),
                       d.value(lambda: np.array([0, 0, 1.0])), d.value(lambda: 0), d.value(lambda: 1.0))
        if d.chance(0.5):
            return scene.render_panorama(d.value(lambda: 32), d.value(lambda: 16), d.value(lambda: np.zeros(3)))
        if d.chance(0.5):
            return scene.intersect(d.value(lambda: np.zeros((4, 3))), d.value(lambda: d.rng.normal(0, 1, (4, 3))))
        return scene.render_pinhole(d.value(d.camera), d.value(lambda: np.eye(3)), d.value(lambda: np.zeros(3)))
    return call


def _features_ctor(d: Draw):
    n = int(d.pick((0, 1, 5)))
    return lambda: _core.Features(d.value(lambda: np.zeros((n, 2))), d.value(lambda: np.ones(n)),
                                  d.value(lambda: np.zeros(n)), d.value(lambda: np.ones(n)),
                                  d.value(lambda: np.zeros((n, 128))))


def _deserialize(d: Draw):
    data = d.features().serialize() if d.chance(0.5) else b""
    if data and d.chance(0.8):  # corrupt it: flip, cut or extend
        buf = bytearray(data)
        roll = d.rng.random()
        if roll < 0.4:
            for i in d.rng.integers(0, len(buf), int(d.rng.integers(1, 8))):
                buf[i] = int(d.rng.integers(0, 256))
        elif roll < 0.7:
            buf = buf[: int(d.rng.integers(0, len(buf)))]
        else:
            buf += bytes(d.rng.integers(0, 256, 16).astype(np.uint8))
        data = bytes(buf)
    elif not data:
        data = bytes(d.rng.integers(0, 256, int(d.rng.integers(0, 300))).astype(np.uint8))
    return lambda: _core.Features.deserialize(data)


def _setstate(d: Draw):
    def call():
        obj = d.pick((d.camera(), _core.SiftOptions(), _core.BundleOptions(), d.features()))
        state = obj.__getstate__()
        if isinstance(state, bytes) and d.chance(0.7):
            state = bytes(b ^ int(d.rng.integers(0, 256)) if d.chance(0.05) else b for b in state)
        elif isinstance(state, tuple) and d.chance(0.7):
            state = tuple(d.value(lambda v=v: v) for v in state)
        elif isinstance(state, dict) and d.chance(0.7):
            state = {k: d.value(lambda v=v: v) for k, v in state.items()}
        fresh = type(obj).__new__(type(obj))
        fresh.__setstate__(d.value(lambda: state, 0.95))
        return repr(fresh)
    return call


ENTRY_POINTS: dict[str, Callable[[Draw], Callable[[], Any]]] = {
    "Camera": lambda d: lambda: _core.Camera(*[d.value(lambda: 100.0, 0.7) for _ in range(4)],
                                             d.value(lambda: 64, 0.7), d.value(lambda: 48, 0.7)),
    "Camera.from_fov": lambda d: lambda: _core.Camera.from_fov(d.value(lambda: 60.0), d.value(lambda: 64),
                                                               d.value(lambda: 48)),
    "backproject": lambda d: lambda: _core.backproject(d.image(d.chance(0.7)), d.value(d.camera, 0.8),
                                                       d.value(lambda: 10.0), d.value(lambda: 0.0),
                                                       d.value(lambda: 0.0), d.value(lambda: 0.0)),
    "enu_direction_from_pano_pixel": lambda d: lambda: _core.enu_direction_from_pano_pixel(
        d.value(lambda: d.rng.uniform(0, 64, (5, 2))), d.value(lambda: 64), d.value(lambda: 32), d.value(lambda: 0.0)),
    "pano_pixel_from_enu_direction": lambda d: lambda: _core.pano_pixel_from_enu_direction(
        d.value(lambda: d.rng.normal(0, 1, (5, 3))), d.value(lambda: 64), d.value(lambda: 32), d.value(lambda: 0.0)),
    "enu_from_pano": lambda d: lambda: _core.enu_from_pano(d.value(lambda: 10.0), d.value(lambda: 1.0),
                                                           d.value(lambda: 1.0)),
    "enu_from_virtual_cam": lambda d: lambda: _core.enu_from_virtual_cam(d.value(lambda: 10.0), d.value(lambda: 1.0),
                                                                         d.value(lambda: 1.0)),
    "geodesy": lambda d: lambda: d.pick((
        lambda: _core.enu_from_geodetic(d.value(lambda: np.array([[50.1, 8.6, 100.0]])),
                                        d.value(lambda: np.array([50.0, 8.5, 0.0]))),
        lambda: _core.geodetic_from_enu(d.value(lambda: d.rng.normal(0, 1e3, (4, 3))),
                                        d.value(lambda: np.array([50.0, 8.5, 0.0]))),
        lambda: _core.ecef_from_geodetic(d.value(lambda: np.array([[50.1, 8.6, 100.0]]))),
        lambda: _core.geodetic_from_ecef(d.value(lambda: np.array([[4e6, 6e5, 4.8e6]]))),
    ))(),
    "extract_features": lambda d: lambda: _core.extract_features(d.image(d.chance(0.7)), d.options(_core.SiftOptions)),
    "match_features": lambda d: lambda: _core.match_features(d.value(d.features, 0.8), d.value(d.features, 0.8),
                                                             d.options(_core.MatchOptions)),
    "MatchIndex": lambda d: lambda: _core.match_features(
        d.value(lambda: _core.MatchIndex(d.features()), 0.9), d.value(d.features, 0.8),
        d.options(_core.MatchOptions)),
    "Features": _features_ctor,
    "Features.deserialize": _deserialize,
    "Matches": lambda d: lambda: _core.Matches(d.value(lambda: np.zeros((3, 2), np.int64)),
                                               d.value(lambda: np.zeros(3))),
    "KvldPyramid": lambda d: lambda: _core.KvldPyramid(d.image(d.chance(0.6))),
    "kvld_filter": _kvld_case,
    "estimate_camera_pose": lambda d: lambda: _core.estimate_camera_pose(
        d.value(lambda: d.rng.normal(0, 10, (12, 3))), d.value(lambda: d.rng.uniform(0, 64, (12, 2))),
        d.value(d.camera, 0.8), d.options(_core.PnpOptions)),
    "refine_relative_motion": lambda d: lambda: _core.refine_relative_motion(
        d.value(lambda: d.rotations(1)[0]), d.value(lambda: d.rng.normal(0, 1, 3)),
        d.value(lambda: d.rng.uniform(0, 64, (12, 2))), d.value(lambda: d.rng.uniform(0, 64, (12, 2))),
        d.value(d.camera, 0.8), d.value(lambda: 1.0), d.value(lambda: 10)),
    "triangulate_from_panoramas": lambda d: lambda: _core.triangulate_from_panoramas(
        d.value(lambda: d.rng.normal(0, 10, (3, 3))), d.value(lambda: d.rotations(3)),
        d.value(lambda: d.rng.normal(0, 1, (3, 3))), d.options(_core.TriangulationOptions)),
    "LocalBundle": _bundle_case,
    "Scene": _scene_case,
    "options": lambda d: lambda: d.pick((_core.SiftOptions, _core.MatchOptions, _core.KvldOptions, _core.PnpOptions,
                                         _core.TriangulationOptions, _core.BundleOptions))(
        **{d.pick(("max_features", "ratio", "k", "tukey_c", "num_threads", "seed", "sigma", "confidence")):
           d.scalar()}).check(),
    "__setstate__": _setstate,
}

# What a call may raise: anything else (or a crash) is a defect.
ALLOWED = (ValueError, TypeError, gsvloc.GsvlocError)


def main(argv: list[str]) -> int:
    name, num_cases, seed = argv[0], int(argv[1]), int(argv[2])
    make = ENTRY_POINTS[name]
    for case in range(num_cases):
        print(f"case {case}", flush=True)
        outcome = "-"
        try:
            make(Draw(seed, case))()
        except ALLOWED as exc:
            outcome = type(exc).__name__
        except Exception as exc:  # reported by the parent as a defect
            outcome = f"UNEXPECTED {type(exc).__name__}: {str(exc)[:300]}"
        print(f"ok {case} {outcome}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
