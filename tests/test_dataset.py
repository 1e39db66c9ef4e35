"""Dataset format v1: write -> open round trip, and every validation error naming file, line and column."""

from __future__ import annotations

import json
import re
from pathlib import Path

import cv2
import numpy as np
import pytest

import gsvloc
from gsvloc.dataset import Dataset, DatasetWriter
from gsvloc.geo import LocalFrame
from gsvloc.io import InputError
from gsvloc.readers import PanoramaTruth
from gsvloc.types import FrameRecord, GeoPoses, GpsFixes, ImuSamples, PanoramaRecord, PoseSeries

pytestmark = [pytest.mark.unit]

CAMERA = gsvloc.Camera.from_fov(60.0, 8, 6)
ORIGIN = LocalFrame(25.0478, 121.5170, 10.0)
RATES_HZ = {"frames": 10.0, "imu": 100.0, "gps": 1.0, "arkit": 10.0}
NOISE = {"imu": {"accel_noise_m_s2_sqrt_hz": 0.002}, "gps": {"horizontal_sigma_m": 3.0}, "arkit": {},
         "panoramas": {"position_sigma_m": 1.0}}


def _increasing(rng: np.random.Generator, n: int) -> np.ndarray:
    return np.cumsum(rng.uniform(0.001, 0.2, n))


def _write_dataset(root: Path) -> dict:
    """Write a small dataset with every table and a few tiny images; return what was written."""
    rng = np.random.default_rng(7)
    writer = DatasetWriter(root, camera=CAMERA, enu_origin=ORIGIN, rates_hz=RATES_HZ, noise=NOISE,
                           name="tiny", generator={"name": "test", "seed": 7})
    images = [rng.integers(0, 256, (6, 8, 3), dtype=np.uint8) for _ in range(3)]
    frame_t = _increasing(rng, 3)
    frames = [FrameRecord(i, float(t), writer.write_frame_image(i, image)) for i, (t, image) in
              enumerate(zip(frame_t, images))]
    panos = {pano_id: rng.integers(0, 256, (8, 16, 3), dtype=np.uint8) for pano_id in ("pano_a", "pano-B")}
    files = {pano_id: writer.write_panorama_image(pano_id, image, ".png") for pano_id, image in panos.items()}
    lat, lon = ORIGIN.lat_deg + rng.normal(0, 1e-4, 4), ORIGIN.lon_deg + rng.normal(0, 1e-4, 4)
    panoramas = [PanoramaRecord("pano_a", files["pano_a"], lat[0], lon[0], 12.5, 123.456789, -1.5, 0.25, "2024-05"),
                 PanoramaRecord("pano-B", files["pano-B"], lat[1], lon[1], 11.0, -0.1, 0.0, 0.0, "")]
    truth = PanoramaTruth([PanoramaRecord("pano_a", files["pano_a"], lat[2], lon[2], 12.0, 120.0, 0.0, 0.0,
                                          "2024-05-17"),
                           PanoramaRecord("pano-B", files["pano-B"], lat[3], lon[3], 11.0, 0.0, 0.0, 0.0, "")],
                          np.array([True, False]))
    quat = rng.normal(size=(3, 4))
    contents = {
        "images": images, "panos": panos, "frames": frames, "panoramas": panoramas, "truth": truth,
        "imu": ImuSamples(_increasing(rng, 20), rng.normal(0, 3, (20, 3)), rng.normal(0, 0.1, (20, 3))),
        "gps": GpsFixes(_increasing(rng, 5), ORIGIN.lat_deg + rng.normal(0, 1e-4, 5),
                        ORIGIN.lon_deg + rng.normal(0, 1e-4, 5), rng.normal(10, 2, 5), rng.uniform(1, 5, 5)),
        "arkit": PoseSeries(frame_t, rng.normal(0, 10, (3, 3)), quat / np.linalg.norm(quat, axis=1)[:, None],
                            frame="arkit"),
        "ground_truth": GeoPoses(np.arange(3), frame_t, ORIGIN.lat_deg + rng.normal(0, 1e-4, 3),
                                 ORIGIN.lon_deg + rng.normal(0, 1e-4, 3), rng.normal(10, 1, 3),
                                 rng.uniform(0, 360, 3), rng.normal(0, 2, 3), rng.normal(0, 2, 3)),
        "polyline": np.column_stack([ORIGIN.lat_deg + np.linspace(0, 1e-4, 4),
                                     ORIGIN.lon_deg + rng.normal(0, 1e-5, 4)]),
    }
    writer.write_frames(frames)
    writer.write_panoramas(panoramas)
    writer.write_panoramas_truth(truth)
    writer.write_imu(contents["imu"])
    writer.write_gps(contents["gps"])
    writer.write_arkit(contents["arkit"])
    writer.write_ground_truth(contents["ground_truth"])
    writer.write_polyline(contents["polyline"])
    contents["meta"] = writer.meta
    return contents


