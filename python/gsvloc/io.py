"""File input and output shared by every gsvloc command.

Every writer is atomic: it writes a temporary file beside the target and
renames it into place, so an interrupted run never leaves a truncated file.
The file gets the mode an ordinary ``open(path, "w")`` would give it,
``0o666`` less the process's umask (not the 0600 of a temporary file).

:func:`read_image` refuses damaged files as well as undecodable ones: a JPEG
must end with its end-of-image marker and a PNG with its IEND chunk, which a
truncated download or copy lacks (OpenCV would decode the part that is there
and fill the rest with grey, saying so only on stderr).
"""

from __future__ import annotations

import json
import math
import os
import tempfile
import threading
from pathlib import Path
from typing import Any

import cv2
import numpy as np


class InputError(ValueError):
    """A user-supplied file or argument is missing or malformed."""


MIN_PANORAMA_SIZE_PX = (64, 32)
"""(width, height): the smallest panorama image gsvloc imports or localizes against."""

_UMASK_LOCK = threading.Lock()


def _read_umask() -> int:
    """The process's umask, from /proc where it is there (Linux), else by setting and restoring it.

    ``os.umask`` can only be read by setting it, so the fallback sets the strictest
    common value (0o077) for the instant between the two calls, under a lock.
    """
    try:
        with open("/proc/self/status", encoding="ascii") as status:
            for line in status:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError, IndexError):
        pass
    with _UMASK_LOCK:
        old = os.umask(0o077)
        os.umask(old)
    return old


def _file_mode() -> int:
    """The mode of a new file under the current umask, as ``open(path, "w")`` creates it."""
    return 0o666 & ~_read_umask()


def write_bytes_atomic(path: str | os.PathLike, data: bytes, durable: bool = True) -> Path:
    """Write ``data`` to ``path`` through a temporary file and a rename.

    The rename makes the write atomic for readers and for an interrupted process: the
    file is either the old one or the complete new one. A process killed outright
    (SIGKILL) between the two steps leaves only a hidden ``.NAME.*.tmp`` beside it. ``durable`` also flushes the
    data to disk before the rename, so that it survives a power loss; bulk image writes
    skip that flush, which costs milliseconds per file. The file's mode is ``0o666``
    less the umask, as for a file that ``open`` creates.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        os.fchmod(fd, _file_mode())  # mkstemp makes 0600; the file gets the umask's mode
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


def image_damage(data: bytes) -> str | None:
    """Why an encoded JPEG or PNG is damaged (truncated), or None where it looks whole.

    A JPEG must end (trailing zero padding aside) with its end-of-image marker FF D9,
    a PNG with its IEND chunk. Where a JPEG has bytes after its last FF D9 (some
    cameras append data), it is decoded by Pillow, which fails on truncated scan data,
    when Pillow is installed. Other formats are not checked here. Costs microseconds.
    """
    if data.startswith(b"\xff\xd8"):
        end = data.rstrip(b"\x00")
        if end.endswith(b"\xff\xd9"):
            return None
        if b"\xff\xd9" not in data[2:]:
            return "truncated JPEG: no end-of-image marker (FF D9)"
        return _pillow_damage(data, "JPEG")
    if data.startswith(b"\x89PNG\r\n\x1a\n"):
        if data.rstrip(b"\x00").endswith(b"IEND\xaeB`\x82"):
            return None
        if b"IEND\xaeB`\x82" not in data[8:]:
            return "truncated PNG: no IEND chunk"
    return None


def _pillow_damage(data: bytes, kind: str) -> str | None:
    try:
        from io import BytesIO

        from PIL import Image
    except ImportError:  # pragma: no cover - Pillow comes with matplotlib
        return None
    try:
        with Image.open(BytesIO(data)) as image:
            image.load()
    except (OSError, ValueError, SyntaxError) as exc:
        return f"damaged {kind}: {exc}"
    return None


def read_image(path: str | os.PathLike) -> np.ndarray:
    """Read an image file as uint8 in OpenCV channel order (BGR or BGRA or grey).

    Raises:
        InputError: when the file is missing, not a decodable image, or damaged: a
            truncated JPEG or PNG (see :func:`image_damage`).
    """
    path = Path(path)
    if not path.is_file():
        raise InputError(f"read_image: no such file: {path}")
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise InputError(f"read_image: cannot read {path} ({exc.strerror})") from None
    damage = image_damage(data)
    if damage is not None:
        raise InputError(f"read_image: {path} is damaged ({damage})")
    image = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED) if data else None
    if image is None or image.size == 0:
        raise InputError(f"read_image: cannot decode {path} as an image")
    if image.dtype == np.uint16:
        image = np.round(image / 257.0).astype(np.uint8)
    elif image.dtype != np.uint8:
        raise InputError(f"read_image: {path} has {image.dtype} pixels; expected 8 or 16 bit")
    return image


def check_panorama_size(caller: str, what: str, image: np.ndarray) -> None:
    """Raise InputError where ``image`` is smaller than :data:`MIN_PANORAMA_SIZE_PX`."""
    width, height = MIN_PANORAMA_SIZE_PX
    if image.ndim < 2 or image.shape[1] < width or image.shape[0] < height:
        size = f"{image.shape[1]}x{image.shape[0]}" if image.ndim >= 2 else f"shape {image.shape}"
        raise InputError(f"{caller}: {what} is {size} pixels; a panorama must be at least {width}x{height}")


def grey_image(image: np.ndarray) -> np.ndarray:
    """A contiguous HxW uint8 view or copy of an HxW or HxWxC (C = 1, 3 BGR, 4 BGRA) uint8 image."""
    if image.ndim == 2:
        return np.ascontiguousarray(image)
    if image.shape[2] == 1:
        return np.ascontiguousarray(image[..., 0])
    return cv2.cvtColor(image, cv2.COLOR_BGRA2GRAY if image.shape[2] == 4 else cv2.COLOR_BGR2GRAY)
