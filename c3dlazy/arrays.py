"""Lazy arrays over the frame records, with numpy slicing on the frame axis.

``f.points[a:b]`` turns the index into frame runs, asks the source for the
byte range of each run (a zero-copy view for mapped files and buffers), views
it as records and hands them to the one decode path in :mod:`c3dlazy.decode`.
Nothing is read before an index is applied; ``np.asarray(f.points)`` reads all.
"""

from __future__ import annotations

import numbers
from typing import Any, Callable

import numpy as np

from .errors import C3DError, LimitExceededError
from .layout import FrameLayout
from .source import StreamSource

__all__ = ["FrameReader", "LazyArray", "TimeAxis"]


class FrameReader:
    """Reads raw frame records ``[lo, hi)`` from a byte source."""

    def __init__(self, source, layout: FrameLayout) -> None:
        self.source = source
        self.layout = layout
        self.dtype = layout.record_dtype()

    def records(self, lo: int, hi: int) -> np.ndarray:
        n = hi - lo
        lay = self.layout
        if n <= 0 or lay.frame_bytes == 0:
            return np.zeros(max(n, 0), dtype=self.dtype)
        if isinstance(self.source, StreamSource):
            raise C3DError("a non-seekable stream can only be read in order: use iter_chunks()",
                           code="STREAM_RANDOM_ACCESS")
        offset = lay.frame_offset(lo)
        buf = self.source.view(offset, n * lay.frame_bytes, f"frames {lo}..{hi - 1}")
        return np.frombuffer(buf, dtype=self.dtype, count=n)

    def records_from_bytes(self, data: bytes, n: int) -> np.ndarray:
        return np.frombuffer(data, dtype=self.dtype, count=n)


def _frame_index(key: Any, n: int) -> tuple[slice | np.ndarray | int, bool]:
    """Normalise a first-axis key to a range slice, an int array, or an int (drop axis)."""
    if isinstance(key, slice):
        return slice(*key.indices(n)), False
    if isinstance(key, (numbers.Integral, np.integer)) and not isinstance(key, bool):
        i = int(key)
        if i < -n or i >= n:
            raise IndexError(f"index {i} is out of bounds for axis 0 with size {n}")
        return i % n if n else i, True
    arr = np.asarray(key)
    if arr.dtype == bool:
        if arr.shape != (n,):
            raise IndexError(f"boolean index of shape {arr.shape} does not match axis of size {n}")
        return np.nonzero(arr)[0], False
    if arr.dtype.kind not in "iu":
        raise IndexError(f"only integers, slices and integer or boolean arrays are valid "
                         f"indices, not {arr.dtype}")
    arr = arr.astype(np.int64).reshape(-1) if arr.ndim <= 1 else arr.astype(np.int64)
    if arr.size and (arr.min() < -n or arr.max() >= n):
        raise IndexError(f"index out of bounds for axis 0 with size {n}")
    return np.where(arr < 0, arr + n, arr), False


def _split(key: Any, ndim: int) -> tuple[Any, tuple]:
    if not isinstance(key, tuple):
        key = (key,)
    if any(k is Ellipsis for k in key):
        i = next(j for j, k in enumerate(key) if k is Ellipsis)
        fill = ndim - (len(key) - 1)
        key = key[:i] + (slice(None),) * fill + key[i + 1:]
    if len(key) > ndim:
        raise IndexError(f"too many indices: array is {ndim}-dimensional")
    if not key:
        return slice(None), ()
    return key[0], tuple(key[1:])