@pytest.fixture
def dataset_dir(tmp_path) -> Path:
    _write_dataset(tmp_path / "ds")
    return tmp_path / "ds"


def _assert_same_table(actual, expected) -> None:
    assert type(actual) is type(expected)
    for name, value in vars(expected).items():
        if isinstance(value, np.ndarray):
            np.testing.assert_array_equal(getattr(actual, name), value, err_msg=name)
        else:
            assert getattr(actual, name) == value, name


# ---------------------------------------------------------------------------------------------
# Round trip


def test_round_trip_gives_identical_tables_and_images(tmp_path):
    written = _write_dataset(tmp_path / "ds")
    ds = Dataset.open(tmp_path / "ds")
    assert ds.meta == written["meta"] == json.loads((tmp_path / "ds" / "dataset.json").read_text())
    assert ds.camera == CAMERA
    assert ds.enu_origin == ORIGIN
    rotation, translation = ds.cam_from_device
    np.testing.assert_array_equal(rotation, [[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]])
    np.testing.assert_array_equal(translation, [0.0, 0.0, 0.0])
    assert ds.num_frames == 3 and ds.frames == written["frames"]
    for i, image in enumerate(written["images"]):
        assert ds.frame_path(i) == tmp_path / "ds" / "frames" / f"{i:06d}.png"
        np.testing.assert_array_equal(ds.frame_image(i), image)
    for name in ("imu", "gps", "ground_truth"):
        _assert_same_table(getattr(ds, name), written[name])
    np.testing.assert_array_equal(ds.arkit.t_s, written["arkit"].t_s)
    np.testing.assert_array_equal(ds.arkit.position_m, written["arkit"].position_m)
    np.testing.assert_array_equal(ds.arkit.quat_wxyz, written["arkit"].quat_wxyz)
    assert ds.arkit.frame == "arkit"
    np.testing.assert_array_equal(ds.polyline, written["polyline"])
    assert ds.panoramas == written["panoramas"]
    assert ds.panoramas_truth.records == written["truth"].records
    np.testing.assert_array_equal(ds.panoramas_truth.outlier, [True, False])
    for i, (pano_id, image) in enumerate(written["panos"].items()):
        assert ds.panorama_path(pano_id) == ds.panorama_path(i) == tmp_path / "ds" / "panoramas" / f"{pano_id}.png"
        np.testing.assert_array_equal(ds.panorama_image(pano_id), image)
        np.testing.assert_array_equal(ds.panorama_image(i), image)


def test_tables_are_written_at_full_precision(dataset_dir):
    text = (dataset_dir / "imu.csv").read_text()
    imu = Dataset.open(dataset_dir).imu
    assert text.splitlines()[1].split(",")[0] == repr(float(imu.t_s[0]))
    assert not list(dataset_dir.rglob("*.tmp"))  # atomic writes leave no temporary files


def test_only_dataset_json_is_required(tmp_path):
    DatasetWriter(tmp_path / "ds", camera=CAMERA, enu_origin=ORIGIN, rates_hz={})
    ds = Dataset.open(tmp_path / "ds")
    assert ds.meta["name"] == "ds" and ds.meta["noise"] == {}
    assert ds.frames == [] and ds.num_frames == 0 and ds.panoramas == []
    for name in ("imu", "gps", "arkit", "ground_truth", "polyline", "panoramas_truth"):
        assert getattr(ds, name) is None, name


