"""Packaging, the native module's presence, and the command line."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

import gsvloc
from gsvloc import cli

from conftest import TAIPEI_PANO, shared_file

pytestmark = [pytest.mark.bindings, pytest.mark.cli, pytest.mark.realdata]


def test_build_info_reports_every_native_library():
    info = gsvloc.build_info()
    assert set(info) == {"gsvloc", "build", "eigen", "ceres", "opencv", "flann", "geographiclib", "openmp",
                         "compiler"}
    assert info["build"] in ("system", "portable")  # Debian's shared libraries, or the wheel's static ones
    for key in ("gsvloc", "eigen", "ceres", "opencv", "flann", "geographiclib"):
        major = info[key].split(".")[0]
        assert major.isdigit(), (key, info[key])
    assert info["gsvloc"] == gsvloc.__version__
    assert int(info["ceres"].split(".")[0]) >= 2  # TukeyLoss, bounds and Manifolds


def test_import_without_the_native_module_says_how_to_build():
    blocker = (
        "import sys, importlib.abc\n"
        "class Block(importlib.abc.MetaPathFinder):\n"
        "    def find_spec(self, name, path, target=None):\n"
        "        if name == 'gsvloc._core':\n"
        "            raise ImportError('No module named gsvloc._core')\n"
        "sys.meta_path.insert(0, Block())\n"
        "import gsvloc\n"
    )
    proc = subprocess.run([sys.executable, "-c", blocker], capture_output=True, text=True)
    assert proc.returncode != 0
    assert "ImportError" in proc.stderr
    assert "scripts/dev.sh" in proc.stderr and "pip install ." in proc.stderr


def test_package_ships_type_information():
    import ast

    package = Path(gsvloc.__file__).parent
    assert (package / "py.typed").is_file()
    stub = ast.parse((package / "_core.pyi").read_text())
    stubbed = {node.name for node in stub.body if isinstance(node, (ast.FunctionDef, ast.ClassDef))}
    public = {name for name in dir(gsvloc._core) if not name.startswith("_")}
    assert stubbed == public  # the stub neither misses nor invents a name


def test_core_stub_is_generated_from_the_module():
    # scripts/gen_stubs.py --check regenerates the stub with pybind11-stubgen and compares.
    script = Path(__file__).resolve().parents[1] / "scripts" / "gen_stubs.py"
    done = subprocess.run([sys.executable, str(script), "--check"], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr


def test_views_renders_views(tmp_path):
    out = tmp_path / "views"
    code = cli.main(["views", "--quiet", "--pano", str(shared_file(TAIPEI_PANO)), "--out", str(out), "--size", "160x90"])
    assert code == 0
    meta = json.loads((out / "views.json").read_text())
    assert len(meta["views"]) == len(cli.DEMO_VIEWS)
    assert meta["pano_size"] == [6656, 3328]
    pano = cv2.imread(str(TAIPEI_PANO), cv2.IMREAD_COLOR)
    camera = gsvloc.Camera.from_fov(90.0, 160, 90)
    for view in meta["views"]:
        image = cv2.imread(str(out / view["file"]), cv2.IMREAD_COLOR)
        assert image.shape == (90, 160, 3)
        want = gsvloc.backproject(pano, camera, view["heading_deg"], view["pitch_deg"], view["roll_deg"])
        np.testing.assert_array_equal(image, want)  # PNG is lossless
    assert cv2.imread(str(out / "contact_sheet.jpg")) is not None
    assert not list(out.glob(".*.tmp"))  # no temporary file left behind


def run_cli(*args: str) -> subprocess.CompletedProcess:
    exe = Path(sys.executable).with_name("gsvloc")
    cmd = [str(exe)] if exe.exists() else [sys.executable, "-m", "gsvloc"]
    return subprocess.run(cmd + list(args), capture_output=True, text=True, env={**os.environ, "OMP_NUM_THREADS": "1"})


def test_cli_help_and_version():
    proc = run_cli("--help")
    assert proc.returncode == 0 and "demo" in proc.stdout
    proc = run_cli("views", "--help")
    assert proc.returncode == 0 and "--pano" in proc.stdout
    for command in ("demo", "simulate", "import", "run", "evaluate", "table", "bench"):
        proc = run_cli(command, "--help")
        assert proc.returncode == 0 and "--quiet" in proc.stdout and "--verbose" in proc.stdout, command
    proc = run_cli("--version")
    assert proc.returncode == 0 and gsvloc.__version__ in proc.stdout


@pytest.mark.parametrize(
    "args, fragment",
    [
        (["views", "--pano", "/nonexistent/pano.jpg"], "no such file"),
        (["views", "--pano", __file__], "cannot decode"),
        (["views", "--pano", str(TAIPEI_PANO), "--hfov-deg", "200"], "hfov_deg must be finite and in (0, 180)"),
        (["views", "--pano", str(TAIPEI_PANO), "--size", "12x"], "expected WIDTHxHEIGHT"),
    ],
)
def test_cli_user_errors_are_clean(tmp_path, args, fragment):
    proc = run_cli(*args, "--out", str(tmp_path))
    assert proc.returncode == 2
    assert fragment in proc.stderr
    assert "Traceback" not in proc.stderr
