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