def test_an_interrupted_writer_leaves_a_dataset_with_what_it_wrote(tmp_path):
    writer = DatasetWriter(tmp_path / "ds", camera=CAMERA, enu_origin=ORIGIN, rates_hz=RATES_HZ)
    image = np.zeros((6, 8), np.uint8)
    writer.write_frames([FrameRecord(0, 0.0, writer.write_frame_image(0, image))])
    writer.write_frame_image(1, image)  # the run stops before frames.csv is written again
    ds = Dataset.open(tmp_path / "ds")
    assert ds.num_frames == 1 and ds.imu is None


def test_columns_in_any_order_and_extra_columns_are_ignored(dataset_dir):
    before = Dataset.open(dataset_dir).imu
    lines = [line.split(",") for line in (dataset_dir / "imu.csv").read_text().splitlines()]
    order = [6, 0, 3, 1, 5, 2, 4]
    (dataset_dir / "imu.csv").write_text("\n".join(",".join([row[j] for j in order] + [str(k)])
                                                   for k, row in enumerate(lines)) + "\n")
    _assert_same_table(Dataset.open(dataset_dir).imu, before)


# ---------------------------------------------------------------------------------------------
# Validation on open: every message names the file, the line and the column


def _rows(path: Path) -> list[list[str]]:
    return [line.split(",") for line in path.read_text().splitlines()]


def _set_cell(path: Path, line: int, column: str, value: str) -> None:
    rows = _rows(path)
    rows[line - 1][rows[0].index(column)] = value
    path.write_text("\n".join(",".join(row) for row in rows) + "\n")


def _cell(path: Path, line: int, column: str) -> str:
    rows = _rows(path)
    return rows[line - 1][rows[0].index(column)]


def _drop_column(path: Path, column: str) -> None:
    rows = _rows(path)
    j = rows[0].index(column)
    path.write_text("\n".join(",".join(row[:j] + row[j + 1:]) for row in rows) + "\n")


def _edit_meta(root: Path, edit) -> None:
    meta = json.loads((root / "dataset.json").read_text())
    edit(meta)
    (root / "dataset.json").write_text(json.dumps(meta))


