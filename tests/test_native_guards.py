"""Native objects cannot be used unconstructed, and pickle at every protocol (or refuse to)."""

import copy
import pickle
import subprocess
import sys
import textwrap

import numpy as np
import pytest

import gsvloc
from gsvloc import _core

pytestmark = pytest.mark.bindings

BOUND = sorted(name for name in dir(_core) if isinstance(getattr(_core, name), type)
               and not issubclass(getattr(_core, name), BaseException))

# Each access on a __new__ instance, in a child process: a crash there is a failed test, not a dead suite.
_PROBE = textwrap.dedent("""
    import json, sys
    from gsvloc import _core
    cls = getattr(_core, sys.argv[1])
    obj = cls.__new__(cls)
    outcomes = {}
    for name in sorted(vars(cls)):
        if name.startswith("__") and name not in ("__repr__", "__eq__", "__getstate__", "__len__", "__copy__"):
            continue
        attr = getattr(type(obj), name)
        try:
            value = getattr(obj, name)
            if callable(value) and not isinstance(attr, (staticmethod, classmethod)) and name != "__eq__":
                value()
            outcomes[name] = "returned"
        except TypeError as exc:
            outcomes[name] = "refused" if "never constructed" in str(exc) else "TypeError"
        except Exception as exc:
            outcomes[name] = type(exc).__name__
    print(json.dumps(outcomes))
""")


def test_every_class_is_checked():
    assert {"Camera", "Features", "Matches", "KvldPyramid", "KvldResult", "Scene", "LocalBundle", "BundleResult",
            "SiftOptions", "BundleOptions"} <= set(BOUND)


