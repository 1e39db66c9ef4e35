"""The core's options classes and their nesting in LocalizeOptions: one name and one default per field."""

import copy
import json
import pickle

import numpy as np
import pytest

import gsvloc
from gsvloc.localize.options import MOVED, STAGE_OPTIONS

pytestmark = pytest.mark.bindings

CORE_OPTIONS = (gsvloc.SiftOptions, gsvloc.MatchOptions, gsvloc.KvldOptions, gsvloc.BundleOptions,
                gsvloc.PnpOptions, gsvloc.TriangulationOptions)


@pytest.mark.parametrize("cls", CORE_OPTIONS, ids=lambda c: c.__name__)
def test_core_options_are_documented_values(cls):
    default = cls()
    fields = default.to_dict()
    assert fields, cls.__name__
    for name in fields:
        doc = getattr(cls, name).__doc__
        assert doc and len(doc) > 10, f"{cls.__name__}.{name} has no docstring"
    json.dumps(fields)
    assert cls(**fields) == default
    assert copy.deepcopy(default) == default and pickle.loads(pickle.dumps(default)) == default
    assert repr(default).startswith(f"{cls.__name__}({next(iter(fields))}=")
    changed = cls(**fields)
    name = next(n for n, v in fields.items() if isinstance(v, (int, float)) and not isinstance(v, bool))
    setattr(changed, name, getattr(changed, name) + 1)
    assert changed != default
    with pytest.raises(TypeError, match=f"{cls.__name__}: unknown option 'x{name}'; the closest field is '{name}'"):
        cls(**{f"x{name}": 1})
    default.check()


def test_core_functions_take_one_options_argument():
    sift = gsvloc.SiftOptions(max_features=-1)
    image = np.zeros((32, 32), np.uint8)
    with pytest.raises(ValueError, match="max_features"):
        gsvloc.extract_features(image, sift)
    with pytest.raises(ValueError, match="max_features"):
        gsvloc.extract_features(image, {"max_features": -1})
    with pytest.raises(TypeError, match="closest field is 'max_features'"):
        gsvloc.extract_features(image, {"max_feature": 10})
    with pytest.raises(TypeError, match="options must be a MatchOptions"):
        f = gsvloc.extract_features(image)
        gsvloc.match_features(f, f, 0.8)
    camera = gsvloc.Camera.from_fov(60, 640, 480)
    result = gsvloc.estimate_camera_pose(np.zeros((3, 3)), np.zeros((3, 2)), camera, {"min_inliers": 4})
    assert result.status == "too_few_points"
    with pytest.raises(ValueError, match="min_parallax_deg"):
        gsvloc.triangulate_from_panoramas(np.zeros((2, 3)), np.stack([np.eye(3)] * 2), np.eye(3)[:2],
                                          gsvloc.TriangulationOptions(min_parallax_deg=-1.0))


def test_localize_options_nest_the_stage_options():
    options = gsvloc.LocalizeOptions(bundle={"tukey_c": 4.0}, matching={"ratio": 0.8})
    options.check()
    defaults = gsvloc.LocalizeOptions()
    # A dict is applied over localize_frame's defaults, which differ from the classes' own.
    assert options.bundle.tukey_c == 4.0 and options.bundle.pixel_sigma_px == defaults.bundle.pixel_sigma_px == 1.5
    assert gsvloc.BundleOptions().pixel_sigma_px == 2.0
    assert options.matching.ratio == 0.8 and options.matching.cross_check is True
    assert options.sift == defaults.sift and options.sift.root_sift is True
    # An instance is used as given, and copied: changing the caller's object changes nothing here.
    kvld = gsvloc.KvldOptions(k=2)
    with_kvld = gsvloc.LocalizeOptions(kvld=kvld)
    kvld.k = 5
    assert with_kvld.kvld.k == 2
    # Round trip through JSON.
    values = json.loads(json.dumps(options.to_dict()))
    assert values["bundle"]["tukey_c"] == 4.0
    assert gsvloc.LocalizeOptions.from_dict(values) == options
    assert set(STAGE_OPTIONS) == {"sift", "matching", "kvld", "bundle"}


def test_localize_options_refuse_old_names_and_per_frame_fields():
    for old, new in MOVED.items():
        with pytest.raises(TypeError, match=f"'{old}' is now '{new}'"):
            gsvloc.LocalizeOptions(**{old: 1})
    with pytest.raises(TypeError, match="closest field is 'tukey_c'"):
        gsvloc.LocalizeOptions(bundle={"tukey": 1.0})
    with pytest.raises(TypeError, match="bundle must be a gsvloc.BundleOptions"):
        gsvloc.LocalizeOptions(bundle=3)
    for stage, key, value in (("matching", "seed", 3), ("kvld", "num_threads", 2), ("bundle", "fix_panoramas", True),
                              ("bundle", "bearing_sigma_rad", 0.01)):
        with pytest.raises(ValueError, match=f"LocalizeOptions.{stage} sets {key}"):
            gsvloc.LocalizeOptions(**{stage: {key: value}}).check()
    with pytest.raises(ValueError, match="LocalizeOptions.bundle: .*tukey_c"):
        gsvloc.LocalizeOptions(bundle={"tukey_c": -1.0}).check()
    camera = gsvloc.Camera.from_fov(60, 640, 480)
    per_frame = gsvloc.LocalizeOptions(method="fixed", seed=7).bundle_options(camera)
    assert per_frame.fix_panoramas and per_frame.seed == 7
    assert per_frame.bearing_sigma_rad == pytest.approx(1.5 / camera.fx)
