"""Progress reporting that suits both a terminal and a log file.

On a terminal a tqdm bar is drawn; when the stream is not a terminal (a CI log, a
file, a pipe) a bar would write a line per refresh, so a plain line is written each
time another ``every_percent`` of the work is done instead, and one at the end.

Convention:
    ``total`` counts items (frames, images, panoramas); lines go to ``sys.stderr``
    unless another stream is given.
"""

from __future__ import annotations

import sys
import time
from typing import IO, Any, Iterable, Iterator, TypeVar

T = TypeVar("T")


class Progress:
    """A progress display for ``total`` items: ``update(n)`` as they are done, ``close()`` at the end.

    Args:
        total: how many items the work has (0 or None: unknown, only the end is reported).
        desc: what is being done, the start of every line.
        unit: the items' name.
        enabled: False shows nothing at all.
        every_percent: off a terminal, a line each time this much more is done.
        stream: where to write (``sys.stderr``); a terminal gets a tqdm bar.
    """

    def __init__(self, total: int | None, desc: str, unit: str = "it", *, enabled: bool = True,
                 every_percent: float = 10.0, stream: IO[str] | None = None) -> None:
        if not 0.0 < every_percent <= 100.0:
            raise ValueError(f"Progress: every_percent must be in (0, 100] (got {every_percent!r})")
        self.total, self.desc, self.unit, self.enabled = (int(total) if total else 0), desc, unit, enabled
        self.every_percent = every_percent
        self.stream = stream if stream is not None else sys.stderr
        self.count = 0
        self._t0 = time.perf_counter()
        self._next_percent = every_percent
        self._closed = False
        self._bar: Any = None
        if enabled and _is_terminal(self.stream):
            from tqdm import tqdm

            self._bar = tqdm(total=self.total or None, desc=desc, unit=unit, file=self.stream, leave=False,
                             dynamic_ncols=True)

    def update(self, n: int = 1) -> None:
        """``n`` more items are done."""
        self.count += n
        if not self.enabled:
            return
        if self._bar is not None:
            self._bar.update(n)
            return
        if self.total > 0:
            percent = 100.0 * self.count / self.total
            if percent >= self._next_percent and self.count < self.total:
                self._line(f"{percent:.0f} %")
                while self._next_percent <= percent:
                    self._next_percent += self.every_percent

    def close(self) -> None:
        """The work has ended (done or not): the last line says how far it got."""
        if self._closed:
            return
        self._closed = True
        if self._bar is not None:
            self._bar.close()
        elif self.enabled:
            self._line("done" if self.total and self.count >= self.total else "stopped")

    def _line(self, what: str) -> None:
        of = f"/{self.total}" if self.total else ""
        elapsed = time.perf_counter() - self._t0
        print(f"{self.desc}: {what} ({self.count}{of} {self.unit}, {elapsed:.1f} s)", file=self.stream, flush=True)

    def __enter__(self) -> Progress:
        return self

    def __exit__(self, *exc_info) -> None:
        self.close()


def progress(iterable: Iterable[T], desc: str, unit: str = "it", *, total: int | None = None,
             enabled: bool = True, every_percent: float = 10.0, stream: IO[str] | None = None) -> Iterator[T]:
    """Yield from ``iterable`` while showing a :class:`Progress` (``total`` defaults to ``len(iterable)``)."""
    if total is None:
        try:
            total = len(iterable)  # type: ignore[arg-type]  # an iterable may have no length
        except TypeError:
            total = None
    with Progress(total, desc, unit, enabled=enabled, every_percent=every_percent, stream=stream) as bar:
        for item in iterable:
            yield item
            bar.update()


def _is_terminal(stream: IO[str]) -> bool:
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError):  # no isatty, or a closed stream
        return False


__all__ = ["Progress", "progress"]