CASES = {
    "missing column": (lambda d: _drop_column(d / "imu.csv", "gz_rad_s"),
                       "imu.csv line 1, column gz_rad_s: missing (the header has t_s, "),
    "not a number": (lambda d: _set_cell(d / "imu.csv", 17, "gx_rad_s", "abc"),
                     "imu.csv line 17, column gx_rad_s: 'abc' is not a number"),
    "NaN": (lambda d: _set_cell(d / "gps.csv", 3, "lat_deg", "nan"),
            "gps.csv line 3, column lat_deg: 'nan' is not finite"),
    "infinite": (lambda d: _set_cell(d / "arkit.csv", 2, "px_m", "-inf"),
                 "arkit.csv line 2, column px_m: '-inf' is not finite"),
    "t_s not increasing": (lambda d: _set_cell(d / "gps.csv", 4, "t_s", _cell(d / "gps.csv", 3, "t_s")),
                           "gps.csv line 4, column t_s: "),
    "wrong field count": (lambda d: (d / "imu.csv").write_text((d / "imu.csv").read_text().replace("\n", ",1\n", 5)
                                                               .replace(",1\n", "\n", 4)),
                          "imu.csv line 5: 8 fields, but the header has 7"),
    "blank line": (lambda d: (d / "gps.csv").write_text((d / "gps.csv").read_text().replace("\n", "\n\n", 2)
                                                        .replace("\n\n", "\n", 1)),
                   "gps.csv line 3: 1 fields, but the header has 5"),
    "empty file": (lambda d: (d / "imu.csv").write_text(""), "imu.csv line 1: the file is empty"),
    "not UTF-8": (lambda d: (d / "gps.csv").write_bytes((d / "gps.csv").read_bytes().replace(b"\n", b"\xff\n", 2)
                                                        .replace(b"\xff\n", b"\n", 1)),
                  "gps.csv line 2: not UTF-8 text"),
    "duplicate column": (lambda d: _set_cell(d / "gps.csv", 1, "alt_m", "lat_deg"),
                         "gps.csv line 1, column lat_deg: the column appears twice"),
    "frame not an integer": (lambda d: _set_cell(d / "frames.csv", 3, "frame", "1.5"),
                             "frames.csv line 3, column frame: '1.5' is not an integer"),
    "integer out of range": (lambda d: _set_cell(d / "ground_truth.csv", 3, "frame", "9" * 20),
                             "ground_truth.csv line 3, column frame: '99999999999999999999' is out of the range"),
    "frames out of order": (lambda d: _set_cell(d / "frames.csv", 3, "frame", "5"),
                            "frames.csv line 3, column frame: 5 is out of order"),
    "missing image file": (lambda d: (d / "frames" / "000001.png").unlink(),
                           "frames.csv line 3, column file: '000001.png' does not exist in "),
    "file outside the folder": (lambda d: _set_cell(d / "frames.csv", 2, "file", "../dataset.json"),
                                "frames.csv line 2, column file: '../dataset.json' is not a file name relative"),
    "accuracy not positive": (lambda d: _set_cell(d / "gps.csv", 2, "horizontal_accuracy_m", "0"),
                              "gps.csv line 2, column horizontal_accuracy_m: 0.0 is not positive"),
    "latitude out of range": (lambda d: _set_cell(d / "ground_truth.csv", 4, "lat_deg", "90.5"),
                              "ground_truth.csv line 4, column lat_deg: 90.5 is outside [-90, 90]"),
    "longitude out of range": (lambda d: _set_cell(d / "panoramas" / "panoramas.csv", 2, "lon_deg", "-181"),
                               "panoramas/panoramas.csv line 2, column lon_deg: -181.0 is outside [-180, 180]"),
    "polyline latitude": (lambda d: _set_cell(d / "ground_truth_polyline.csv", 5, "lat_deg", "-91"),
                          "ground_truth_polyline.csv line 5, column lat_deg: -91.0 is outside [-90, 90]"),
    "quaternion norm": (lambda d: _set_cell(d / "arkit.csv", 3, "qw", "2"),
                        "arkit.csv line 3, column qw..qz: the quaternion has norm "),
    "ground truth frame unknown": (lambda d: _set_cell(d / "ground_truth.csv", 2, "frame", "3"),
                                   "ground_truth.csv line 2, column frame: 3 is not a frame of frames.csv (it has 3)"),
    "duplicate pano_id": (lambda d: _set_cell(d / "panoramas" / "panoramas.csv", 3, "pano_id", "pano_a"),
                          "panoramas/panoramas.csv line 3, column pano_id: 'pano_a' appears on an earlier row"),
    "bad capture date": (lambda d: _set_cell(d / "panoramas" / "panoramas.csv", 2, "captured", "2024-13"),
                         "panoramas/panoramas.csv line 2, column captured: '2024-13' is not an ISO 8601 date"),
    "outlier not 0 or 1": (lambda d: _set_cell(d / "panoramas_truth.csv", 3, "outlier", "2"),
                           "panoramas_truth.csv line 3, column outlier: 2 is not 0 or 1"),
    "truth id unknown": (lambda d: _set_cell(d / "panoramas_truth.csv", 2, "pano_id", "other"),
                         "panoramas_truth.csv line 2, column pano_id: 'other' is not a pano_id of panoramas.csv"),
    "polyline too short": (lambda d: (d / "ground_truth_polyline.csv").write_text("lat_deg,lon_deg\n25,121\n"),
                           "ground_truth_polyline.csv: a polyline needs at least 2 vertices (got 1)"),
    "corrupt JSON": (lambda d: (d / "dataset.json").write_text('{\n  "format": "gsvloc-dataset",\n  "x" 1\n}'),
                     "dataset.json line 3, column 7: Expecting ':' delimiter"),
    "JSON not an object": (lambda d: (d / "dataset.json").write_text("[1]"), "dataset.json: expected a JSON object"),
    "missing dataset.json": (lambda d: (d / "dataset.json").unlink(), "dataset.json: cannot read "),
    "wrong format": (lambda d: _edit_meta(d, lambda m: m.update(format="other")),
                     "dataset.json, key format: expected 'gsvloc-dataset' (got 'other')"),
    "wrong version": (lambda d: _edit_meta(d, lambda m: m.update(format_version=2)),
                      "dataset.json, key format_version: expected 1, the only version this reader reads (got 2)"),
    "version as float": (lambda d: _edit_meta(d, lambda m: m.update(format_version=1.0)),
                         "dataset.json, key format_version: expected 1"),
    "missing key": (lambda d: _edit_meta(d, lambda m: m["camera"].pop("fx")), "dataset.json: missing key camera.fx"),
    "missing section": (lambda d: _edit_meta(d, lambda m: m.pop("rates_hz")), "dataset.json: missing key rates_hz"),
    "camera size not an integer": (lambda d: _edit_meta(d, lambda m: m["camera"].update(width=8.5)),
                                   "dataset.json, key camera.width: expected a positive integer (got 8.5)"),
    "camera rejected": (lambda d: _edit_meta(d, lambda m: m["camera"].update(fx=-1.0)),
                        "dataset.json, key camera: Camera: fx and fy must be positive"),
    "origin out of range": (lambda d: _edit_meta(d, lambda m: m["enu_origin"].update(lat_deg=95)),
                            "dataset.json, key enu_origin.lat_deg: expected a number in [-90, 90] (got 95)"),
    "mount quaternion norm": (lambda d: _edit_meta(d, lambda m: m["cam_from_device"].update(quat_wxyz=[1, 1, 0, 0])),
                              "dataset.json, key cam_from_device.quat_wxyz: the quaternion has norm 1.41421"),
    "mount translation": (lambda d: _edit_meta(d, lambda m: m["cam_from_device"].update(translation_m=[0, 0])),
                          "dataset.json, key cam_from_device.translation_m: expected a list of 3 numbers"),
    "rate not positive": (lambda d: _edit_meta(d, lambda m: m["rates_hz"].update(imu=0)),
                          "dataset.json, key rates_hz.imu: expected a positive number (got 0)"),
    "noise not an object": (lambda d: _edit_meta(d, lambda m: m["noise"].update(gps=3.0)),
                            "dataset.json, key noise.gps: expected an object (got 3.0)"),
    "NaN in JSON": (lambda d: _edit_meta(d, lambda m: m["enu_origin"].update(alt_m=float("nan"))),
                    "dataset.json, key enu_origin.alt_m: expected a number (got nan)"),
}


