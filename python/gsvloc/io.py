"""File input and output shared by every gsvloc command.

Every writer is atomic: it writes a temporary file beside the target and
renames it into place, so an interrupted run never leaves a truncated file.
"""

from __future__ import annotations

import json
import math
import os
import tempfile
from pathlib import Path
from typing import Any

import cv2
import numpy as np


class InputError(ValueError):
    """A user-supplied file or argument is missing or malformed."""


def write_bytes_atomic(path: str | os.PathLike, data: bytes, durable: bool = True) -> Path:
    """Write ``data`` to ``path`` through a temporary file and a rename.

    The rename makes the write atomic for readers and for an interrupted process: the
    file is either the old one or the complete new one. A process killed outright
    (SIGKILL) between the two steps leaves only a hidden ``.NAME.*.tmp`` beside it. ``durable`` also flushes the
    data to disk before the rename, so that it survives a power loss; bulk image writes
    skip that flush, which costs milliseconds per file.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            if durable:
                f.flush()
                os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise
    return path


def json_value(value: Any) -> Any:
    """``value`` as plain JSON data: dicts, lists, str, int, float, bool and None.

    NumPy arrays become (nested) lists and NumPy scalars Python numbers; NaN and
    infinities become None (strict JSON has neither); paths become strings; objects
    with a ``to_dict()`` are converted through it. Anything else is its ``repr``.
    """
    if isinstance(value, dict):
        return {str(k): json_value(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_value(v) for v in value]
    if isinstance(value, np.ndarray):
        return json_value(value.tolist())
    if isinstance(value, np.generic):
        return json_value(value.item())
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, (str, int, bool)) or value is None:
        return value
    if isinstance(value, os.PathLike):
        return os.fspath(value)
    if callable(getattr(value, "to_dict", None)):
        return json_value(value.to_dict())
    return repr(value)


def write_json_atomic(path: str | os.PathLike, obj: Any) -> Path:
    """Write ``obj`` as indented JSON, atomically."""
    return write_bytes_atomic(path, (json.dumps(obj, indent=2) + "\n").encode())


def write_image_atomic(path: str | os.PathLike, image: np.ndarray) -> Path:
    """Encode ``image`` (OpenCV channel order) by the path's suffix and write it atomically."""
    path = Path(path)
    ok, buf = cv2.imencode(path.suffix, image)
    if not ok:
        raise InputError(f"write_image_atomic: cannot encode an image as {path.suffix!r}")
    return write_bytes_atomic(path, buf.tobytes(), durable=False)


def read_image(path: str | os.PathLike) -> np.ndarray:
    """Read an image file as uint8 in OpenCV channel order (BGR or BGRA or grey).

    Raises:
        InputError: when the file is missing or not a decodable image.
    """
    path = Path(path)
    if not path.is_file():
        raise InputError(f"read_image: no such file: {path}")
    image = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if image is None or image.size == 0:
        raise InputError(f"read_image: cannot decode {path} as an image")
    if image.dtype == np.uint16:
        image = np.round(image / 257.0).astype(np.uint8)
    elif image.dtype != np.uint8:
        raise InputError(f"read_image: {path} has {image.dtype} pixels; expected 8 or 16 bit")
    return image


def grey_image(image: np.ndarray) -> np.ndarray:
    """A contiguous HxW uint8 view or copy of an HxW or HxWxC (C = 1, 3 BGR, 4 BGRA) uint8 image."""
    if image.ndim == 2:
        return np.ascontiguousarray(image)
    if image.shape[2] == 1:
        return np.ascontiguousarray(image[..., 0])
    return cv2.cvtColor(image, cv2.COLOR_BGRA2GRAY if image.shape[2] == 4 else cv2.COLOR_BGR2GRAY)
