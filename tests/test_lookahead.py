"""gsvloc.lookahead: frames read and VO steps computed ahead of the filter, in order, on one thread."""

from __future__ import annotations

import threading
import types

import numpy as np
import pytest

from gsvloc.io import InputError
from gsvloc.lookahead import FrameInputs

pytestmark = pytest.mark.unit


class FakeVo:
    """Records the frames it is given, and on which thread; its step is the running count."""

    def __init__(self) -> None:
        self.seen: list[tuple[float, str]] = []

    def add(self, image, t_s):
        self.seen.append((t_s, threading.current_thread().name))
        return ("step", len(self.seen), float(image[0, 0]))


def fake_drive(n: int, unreadable=(), broken=()):
    reads: list[int] = []

    def image(i):
        reads.append(i)
        if i in unreadable:
            raise InputError(f"frame {i} is truncated")
        if i in broken:
            raise RuntimeError(f"frame {i} broke")
        return np.full((4, 4), i, np.uint8)

    return types.SimpleNamespace(image=image, frame_t=np.arange(n) * 0.1, camera=None), reads


@pytest.mark.parametrize("lookahead", [0, 1, 3, 50])
def test_the_frames_and_steps_are_those_read_in_turn(lookahead):
    drive, _ = fake_drive(12, unreadable={4})
    vo = FakeVo()
    inputs = FrameInputs(drive, vo, 12, lookahead)
    got = [inputs.get(i) for i in range(12)]
    inputs.close()
    assert [g.vo_step for g in got] == [None if i == 4 else ("step", i + (i < 4), float(i)) for i in range(12)]
    assert got[4].image is None and "frame 4 is truncated" in got[4].image_error
    assert all(g.image_error == "" and g.image[0, 0] == i for i, g in enumerate(got) if i != 4)
    # The steps in frame order, the unreadable frame left out; on the worker thread when looking ahead.
    assert [t for t, _ in vo.seen] == [pytest.approx(0.1 * i) for i in range(12) if i != 4]
    threads = {name for _, name in vo.seen}
    assert threads == ({threading.current_thread().name} if lookahead == 0 else {"gsvloc-frames_0"})


def test_without_vo_only_the_images_are_read():
    drive, reads = fake_drive(5)
    inputs = FrameInputs(drive, None, 5, 2)
    got = [inputs.get(i) for i in range(5)]
    inputs.close()
    assert [g.vo_step for g in got] == [None] * 5 and reads == list(range(5))


def test_a_frame_that_raises_raises_at_that_frame_and_the_order_is_checked():
    drive, _ = fake_drive(6, broken={2})
    inputs = FrameInputs(drive, FakeVo(), 6, 4)
    try:
        assert inputs.get(0).image[0, 0] == 0 and inputs.get(1).image[0, 0] == 1  # frame 2 already read, not raised
        with pytest.raises(RuntimeError, match="frame 2 broke"):
            inputs.get(2)
        with pytest.raises(ValueError, match="expected frame 3, got 5"):
            inputs.get(5)
    finally:
        inputs.close()


def test_close_stops_reading_ahead():
    drive, reads = fake_drive(1000)
    inputs = FrameInputs(drive, FakeVo(), 1000, 5)
    inputs.get(0)
    inputs.close()
    assert len(reads) <= 6  # frame 0 and at most the 5 queued after it
    assert reads == list(range(len(reads)))