class LazyArray:
    """A read-only array whose rows are decoded from the file on demand.

    Supports ``shape``, ``dtype``, ``ndim``, ``len``, numpy-style indexing
    (int, slice with step, negative indices, integer and boolean arrays on the
    first axis; any numpy index on the others) and ``np.asarray``.
    """

    def __init__(self, name: str, shape: tuple[int, ...], dtype: np.dtype,
                 reader: FrameReader, decode: Callable[[np.ndarray, Any], np.ndarray],
                 rows_per_frame: int, max_bytes: int, select_inner: bool = True) -> None:
        self.name = name
        self.shape = tuple(int(s) for s in shape)
        self.dtype = np.dtype(dtype)
        self._reader = reader
        self._decode = decode
        self._rows = max(1, rows_per_frame)
        self._max_bytes = max_bytes
        self._select_inner = select_inner

    @property
    def ndim(self) -> int:
        return len(self.shape)

    @property
    def size(self) -> int:
        return int(np.prod(self.shape, dtype=np.int64))

    @property
    def nbytes(self) -> int:
        return self.size * self.dtype.itemsize

    def __len__(self) -> int:
        return self.shape[0]

    def _row_bytes(self) -> int:
        return int(np.prod(self.shape[1:], dtype=np.int64)) * self.dtype.itemsize

    def _check_budget(self, rows: int) -> None:
        need = rows * self._row_bytes()
        if need > self._max_bytes:
            raise LimitExceededError(
                f"reading {rows} rows of {self.name} needs {need} bytes, over the "
                f"max_read_bytes limit of {self._max_bytes}; slice it or use iter_chunks()",
                code="LIMIT_READ_BYTES", where=self.name)

    def _rows_range(self, start: int, stop: int, inner: Any) -> np.ndarray:
        """Decoded rows ``[start, stop)`` (step 1), inner index applied during decode."""
        if stop <= start:
            return self._decode(self._reader.records(0, 0), inner)[0:0]
        r = self._rows
        f0, f1 = start // r, -(-stop // r)
        out = self._decode(self._reader.records(f0, f1), inner)
        lo = start - f0 * r
        return out[lo:lo + (stop - start)]

    def _rows_at(self, rows: np.ndarray, inner: Any) -> np.ndarray:
        """Decoded rows at arbitrary positions (grouped into nearby runs, read once each)."""
        if rows.size == 0:
            return self._rows_range(0, 0, inner)
        uniq, inverse = np.unique(rows, return_inverse=True)
        r = self._rows
        frames = uniq // r
        fb = max(1, self._reader.layout.frame_bytes)
        gap = max(1, (64 * 1024) // fb)
        breaks = np.nonzero(np.diff(frames) > gap)[0] + 1
        parts = []
        for run in np.split(np.arange(uniq.size), breaks):
            lo_f, hi_f = int(frames[run[0]]), int(frames[run[-1]]) + 1
            block = self._decode(self._reader.records(lo_f, hi_f), inner)
            parts.append(block[uniq[run] - lo_f * r])
        got = np.concatenate(parts, axis=0)
        return got[inverse.reshape(-1)].reshape(rows.shape + got.shape[1:])

    def __getitem__(self, key: Any) -> np.ndarray:
        first, rest = _split(key, self.ndim)
        idx, drop = _frame_index(first, self.shape[0])
        inner = rest[0] if (rest and self._select_inner) else slice(None)
        tail = rest[1:] if (rest and self._select_inner) else rest
        int_inner = isinstance(inner, (numbers.Integral, np.integer))
        if int_inner:
            n1 = self.shape[1]
            if inner < -n1 or inner >= n1:
                raise IndexError(f"index {inner} is out of bounds for axis 1 with size {n1}")
            inner = slice(int(inner) % n1, int(inner) % n1 + 1)
        if isinstance(idx, slice):
            start, stop, step = idx.start, idx.stop, idx.step
            count = len(range(start, stop, step))
            self._check_budget(count)
            if step == 1:
                out = self._rows_range(start, stop, inner)
            elif step > 0 and count and (stop - start) <= 4 * count:
                out = self._rows_range(start, start + (count - 1) * step + 1, inner)[::step]
            else:
                out = self._rows_at(np.arange(start, stop, step, dtype=np.int64), inner)
        elif drop:
            out = self._rows_range(idx, idx + 1, inner)[0]
        else:
            self._check_budget(int(np.asarray(idx).size))
            out = self._rows_at(np.asarray(idx), inner)
        if int_inner:
            out = out[:, 0] if not drop else out[0]
        if tail:
            axes_before = (0 if drop else 1) + (0 if int_inner else 1)
            out = out[(slice(None),) * axes_before + tail]
        return out

    def __array__(self, dtype=None, copy=None) -> np.ndarray:
        out = self[:]
        return out if dtype is None else out.astype(dtype)

    def read(self) -> np.ndarray:
        """Everything, as a numpy array (``np.asarray(arr)``)."""
        return self[:]

    def __iter__(self):
        for i in range(self.shape[0]):
            yield self[i]

    def __repr__(self) -> str:
        return f"<LazyArray {self.name} shape={self.shape} dtype={self.dtype}>"


class TimeAxis:
    """Times ``start + i / rate`` of ``n`` samples, computed for the slice asked for."""

    def __init__(self, name: str, n: int, rate: float, start: float = 0.0) -> None:
        self.name = name
        self.shape = (int(n),)
        self.dtype = np.dtype(np.float64)
        self.rate = float(rate)
        self.start = float(start)

    ndim = 1

    def __len__(self) -> int:
        return self.shape[0]

    def __getitem__(self, key: Any) -> np.ndarray | float:
        idx, drop = _frame_index(key, self.shape[0])
        if self.rate <= 0:
            raise C3DError(f"{self.name}: the file gives no usable rate", code="RATE_INVALID")
        if isinstance(idx, slice):
            i = np.arange(idx.start, idx.stop, idx.step, dtype=np.float64)
        else:
            i = np.asarray(idx, dtype=np.float64)
        t = self.start + i / self.rate
        return float(t) if drop else t

    def __array__(self, dtype=None, copy=None) -> np.ndarray:
        out = self[:]
        return out if dtype is None else out.astype(dtype)

    def __repr__(self) -> str:
        return f"<TimeAxis {self.name} n={self.shape[0]} rate={self.rate:g}Hz>"
