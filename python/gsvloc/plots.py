"""Headless plots of a run (matplotlib, Agg, PNG): the trajectory in ENU and the error per frame.

Convention:
    East/north metres in the drive's local ENU frame; times in seconds from
    the drive's start; cross-track errors positive to the left of the route,
    along-track errors positive ahead of the truth. Files are written atomically (a temporary file, then a
    rename), so a plot is either complete or absent.
"""

from __future__ import annotations

import io
import os
from pathlib import Path
from typing import Mapping

import numpy as np

from gsvloc.io import write_bytes_atomic

# One colour per source, the same in every plot.
COLORS = {"truth": "black", "gps": "tab:orange", "streetview": "tab:blue", "fused": "tab:green", "vo": "tab:purple",
          "smoothed": "tab:red"}


def _figure(width_in: float, height_in: float):
    import matplotlib

    matplotlib.use("Agg", force=False)
    from matplotlib.figure import Figure

    return Figure(figsize=(width_in, height_in), dpi=120, layout="constrained")


def _save(fig, path: str | os.PathLike) -> Path:
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png")
    return write_bytes_atomic(path, buffer.getvalue())


def plot_trajectory(path: str | os.PathLike, tracks: Mapping[str, np.ndarray], truth: np.ndarray | None = None,
                    title: str = "",
                    track_errors: Mapping[str, tuple[np.ndarray, np.ndarray, np.ndarray]] | None = None) -> Path:
    """The estimated tracks over the ground truth, east against north, equal axes; and their errors along the road.

    On a long straight road every track collapses into one line at the map's
    scale, so with ``track_errors`` a second panel shows, against the distance
    along the route, the signed cross-track error (top) and the along-track
    error (bottom) of each track (:func:`gsvloc.evaluate.along_cross_track_errors`).

    Args:
        path: the PNG to write.
        tracks: name -> (N, 2) east/north metres; "gps" and "streetview" are drawn as
            dots, every other track as a line.
        truth: (M, 2) the ground-truth polyline, or None.
        title: the plot's title.
        track_errors: name -> ``(station_m, cross_m, along_m)``, each (N,), or None
            for the map alone. NaN values are gaps; an all-NaN ``along_m`` (no
            timed truth) leaves its axis empty.
    """
    if track_errors:
        fig = _figure(13.0, 6.0)
        grid = fig.add_gridspec(2, 2, width_ratios=(1.0, 1.1))
        ax = fig.add_subplot(grid[:, 0])
        cross_ax = fig.add_subplot(grid[0, 1])
        along_ax = fig.add_subplot(grid[1, 1], sharex=cross_ax)
        _plot_track_errors(cross_ax, along_ax, track_errors)
    else:
        fig = _figure(7.0, 6.0)
        ax = fig.add_subplot()
    if truth is not None and len(truth):
        ax.plot(truth[:, 0], truth[:, 1], color=COLORS["truth"], lw=1.0, label="ground truth")
    for name, xy in tracks.items():
        xy = np.asarray(xy, float).reshape(-1, 2)
        ok = np.all(np.isfinite(xy), axis=1)
        color = COLORS.get(name)
        if name in ("gps", "streetview"):
            ax.plot(xy[ok, 0], xy[ok, 1], ".", ms=3.0, color=color, label=f"{name} ({ok.sum()})")
        else:
            ax.plot(np.where(ok, xy[:, 0], np.nan), np.where(ok, xy[:, 1], np.nan), "-", lw=1.2, color=color,
                    label=name)
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("east (m)")
    ax.set_ylabel("north (m)")
    ax.grid(True, lw=0.3)
    ax.legend(loc="best", fontsize="small")
    if title:
        (fig.suptitle if track_errors else ax.set_title)(title)
    return _save(fig, path)


def _plot_track_errors(cross_ax, along_ax, track_errors) -> None:
    for name, (station, cross, along) in track_errors.items():
        station, cross, along = (np.asarray(v, float) for v in (station, cross, along))
        order = np.argsort(station, kind="stable")
        style = "." if name in ("gps", "streetview") else "-"
        for axis, values in ((cross_ax, cross), (along_ax, along)):
            finite = np.isfinite(values)
            rmse = float(np.sqrt(np.mean(values[finite] ** 2))) if finite.any() else float("nan")
            axis.plot(station[order], values[order], style, ms=3.0, lw=1.0, color=COLORS.get(name),
                      label=f"{name}: RMS {rmse:.2f} m")
    for axis, label in ((cross_ax, "cross-track error (m)\n+ left of the route"),
                        (along_ax, "along-track error (m)\n+ ahead of the truth")):
        axis.axhline(0.0, color=COLORS["truth"], lw=0.8)
        axis.set_ylabel(label)
        axis.grid(True, lw=0.3)
        if axis.lines[1:]:
            axis.legend(loc="best", fontsize="small")
    cross_ax.set_title("errors against the ground truth along the route", fontsize="medium")
    cross_ax.tick_params(labelbottom=False)
    along_ax.set_xlabel("distance along the ground-truth route (m)")


def plot_errors(path: str | os.PathLike, series: Mapping[str, tuple[np.ndarray, np.ndarray]],
                xlabel: str = "time (s)", title: str = "") -> Path:
    """The error of each source per frame (the paper's per-frame error figure).

    Args:
        path: the PNG to write.
        series: name -> (x (N,), error_m (N,)); NaN errors are gaps. The legend gives
            each source's RMSE.
        xlabel: the x axis' label.
        title: the plot's title.
    """
    fig = _figure(8.0, 3.6)
    ax = fig.add_subplot()
    for name, (x, err) in series.items():
        x, err = np.asarray(x, float), np.asarray(err, float)
        finite = np.isfinite(err)
        rmse = float(np.sqrt(np.mean(err[finite] ** 2))) if finite.any() else float("nan")
        style = "." if name in ("gps", "streetview") else "-"
        ax.plot(x, err, style, ms=3.0, lw=1.0, color=COLORS.get(name), label=f"{name}: RMSE {rmse:.2f} m")
    ax.set_xlabel(xlabel)
    ax.set_ylabel("horizontal error (m)")
    ax.set_ylim(bottom=0.0)
    ax.grid(True, lw=0.3)
    ax.legend(loc="upper right", fontsize="small")
    if title:
        ax.set_title(title)
    return _save(fig, path)


__all__ = ["COLORS", "plot_errors", "plot_trajectory"]
