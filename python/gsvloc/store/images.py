"""Image checks at import: size from the PNG or JPEG header, completeness, decodability, a minimum size and SHA-256."""

from __future__ import annotations

import hashlib
import os
import struct
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from gsvloc.io import MIN_PANORAMA_SIZE_PX, InputError, image_damage
from gsvloc.store.importers import Progress, _Row

_JPEG_SOF_MARKERS = frozenset(range(0xC0, 0xD0)) - {0xC4, 0xC8, 0xCC}


@dataclass(frozen=True)
class _ImageFacts:
    width_px: int
    height_px: int
    sha256: str


def _inspect_images(rows: list[_Row], progress: Progress | None) -> list[_ImageFacts]:
    """Check every image (in threads: decoding releases the GIL); raise for the first bad one in order."""
    executor = ThreadPoolExecutor(max_workers=min(8, os.cpu_count() or 1))
    facts = []
    try:
        for fact in executor.map(lambda row: _inspect_image(row.where, row.image_path), rows):
            facts.append(fact)
            if progress is not None:
                progress("verify", len(facts), len(rows))
    finally:
        executor.shutdown(wait=True, cancel_futures=True)
    return facts


def _inspect_image(where: str, path: Path) -> _ImageFacts:
    """Size (from the header), completeness (:func:`gsvloc.io.image_damage`), decodability (a reduced
    decode of the whole stream), the minimum size and SHA-256."""
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        raise InputError(f"{where}: image file not found: {path}") from None
    except OSError as exc:
        raise InputError(f"{where}: cannot read image {path} ({exc.strerror})") from None
    damage = image_damage(data)
    if damage is not None:
        raise InputError(f"{where}: image {path} does not decode ({damage})")
    size = _header_size(data)
    if size is not None:  # refused before decoding (a reduced decode of a tiny image fails in OpenCV)
        _check_size(where, path, *size)
    buffer = np.frombuffer(data, np.uint8)
    decoded = None
    if data:
        decoded = cv2.imdecode(buffer, cv2.IMREAD_REDUCED_GRAYSCALE_8 if size else cv2.IMREAD_UNCHANGED)
    if decoded is None or decoded.size == 0:
        raise InputError(f"{where}: image {path} does not decode (corrupt, truncated or not an image)")
    width, height = size if size else (decoded.shape[1], decoded.shape[0])
    _check_size(where, path, width, height)
    return _ImageFacts(width_px=int(width), height_px=int(height), sha256=hashlib.sha256(data).hexdigest())


def _check_size(where: str, path: Path, width: int, height: int) -> None:
    if width < MIN_PANORAMA_SIZE_PX[0] or height < MIN_PANORAMA_SIZE_PX[1]:
        raise InputError(f"{where}: image {path} is {width}x{height} pixels; a panorama must be at least "
                         f"{MIN_PANORAMA_SIZE_PX[0]}x{MIN_PANORAMA_SIZE_PX[1]}")


def _header_size(data: bytes) -> tuple[int, int] | None:
    """(width, height) from a PNG or JPEG header, None for other or unreadable headers."""
    if data.startswith(b"\x89PNG\r\n\x1a\n") and data[12:16] == b"IHDR" and len(data) >= 24:
        return struct.unpack(">II", data[16:24])
    if not data.startswith(b"\xff\xd8"):
        return None
    i = 2
    while i + 9 <= len(data) and data[i] == 0xFF:
        marker = data[i + 1]
        if marker == 0xFF:  # fill byte
            i += 1
        elif marker in _JPEG_SOF_MARKERS:
            height, width = struct.unpack(">HH", data[i + 5:i + 9])
            return (width, height) if width and height else None
        elif marker == 0x01 or 0xD0 <= marker <= 0xD7:  # markers without a length
            i += 2
        else:
            i += 2 + struct.unpack(">H", data[i + 2:i + 4])[0]
    return None
