"""pandas frames of points, residuals or analogs, reading only what is asked for.

>>> df = f.to_dataframe("points", frames=slice(100, 200), labels=["LASI"])  # doctest: +SKIP

Rows are indexed by ``(time, frame)``: seconds from the first stored frame (the
analog sample time for analogs) and the capture frame number. Point columns are
``(label, axis)`` pairs; residual and analog columns are labels. Labels keep the
file's order and are never merged: a label the file repeats gives a column per
occurrence (``df.attrs["duplicate_labels"]`` names them) and ``labels=["X"]``
selects every point called ``X``; pass indices to pick one.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Sequence
from typing import Any

import numpy as np
import pandas as pd

from ..file import C3DFile

__all__ = ["frame_indices", "label_indices", "to_dataframe"]

WHAT = ("points", "residuals", "analogs")


def frame_indices(frames: Any, n: int) -> np.ndarray | slice:
    """``frames`` (None, slice, int or int sequence of stored-frame indices) as a step-1
    slice when it is one, else an int64 array (negative indices count from the end)."""
    if frames is None:
        return slice(0, n)
    if isinstance(frames, slice):
        start, stop, step = frames.indices(n)
        if step == 1:
            return slice(start, max(start, stop))
        return np.arange(start, stop, step, dtype=np.int64)
    arr = np.asarray(frames)
    if arr.dtype == bool or arr.dtype.kind not in "iu" or arr.ndim > 1:
        raise TypeError("frames must be None, a slice, an int or a 1-d sequence of ints")
    arr = arr.reshape(-1).astype(np.int64)
    if arr.size and (arr.min() < -n or arr.max() >= n):
        raise IndexError(f"frame index out of range for {n} frames")
    return np.where(arr < 0, arr + n, arr)


def label_indices(labels: Sequence[str | int] | str | int | None,
                  names: Sequence[str]) -> np.ndarray:
    """Positions selected by ``labels``: a name gives every position it has, an int that
    position; unknown names raise ``KeyError`` naming them."""
    if labels is None:
        return np.arange(len(names), dtype=np.int64)
    if isinstance(labels, (str, int, np.integer)):
        labels = [labels]
    where: dict[str, list[int]] = {}
    for i, name in enumerate(names):
        where.setdefault(name, []).append(i)
    out: list[int] = []
    for lab in labels:
        if isinstance(lab, (int, np.integer)) and not isinstance(lab, bool):
            i = int(lab)
            if not -len(names) <= i < len(names):
                raise IndexError(f"label index {i} out of range for {len(names)} labels")
            out.append(i % len(names))
        elif isinstance(lab, str):
            if lab not in where:
                raise KeyError(f"no label {lab!r} (labels: {list(names)})")
            out.extend(where[lab])
        else:
            raise TypeError(f"labels must be str or int, not {type(lab).__name__}")
    return np.asarray(out, dtype=np.int64)


def _read(arr: Any, rows: np.ndarray | slice, cols: np.ndarray) -> np.ndarray:
    """``arr[rows][:, cols]`` decoding only the column span ``cols`` covers."""
    if cols.size == 0:
        block = arr[rows, 0:0]
    else:
        lo, hi = int(cols.min()), int(cols.max()) + 1
        block = arr[rows, lo:hi]
        if not (cols.size == hi - lo and np.array_equal(cols, np.arange(lo, hi))):
            block = block[:, cols - lo]
    return np.asarray(block)


def _sample_rows(frames: np.ndarray | slice, S: int) -> np.ndarray | slice:
    if isinstance(frames, slice):
        return slice(frames.start * S, frames.stop * S)
    return (frames[:, None] * S + np.arange(S, dtype=np.int64)).reshape(-1)


def _as_array(idx: np.ndarray | slice) -> np.ndarray:
    return np.arange(idx.start, idx.stop, dtype=np.int64) if isinstance(idx, slice) else idx


def _duplicates(names: Sequence[str]) -> list[str]:
    return sorted(k for k, v in Counter(names).items() if v > 1)


def to_dataframe(f: C3DFile, what: str = "points", frames: Any = None,
                 labels: Sequence[str | int] | str | int | None = None) -> pd.DataFrame:
    """A :class:`pandas.DataFrame` of ``what`` (``"points"``, ``"residuals"``, ``"analogs"``).

    ``frames`` selects stored frames (``None`` = all, a slice, or indices; for analogs
    every sample of those frames), ``labels`` point or channel labels (or indices).
    Only those frames are read and only the span of those labels decoded.
    ``df.attrs`` holds ``file``, ``what``, ``rate``, ``first_frame``, and per picked label
    ``units`` (``POINT:UNITS`` for points/residuals, ``ANALOG:UNITS`` for analogs) and
    ``descriptions``, and ``duplicate_labels`` (labels picked more than once).
    """
    if what not in WHAT:
        raise ValueError(f"what must be one of {WHAT}, not {what!r}")
    fidx = frame_indices(frames, f.frame_count)
    analog = what == "analogs"
    names = f.analog_labels if analog else f.point_labels
    cols = label_indices(labels, names)
    picked = [names[i] for i in cols]
    if analog:
        S = f.analog_samples_per_frame
        rows = _sample_rows(fidx, S) if f.analog_channel_count else slice(0, 0)
        data = _read(f.analogs, rows, cols)
        times = np.asarray(f.analog_times[rows], dtype=np.float64)
        frame_no = _as_array(rows) // max(S, 1) + f.first_frame
        rate, units = f.analog_rate, [f.analog_units[i] for i in cols]
        descriptions = [f.analog_descriptions[i] for i in cols]
    else:
        data = _read(f.points if what == "points" else f.residuals, fidx, cols)
        times = np.asarray(f.point_times[fidx], dtype=np.float64)
        frame_no = _as_array(fidx) + f.first_frame
        rate, units = f.point_rate, [f.point_units] * len(cols)
        descriptions = [f.point_descriptions[i] for i in cols]
    index = pd.MultiIndex.from_arrays([times, frame_no], names=["time", "frame"])
    if what == "points":
        columns = pd.MultiIndex.from_arrays(
            [np.repeat(np.asarray(picked, dtype=object), 3), np.tile(["x", "y", "z"], len(picked))],
            names=["label", "axis"])
        data = data.reshape(data.shape[0], 3 * len(picked))
    else:
        columns = pd.Index(picked, name="label", dtype=object)
    df = pd.DataFrame(data, index=index, columns=columns, copy=False)
    df.attrs.update(file=f.name, what=what, rate=rate, units=units, descriptions=descriptions,
                    duplicate_labels=_duplicates(picked), first_frame=f.first_frame)
    return df