@pytest.mark.parametrize("name", BOUND)
def test_an_unconstructed_instance_is_refused_not_read(name):
    import json

    run = subprocess.run([sys.executable, "-c", _PROBE, name], capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, f"{name}: the probe died with {run.returncode}\n{run.stderr[-2000:]}"
    outcomes = json.loads(run.stdout)
    cls = getattr(_core, name)
    # Every property and method that reads the instance refuses it: nothing returns a value read from garbage.
    readers = [k for k, v in vars(cls).items() if isinstance(v, property)]
    assert readers, f"{name} has no properties to probe"
    assert {k: outcomes[k] for k in readers} == {k: "refused" for k in readers}
    assert all(v in ("refused", "TypeError", "returned") for v in outcomes.values()), outcomes


def test_constructing_after_new_works():
    camera = gsvloc.Camera.__new__(gsvloc.Camera)
    with pytest.raises(TypeError, match="gsvloc.Camera was created by __new__ and never constructed"):
        camera.fx
    camera.__init__(500.0, 500.0, 319.5, 239.5, 640, 480)
    assert camera.fx == 500.0


def _features():
    rng = np.random.default_rng(0)
    return gsvloc.extract_features((rng.random((96, 96)) * 255).astype(np.uint8))


@pytest.mark.parametrize("protocol", range(pickle.HIGHEST_PROTOCOL + 1))
def test_pickle_round_trips_at_every_protocol(protocol):
    camera = gsvloc.Camera.from_fov(60.0, 640, 480)
    assert pickle.loads(pickle.dumps(camera, protocol)) == camera
    options = gsvloc.KvldOptions(max_retries=7)
    assert pickle.loads(pickle.dumps(options, protocol)) == options
    features = _features()
    back = pickle.loads(pickle.dumps(features, protocol))
    np.testing.assert_array_equal(back.xy, features.xy)
    np.testing.assert_array_equal(back.descriptors, features.descriptors)


def test_classes_without_state_refuse_pickling_and_copying():
    pyramid = gsvloc.KvldPyramid(np.zeros((64, 64), np.uint8))
    for attempt in (lambda: pickle.dumps(pyramid, 0), lambda: pickle.dumps(pyramid), lambda: copy.copy(pyramid),
                    pyramid.__reduce__):
        with pytest.raises(TypeError, match="gsvloc.KvldPyramid cannot be pickled or copied"):
            attempt()
    assert len(copy.copy(_features())) == len(_features())


def _textured(seed=0, shape=(480, 640)):
    import cv2

    rng = np.random.default_rng(seed)
    return cv2.GaussianBlur((rng.random(shape) * 255).astype(np.uint8), (0, 0), 2)


def test_kvld_bounds_the_matches_each_feature_takes_part_in():
    image = _textured()
    features = gsvloc.extract_features(image)
    n = 80  # every one of 80 features matched to every one of 80: 6,400 many-to-many matches
    pairs = np.array([(i, j) for i in range(n) for j in range(n)], np.int64)
    matches = gsvloc.Matches(pairs, np.zeros(len(pairs), np.float32))
    pyramid = gsvloc.KvldPyramid(image)
    result = gsvloc.kvld_filter(pyramid, pyramid, features, features, matches,
                                gsvloc.KvldOptions(max_matches_per_feature=16))
    kept = np.asarray(result.kept, bool)
    assert kept.shape == (len(pairs),)
    # Only each feature's first 16 matches reach the graph: (i, j) with j < 16 for i < 16, and so on.
    assert not kept[(pairs[:, 1] >= 16 * (pairs[:, 0] // 16 + 1)) | (pairs[:, 1] < 16 * (pairs[:, 0] // 16))].any()
    assert np.isnan(np.asarray(result.score)[~kept]).all()
    with pytest.raises(ValueError, match="max_matches_per_feature must be >= 1"):
        gsvloc.kvld_filter(pyramid, pyramid, features, features, matches,
                           gsvloc.KvldOptions(max_matches_per_feature=0))


# The child starts with Python's own Ctrl-C handling whatever it inherits: a parent (a test runner that ran Ray
# or a batch) may have left SIGINT ignored or blocked, which exec passes on.
_INTERRUPTED = textwrap.dedent("""
    import os, signal, threading, numpy as np, cv2, gsvloc
    signal.signal(signal.SIGINT, signal.default_int_handler)
    signal.pthread_sigmask(signal.SIG_UNBLOCK, [signal.SIGINT])
    rng = np.random.default_rng(0)
    image = cv2.GaussianBlur((rng.random((480, 640)) * 255).astype(np.uint8), (0, 0), 2)
    features = gsvloc.extract_features(image)
    pairs = np.array([(i, j) for i in range(80) for j in range(80)], np.int64)
    matches = gsvloc.Matches(pairs, np.zeros(len(pairs), np.float32))
    pyramid = gsvloc.KvldPyramid(image)
    threading.Timer(0.5, lambda: os.kill(os.getpid(), signal.SIGINT)).start()
    try:  # unbounded, this takes minutes
        gsvloc.kvld_filter(pyramid, pyramid, features, features, matches,
                           gsvloc.KvldOptions(max_matches_per_feature=100000))
        print("finished")
    except KeyboardInterrupt:
        print("interrupted")
""")


def test_ctrl_c_stops_a_long_native_loop():
    run = subprocess.run([sys.executable, "-c", _INTERRUPTED], capture_output=True, text=True, timeout=90)
    assert run.returncode == 0 and run.stdout.strip() == "interrupted", run.stdout + run.stderr[-2000:]


def test_options_that_would_run_for_hours_or_fail_inside_opencv_are_refused():
    image = _textured(shape=(128, 128))
    for bad, message in ((dict(sigma=1e-300), "sigma must be in \\[0.1, 10\\]"),
                         (dict(edge_threshold=1e300), "edge_threshold must be in \\[1, 1e6\\]")):
        with pytest.raises(ValueError, match=message):
            gsvloc.extract_features(image, gsvloc.SiftOptions(**bad))
    with pytest.raises(ValueError, match="max_iterations must be in \\[1, 100000\\]"):
        gsvloc.PnpOptions(max_iterations=2**31 - 1).check()
    with pytest.raises(ValueError, match="max_iterations must be in \\[1, 1000\\]"):
        gsvloc.BundleOptions(max_iterations=10**6).check()
    gsvloc.BundleOptions(num_threads=0).check()  # 0 is OpenMP's default, as in every other stage


def test_a_bad_camera_state_names_the_field():
    camera = gsvloc.Camera.__new__(gsvloc.Camera)
    with pytest.raises(ValueError, match="Camera.__setstate__: fx must be a number \\(got str\\)"):
        camera.__setstate__(("a", 1.0, 2.0, 3.0, 4, 5))
    with pytest.raises(ValueError, match="width must be an int \\(got float\\)"):
        camera.__setstate__((1.0, 1.0, 2.0, 3.0, 4.5, 5))
    with pytest.raises(ValueError, match="got 2 values"):
        camera.__setstate__((1.0, 2.0))
    camera.__setstate__((500.0, 500.0, 319.5, 239.5, 640, 480))
    assert camera.width == 640
