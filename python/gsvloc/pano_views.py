"""A fixed set of virtual-camera views of one panorama, with a contact sheet (``gsvloc views``).

:func:`render_views` back-projects :data:`DEMO_VIEWS` (eight headings, pitched,
rolled and across the seam) of an equirectangular panorama and writes each view
as PNG, a labelled ``contact_sheet.jpg`` and ``views.json`` (the camera, every
view's angles and time, the build's versions).

Convention:
    Headings are degrees clockwise from north, absolute: with the default
    ``pano_heading_deg`` of 0, heading 180 straddles the panorama's seam. Angles
    are those of :func:`gsvloc.backproject` (docs/conventions.md).
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

import numpy as np

from gsvloc import _core
from gsvloc.io import read_image, write_image_atomic, write_json_atomic

# (name, heading_deg, pitch_deg, roll_deg) of the views.
DEMO_VIEWS = [(f"heading_{h:03d}", float(h), 0.0, 0.0) for h in range(0, 360, 45)] + [
    ("look_up_30", 0.0, 30.0, 0.0),
    ("look_down_30", 0.0, -30.0, 0.0),
    ("roll_15", 90.0, 0.0, 15.0),
    ("roll_-15_pitch_10", 270.0, 10.0, -15.0),
]


def contact_sheet(images: list[np.ndarray], labels: list[str], columns: int = 4, thumb_width: int = 320) -> np.ndarray:
    """Labelled thumbnails of ``images`` in a grid, ``columns`` wide, padded with black."""
    import cv2

    thumbs = []
    for image, label in zip(images, labels):
        scale = thumb_width / image.shape[1]
        thumb = cv2.resize(image, (thumb_width, round(image.shape[0] * scale)), interpolation=cv2.INTER_AREA)
        for color, weight in (((0, 0, 0), 3), ((255, 255, 255), 1)):
            cv2.putText(thumb, label, (6, 18), cv2.FONT_HERSHEY_SIMPLEX, 0.5, color, weight, cv2.LINE_AA)
        thumbs.append(thumb)
    rows = []
    for start in range(0, len(thumbs), columns):
        row = thumbs[start : start + columns]
        row += [np.zeros_like(thumbs[0])] * (columns - len(row))
        rows.append(np.hstack(row))
    return np.vstack(rows)


@dataclass(frozen=True)
class ViewsReport:
    """What :func:`render_views` wrote: the folder, the content of ``views.json`` and each view's time."""

    out_dir: Path
    meta: dict
    times_ms: list[float]

    def describe(self) -> str:
        """One line: how many views of which size from which panorama, the median time, the contact sheet."""
        camera, (width, height) = self.meta["camera"], self.meta["pano_size"]
        return (f"rendered {len(self.meta['views'])} views of {camera['width']}x{camera['height']} at hfov "
                f"{camera['hfov_deg']:g} deg from a {width}x{height} panorama into {self.out_dir}/ "
                f"(median {np.median(self.times_ms):.1f} ms per view); contact sheet: "
                f"{self.out_dir / 'contact_sheet.jpg'}")


def render_views(pano: str | os.PathLike, out_dir: str | os.PathLike, size: tuple[int, int] = (1280, 720), *,
                 hfov_deg: float = 90.0, pano_heading_deg: float = 0.0,
                 log: Callable[[str], None] | None = None) -> ViewsReport:
    """Render :data:`DEMO_VIEWS` of the panorama file ``pano`` into ``out_dir``.

    Args:
        pano: an equirectangular panorama image (2:1).
        out_dir: the folder of the views (created); files in it are replaced atomically.
        size: (width, height) of each view, pixels.
        hfov_deg: horizontal field of view of each view, degrees, in (0, 180).
        pano_heading_deg: heading of the panorama's centre column, degrees.
        log: called with one line for the panorama and one per view, or None.

    Raises:
        InputError: the panorama cannot be read or decoded.
        ValueError: a bad size or field of view (from :meth:`gsvloc.Camera.from_fov`).
    """
    say = log or (lambda line: None)
    image = read_image(pano)
    width, height = size
    camera = _core.Camera.from_fov(hfov_deg, width, height)
    out = Path(out_dir)
    say(f"panorama {pano}: {image.shape[1]}x{image.shape[0]}, {1 if image.ndim == 2 else image.shape[2]} channel(s)")
    views: list[dict[str, Any]] = []
    images: list[np.ndarray] = []
    times_ms: list[float] = []
    for name, heading_deg, pitch_deg, roll_deg in DEMO_VIEWS:
        start = time.perf_counter()
        view = _core.backproject(image, camera, heading_deg, pitch_deg, roll_deg, pano_heading_deg)
        times_ms.append((time.perf_counter() - start) * 1e3)
        path = write_image_atomic(out / f"{name}.png", view)
        images.append(view)
        views.append({"file": path.name, "heading_deg": heading_deg, "pitch_deg": pitch_deg,
                      "roll_deg": roll_deg, "time_ms": round(times_ms[-1], 3)})
        say(f"{name:<14} heading {heading_deg:6.1f} pitch {pitch_deg:5.1f} roll {roll_deg:5.1f} -> {path}")
    write_image_atomic(out / "contact_sheet.jpg", contact_sheet(images, [v["file"][:-4] for v in views]))
    meta = {
        "pano": str(pano),
        "pano_size": [int(image.shape[1]), int(image.shape[0])],
        "pano_heading_deg": pano_heading_deg,
        "camera": {"fx": camera.fx, "fy": camera.fy, "cx": camera.cx, "cy": camera.cy,
                   "width": camera.width, "height": camera.height, "hfov_deg": hfov_deg},
        "views": views,
        "versions": _core.build_info(),
    }
    write_json_atomic(out / "views.json", meta)
    return ViewsReport(out, meta, times_ms)


__all__ = ["DEMO_VIEWS", "ViewsReport", "contact_sheet", "render_views"]