@pytest.mark.parametrize("mutate, message", CASES.values(), ids=CASES.keys())
def test_open_names_file_line_and_column(dataset_dir, mutate, message):
    Dataset.open(dataset_dir)  # valid before the change
    mutate(dataset_dir)
    with pytest.raises(InputError, match="^" + re.escape(message)):
        Dataset.open(dataset_dir)


def test_open_refuses_a_path_that_is_not_a_folder(tmp_path):
    with pytest.raises(InputError, match="is not a folder"):
        Dataset.open(tmp_path / "none")


# ---------------------------------------------------------------------------------------------
# Lazy image checks and lookups


def test_corrupt_frame_image_fails_when_read_naming_the_file(dataset_dir):
    (dataset_dir / "frames" / "000001.png").write_bytes(b"not a png")
    ds = Dataset.open(dataset_dir)  # only existence is checked on open
    np.testing.assert_array_equal(ds.frame_image(0).shape, (6, 8, 3))
    with pytest.raises(InputError, match=r"^frames\.csv line 3, column file: .*cannot decode .*000001\.png"):
        ds.frame_image(1)


def test_frame_image_of_the_wrong_size_fails_when_read(dataset_dir):
    cv2.imwrite(str(dataset_dir / "frames" / "000002.png"), np.zeros((4, 4), np.uint8))
    with pytest.raises(InputError, match=re.escape("frames.csv line 4, column file (000002.png): the image is 4x4 "
                                                   "pixels, but dataset.json's camera is 8x6")):
        Dataset.open(dataset_dir).frame_image(2)


def test_corrupt_panorama_image_fails_when_read_naming_the_file(dataset_dir):
    (dataset_dir / "panoramas" / "pano-B.png").write_bytes(b"")
    ds = Dataset.open(dataset_dir)
    with pytest.raises(InputError, match=r"^panoramas/panoramas\.csv line 3, column file: .*pano-B\.png"):
        ds.panorama_image("pano-B")


def test_a_missing_panorama_image_is_reported_on_open_and_fails_when_read(dataset_dir):
    (dataset_dir / "panoramas" / "pano-B.png").unlink()
    ds = Dataset.open(dataset_dir)  # a run skips the panorama and names it; the rest of the drive is usable
    assert "pano-B" in [p.pano_id for p in ds.panoramas]
    (message,) = ds.missing_panoramas
    assert message.startswith("panoramas/panoramas.csv line 3, column file: 'pano-B.png' does not exist in ")
    with pytest.raises(InputError, match=r"^panoramas/panoramas\.csv line 3, column file: .*pano-B\.png"):
        ds.panorama_image("pano-B")


