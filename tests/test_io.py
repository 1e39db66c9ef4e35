"""gsvloc.io: the atomic writers' file modes and read_image's refusal of damaged images."""

from __future__ import annotations

import os
import stat

import cv2
import numpy as np
import pytest

import gsvloc
from gsvloc.io import InputError, image_damage, read_image, write_bytes_atomic, write_image_atomic, write_json_atomic

pytestmark = [pytest.mark.unit]


def _mode(path) -> int:
    return stat.S_IMODE(os.stat(path).st_mode)


@pytest.fixture
def umask():
    """``umask(value)`` sets the process's umask for the test; the old one is restored after it."""
    old = os.umask(0o022)
    os.umask(old)
    yield os.umask
    os.umask(old)


@pytest.mark.parametrize("mask", [0o022, 0o027, 0o002, 0o077])
def test_atomic_writes_get_the_mode_of_the_umask_as_open_does(tmp_path, umask, mask):
    umask(mask)
    with open(tmp_path / "plain.txt", "w") as f:  # what an ordinary writer gets
        f.write("x")
    expected = 0o666 & ~mask
    assert _mode(tmp_path / "plain.txt") == expected
    assert _mode(write_bytes_atomic(tmp_path / "a.bin", b"abc")) == expected
    assert _mode(write_json_atomic(tmp_path / "summary.json", {"a": 1})) == expected
    assert _mode(write_image_atomic(tmp_path / "f.png", np.zeros((4, 4, 3), np.uint8))) == expected
    # A dataset's files go through the same writers.
    writer = gsvloc.DatasetWriter(tmp_path / "ds", camera=gsvloc.Camera.from_fov(60.0, 8, 6),
                                  enu_origin=gsvloc.LocalFrame(25.0, 121.5, 0.0), rates_hz={}, noise={})
    frame = writer.write_frame_image(0, np.zeros((6, 8, 3), np.uint8))
    assert _mode(tmp_path / "ds" / "frames" / frame) == expected
    assert not list(tmp_path.rglob(".*.tmp"))


def _jpeg(width: int = 256, height: int = 128) -> bytes:
    rng = np.random.default_rng(0)
    image = cv2.GaussianBlur(rng.integers(0, 256, (height, width, 3), dtype=np.uint8), (5, 5), 0)
    ok, buffer = cv2.imencode(".jpg", image)
    assert ok
    return buffer.tobytes()


def _png(width: int = 256, height: int = 128) -> bytes:
    ok, buffer = cv2.imencode(".png", np.random.default_rng(1).integers(0, 256, (height, width, 3), dtype=np.uint8))
    assert ok
    return buffer.tobytes()


@pytest.mark.parametrize("kind, data, message", [
    ("jpeg", lambda: _jpeg()[: len(_jpeg()) // 3], r"truncated JPEG: no end-of-image marker"),
    ("jpeg-one-byte-short", lambda: _jpeg()[:-1], r"truncated JPEG"),
    ("png", lambda: _png()[: len(_png()) // 3], r"truncated PNG: no IEND chunk"),
    ("png-last-chunk-gone", lambda: _png()[:-12], r"truncated PNG"),
])
def test_truncated_images_are_refused_naming_the_file(tmp_path, kind, data, message, capfd):
    path = tmp_path / f"frame.{'png' if kind.startswith('png') else 'jpg'}"
    path.write_bytes(data())
    with pytest.raises(InputError, match=rf"read_image: .*frame\.(jpg|png) is damaged \({message}"):
        read_image(path)
    assert "Corrupt JPEG" not in capfd.readouterr().err  # refused before libjpeg decodes it


def test_whole_images_read_and_trailing_bytes_after_the_end_marker_are_allowed(tmp_path):
    for name, data in (("a.jpg", _jpeg()), ("b.png", _png()), ("c.jpg", _jpeg() + b"\x00" * 16),
                       ("d.jpg", _jpeg() + b"TRAILER-written-by-some-cameras"), ("e.png", _png() + b"\x00\x00")):
        (tmp_path / name).write_bytes(data)
        assert read_image(tmp_path / name).shape == (128, 256, 3), name
        assert image_damage(data) is None
    # An end marker only inside an embedded thumbnail (an APP1 segment) does not hide a truncated scan.
    whole, thumbnail = _jpeg(), _jpeg(16, 8)
    app1 = b"Exif\x00\x00" + thumbnail
    with_thumbnail = whole[:2] + b"\xff\xe1" + (len(app1) + 2).to_bytes(2, "big") + app1 + whole[2:]
    assert image_damage(with_thumbnail) is None
    assert image_damage(with_thumbnail[: len(with_thumbnail) // 2]) is not None
    (tmp_path / "empty.jpg").write_bytes(b"")
    with pytest.raises(InputError, match="cannot decode"):
        read_image(tmp_path / "empty.jpg")
