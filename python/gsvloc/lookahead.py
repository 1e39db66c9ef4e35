"""A drive's frames read, their VO steps and street-view features computed in order, on a thread ahead of the filter.

A VO step (:meth:`gsvloc.vo.VisualOdometry.add`) depends only on the images and
the AR poses, never on the filter, and a street-view frame's SIFT features and
K-VLD pyramid (:func:`gsvloc.localize.extract_frame_features`) only on its
image. So :func:`gsvloc.localize_sequence` can have them computed for the
frames ahead while the filter, and the street-view fix that the filter's prior
needs, work on the current one. They are computed one frame after another, in
frame order, on a single worker thread: the same as in the calling thread, bit
for bit, so the run's output does not depend on the look-ahead. OpenCV and the
native core release the GIL, so on 2 cores the two run side by side.
"""

from __future__ import annotations

from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np

from gsvloc.drive import Drive
from gsvloc.io import InputError
from gsvloc.localize import FrameFeatures, LocalizeOptions, extract_frame_features
from gsvloc.vo import VisualOdometry, VoStep


@dataclass(frozen=True, eq=False)
class FrameInput:
    """One frame's image (None when it cannot be read, with why), its VO step (None without VO or image) and,
    on a street-view frame read ahead, its features for localize_frame (None: localize_frame extracts them)."""

    image: np.ndarray | None
    image_error: str
    vo_step: VoStep | None
    features: FrameFeatures | None = None


class FrameInputs:
    """Frame ``i``'s :class:`FrameInput`, for ``i`` = 0, 1, ... in turn (:meth:`get`).

    With ``lookahead`` > 0 a worker thread reads up to that many frames beyond the
    one asked for and computes their VO steps and, on every ``streetview_every``-th
    frame (0: none), their features under ``localize``; with 0 each frame is read
    when it is asked for, in the calling thread, and its features are left to
    localize_frame. An exception while reading a frame or in its VO step is raised
    by :meth:`get` of that frame; features that cannot be extracted are left to
    localize_frame, which says why. :meth:`close` stops the worker (waiting for the
    frame it is on) and drops what it read ahead.
    """

    def __init__(self, drive: Drive, vo: VisualOdometry | None, num_frames: int, lookahead: int,
                 streetview_every: int = 0, localize: LocalizeOptions | None = None) -> None:
        self.drive, self.vo, self.num_frames, self.lookahead = drive, vo, num_frames, lookahead
        self.streetview_every, self.localize = streetview_every, localize
        self._pool = ThreadPoolExecutor(1, thread_name_prefix="gsvloc-frames") if lookahead > 0 else None
        self._pending: dict[int, Future[FrameInput]] = {}
        self._next = 0  # the next frame to queue
        self._expected = 0  # the next frame get() may be asked for

    def _read(self, i: int) -> FrameInput:
        image, error = None, ""
        if self.drive.image is not None:
            try:
                image = self.drive.image(i)
            except (InputError, OSError, ValueError) as exc:
                error = str(exc)
        step = self.vo.add(image, float(self.drive.frame_t[i])) if self.vo is not None and image is not None else None
        features = None
        k, camera = self.streetview_every, self.drive.camera
        if self._pool is not None and k > 0 and i % k == 0 and image is not None and camera is not None:
            try:
                features = extract_frame_features(image, camera, self.localize)
            except (ValueError, TypeError):  # left to localize_frame, which raises or reports it
                features = None
        return FrameInput(image, error, step, features)

    def get(self, i: int) -> FrameInput:
        """Frame ``i`` (frames are taken in order, each once)."""
        if i != self._expected:
            raise ValueError(f"FrameInputs.get: frames are taken in order (expected frame {self._expected}, got {i})")
        self._expected += 1
        if self._pool is None:
            return self._read(i)
        while self._next < min(self.num_frames, i + 1 + self.lookahead):
            self._pending[self._next] = self._pool.submit(self._read, self._next)
            self._next += 1
        return self._pending.pop(i).result()

    def close(self) -> None:
        if self._pool is not None:
            for future in self._pending.values():
                future.cancel()
            self._pending.clear()
            self._pool.shutdown(wait=True, cancel_futures=True)


__all__ = ["FrameInput", "FrameInputs"]