def test_bad_indices_and_ids_raise_clear_errors(dataset_dir):
    ds = Dataset.open(dataset_dir)
    for i in (3, -1):
        with pytest.raises(IndexError, match=f"frame {i} is out of range \\(the dataset has 3 frames\\)"):
            ds.frame_image(i)
    with pytest.raises(IndexError, match="Dataset.frame_path: frame 7"):
        ds.frame_path(7)
    with pytest.raises(TypeError):
        ds.frame_image(1.0)
    with pytest.raises(KeyError, match="no panorama has pano_id 'nope'"):
        ds.panorama_image("nope")
    with pytest.raises(IndexError, match="panorama 2 is out of range"):
        ds.panorama_path(2)
    assert ds.panorama_path(np.int64(1)).name == "pano-B.png"


# ---------------------------------------------------------------------------------------------
# The writer refuses what the reader would refuse


def _writer(tmp_path) -> DatasetWriter:
    return DatasetWriter(tmp_path / "ds", camera=CAMERA, enu_origin=ORIGIN, rates_hz=RATES_HZ)


def test_writer_refuses_a_folder_that_is_not_empty(tmp_path):
    (tmp_path / "ds").mkdir()
    (tmp_path / "ds" / "old.csv").write_text("x\n")
    with pytest.raises(FileExistsError, match="is not an empty folder"):
        _writer(tmp_path)


def test_writer_refuses_bad_metadata(tmp_path):
    with pytest.raises(InputError, match=re.escape("dataset.json, key rates_hz.imu: expected a positive number")):
        DatasetWriter(tmp_path / "ds", camera=CAMERA, enu_origin=ORIGIN, rates_hz={"imu": -1.0})
    with pytest.raises(InputError, match="cam_from_device.quat_wxyz: the quaternion has norm 2"):
        DatasetWriter(tmp_path / "ds", camera=CAMERA, enu_origin=ORIGIN, rates_hz={},
                      cam_from_device_quat_wxyz=(2.0, 0.0, 0.0, 0.0))


def test_writer_runs_the_readers_checks_before_writing(tmp_path):
    writer = _writer(tmp_path)
    gps = GpsFixes([0.0, 1.0], [25.0, 95.0], [121.0, 121.0], [0.0, 0.0], [3.0, 3.0])
    with pytest.raises(InputError, match=re.escape("gps.csv line 3, column lat_deg: 95.0 is outside [-90, 90]")):
        writer.write_gps(gps)
    assert not (tmp_path / "ds" / "gps.csv").exists()
    with pytest.raises(InputError, match=re.escape("frames.csv line 2, column file: '000000.png' does not exist")):
        writer.write_frames([FrameRecord(0, 0.0, "000000.png")])
    with pytest.raises(InputError, match=re.escape("frames.csv line 2, column frame: 1 is out of order")):
        writer.write_frames([FrameRecord(1, 0.0, writer.write_frame_image(1, np.zeros((6, 8), np.uint8)))])


def test_writer_checks_images_and_names(tmp_path):
    writer = _writer(tmp_path)
    with pytest.raises(InputError, match="the image is 4x4 pixels, but dataset.json's camera is 8x6"):
        writer.write_frame_image(0, np.zeros((4, 4), np.uint8))
    with pytest.raises(ValueError, match="image suffix must be one of"):
        writer.write_frame_image(0, np.zeros((6, 8), np.uint8), ".bmp")
    with pytest.raises(ValueError, match="pano_id must consist of letters"):
        writer.write_panorama_image("../x", np.zeros((8, 16), np.uint8))
    with pytest.raises(ValueError, match="must be in ARKit's frame"):
        writer.write_arkit(PoseSeries([0.0], [[0.0, 0.0, 0.0]], [[1.0, 0.0, 0.0, 0.0]], frame="kitti"))
    with pytest.raises(ValueError, match=re.escape("lat_lon_deg must have shape (M, 2)")):
        writer.write_polyline(np.zeros((3, 3)))
    assert writer.write_panorama_image("CAoSLEFGMVFpcE", np.zeros((8, 16, 3), np.uint8)) == "CAoSLEFGMVFpcE.jpg"
