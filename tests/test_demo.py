"""`gsvloc demo` end to end at a reduced size: simulate, import, localize, evaluate, report."""

from __future__ import annotations

import json
import xml.etree.ElementTree as ET

import pytest

from gsvloc import cli

from conftest import SHARED_DATA

pytestmark = [pytest.mark.cli, pytest.mark.realdata]


def test_demo_runs_end_to_end(tmp_path, capsys):
    out = tmp_path / "gsvloc-demo"
    args = ["demo", "--out", str(out), "--length-m", "200", "--pano-size", "2048", "--photos", str(SHARED_DATA)]
    assert cli.main(args) == 0
    printed = capsys.readouterr().out
    for name in ("GPS alone", "street view alone", "fused"):
        assert name in printed
    run = out / "run"
    summary = json.loads((run / "summary.json").read_text())
    sources = summary["sources"]
    fused, gps = sources["fused"]["error"]["rmse_m"], sources["gps"]["error"]["rmse_m"]
    assert fused < gps
    assert f"{fused:6.2f} m" in printed
    for name in ("trajectory.png", "errors.png", "tracks.geojson", "tracks.gpx", "tracks.kml",
                 "trajectory_fused.tum", "frames.csv"):
        assert (run / name).stat().st_size > 0, name
    geojson = json.loads((run / "tracks.geojson").read_text())
    assert {f["properties"]["name"] for f in geojson["features"]} >= {"ground_truth", "gps", "streetview", "fused"}
    assert ET.parse(run / "tracks.gpx").getroot().tag.endswith("gpx")
    assert ET.parse(run / "tracks.kml").getroot().tag.endswith("kml")
    # A second demo reuses the drive and the store, and keeps the first run.
    assert cli.main(args + ["-q"]) == 0
    assert (out / "run-2" / "summary.json").is_file() and (run / "summary.json").is_file()
    # Another drive in the same folder is refused, before any simulation; so are bad options.
    assert cli.main(args[:-2] + ["--seed", "1", "--photos", str(SHARED_DATA), "-q"]) == 2
    assert "holds another drive" in capsys.readouterr().err
    assert cli.main(args + ["--every", "-1", "-q"]) == 2
    assert "streetview_every" in capsys.readouterr().err
