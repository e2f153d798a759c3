"""The ROTATION (6-DOF) section (C3D-FORMAT.md 5.9, 8.7) as a lazy array.

Per point frame there are ``RATIO`` sub-frames of ``ROTATION:USED`` rotations, each 17
reals in the file float format: a 4x4 homogeneous transform in column-major order, then a
reliability; a negative (or non-finite) reliability marks the rotation invalid (NaN
matrix). The section starts at block ``ROTATION:DATA_START`` and holds
``frames x RATIO x USED x 68`` bytes; it is bounds-checked like the main data section:
a section that runs past the end of the file or overlaps the header, the parameter
section or the point data is an ERROR (strict mode raises; lenient mode keeps the whole
frames that lie clear).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from .arrays import LazyArray
from .errors import C3DError, Diagnostics, InvalidDataError, Severity, TruncatedError, guard
from .layout import ROTATION_BYTES, rotation_ratio, section_geometry
from .source import StreamSource

__all__ = ["ROTATION_BYTES", "Rotations", "read_rotations"]


class _Geometry:
    frame_bytes: int

    def __init__(self, frame_bytes: int) -> None:
        self.frame_bytes = frame_bytes


class _RotationReader:
    """``records(lo, hi)``: the bytes of rotation frames ``[lo, hi)`` as (n, FB) uint8."""

    def __init__(self, source: Any, offset: int, frame_bytes: int) -> None:
        self.source = source
        self.offset = offset
        self.layout = _Geometry(frame_bytes)

    def records(self, lo: int, hi: int) -> np.ndarray:
        fb = self.layout.frame_bytes
        n = max(0, hi - lo)
        if n == 0 or fb == 0:
            return np.zeros((n, fb), dtype=np.uint8)
        if isinstance(self.source, StreamSource):
            raise C3DError("a non-seekable stream cannot seek to the rotation section",
                           code="STREAM_RANDOM_ACCESS")
        buf = self.source.view(self.offset + lo * fb, n * fb, f"rotation frames {lo}..{hi - 1}")
        return np.frombuffer(buf, dtype=np.uint8, count=n * fb).reshape(n, fb)


class Rotations(LazyArray):
    """``(frames x RATIO, USED, 4, 4)`` float32 transforms (NaN where invalid), lazily.

    ``valid`` and ``reliability`` are lazy ``(frames x RATIO, USED)`` arrays; ``labels``,
    ``rate`` and ``ratio`` describe the section.
    """

    valid: LazyArray
    reliability: LazyArray
    labels: list[str]
    rate: float
    ratio: int

    def __repr__(self) -> str:
        return (f"<Rotations shape={self.shape} ratio={self.ratio} rate={self.rate:g}Hz "
                f"labels={self.labels[:4]}{'...' if len(self.labels) > 4 else ''}>")


def _scalar(f: Any, key: str, unsigned: bool = False) -> float | None:
    p = f.parameter_index.find(key)
    if p is None or p.type_code == -1:
        return None
    vals = np.asarray(f.unsigned_value(p.key) if unsigned and p.type_code in (1, 2)
                      else p.value, dtype=np.float64).reshape(-1)
    return float(vals[0]) if vals.size and math.isfinite(vals[0]) else None


def _ratio(f: Any, sink: Diagnostics) -> int:
    ratio = rotation_ratio(f.parameter_index, f.point_rate)
    if ratio is not None:
        return ratio
    sink.report("ROTATION_INVALID", "ROTATION:RATIO", "no usable ROTATION:RATIO or RATE; one "
                "rotation sub-frame per point frame assumed",
                raw=_scalar(f, "ROTATION:RATIO"), chosen=1)
    return 1


def _frames(f: Any, source: Any, start: int, fb: int, sink: Diagnostics) -> int:
    """Rotation frames that lie in the file clear of the header, the parameter records and
    the point data."""
    F = f.frame_count
    declared = _scalar(f, "ROTATION:FRAMES")
    if declared is not None and declared != F:
        sink.report("ROTATION_FRAMES_CONFLICT", "ROTATION:FRAMES", f"ROTATION:FRAMES is "
                    f"{declared:g}, the point data hold {F} frames; using {F}", raw=declared,
                    chosen=F, severity=Severity.INFO)
    if fb == 0 or F == 0:
        return F
    lay = f.layout
    keep = F
    walk = f.parameter_index.walk
    if walk.end > walk.start:    # the records walked, from the section's 4-byte head on
        keep = _clear_of(start, fb, keep, (walk.start - 4, walk.end), "the parameter section",
                         sink)
    if lay.frame_bytes:
        d0 = lay.data_offset
        keep = _clear_of(start, fb, keep, (d0, d0 + F * lay.frame_bytes), "the point data", sink)
    size = source.size
    if size is not None and start + keep * fb > size:
        fit = max(0, (size - start) // fb)
        sink.report("ROTATION_TRUNCATED", "rotation section", f"{keep} rotation frames of "
                    f"{fb} bytes from byte {start} run past the end of the file ({size} "
                    f"bytes); keeping {fit}", raw=keep, chosen=fit, severity=Severity.ERROR,
                    error=TruncatedError, offset=start)
        keep = fit
    return keep


def _clear_of(start: int, fb: int, keep: int, region: tuple[int, int], what: str,
              sink: Diagnostics) -> int:
    """``keep`` rotation frames from ``start``, cut to those before ``region`` if the
    section overlaps it (an ERROR: strict mode raises)."""
    r0, r1 = region
    end = start + keep * fb
    if not (keep and start < r1 and end > r0):
        return keep
    clear = max(0, (r0 - start) // fb) if start < r0 else 0
    sink.report("ROTATION_OVERLAP", "ROTATION:DATA_START", f"the rotation section (bytes "
                f"{start}..{end}) overlaps {what} (bytes {r0}..{r1}); keeping {clear} frames",
                raw=start, chosen=clear, severity=Severity.ERROR, error=InvalidDataError,
                offset=start)
    return clear


def _decode(f: Any, sink: Diagnostics, R: int, ratio: int):
    fmt_reals = f.parameter_index.fmt.reals

    def values(recs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        vals, reserved = fmt_reals(np.ascontiguousarray(recs).tobytes())
        if reserved:
            sink.report("DEC_RESERVED_OPERAND", "rotation section", f"{reserved} VAX reserved "
                        "operands in rotation reals", raw=reserved, chosen="nan",
                        severity=Severity.ERROR, error=InvalidDataError)
        vals = np.asarray(vals, dtype=np.float32).reshape(len(recs) * ratio, R, 17)
        rel = vals[..., 16]
        ok = np.isfinite(rel) & (rel >= 0)
        return vals, ok

    def matrices(recs: np.ndarray, sel: Any) -> np.ndarray:
        vals, ok = values(recs)
        m = vals[..., :16].reshape(len(vals), R, 4, 4).transpose(0, 1, 3, 2).copy()
        m[~ok] = np.nan
        return m[:, sel]

    def valid(recs: np.ndarray, sel: Any) -> np.ndarray:
        return values(recs)[1][:, sel]

    def reliability(recs: np.ndarray, sel: Any) -> np.ndarray:
        vals, ok = values(recs)
        rel = vals[..., 16].copy()
        rel[~ok] = np.nan
        return rel[:, sel]

    return matrices, valid, reliability


def read_rotations(f: Any, source: Any, sink: Diagnostics) -> Rotations | None:
    """The rotation section of ``f``, or ``None`` when the file has no ``ROTATION`` group."""
    with guard("reading the rotation section"):
        if "ROTATION" not in {k.upper() for k in f.groups}:
            return None
        R = int(_scalar(f, "ROTATION:USED", unsigned=True) or 0)
        ds = _scalar(f, "ROTATION:DATA_START", unsigned=True)
        ratio = _ratio(f, sink)
        if R and (ds is None or ds < 2):
            sink.report("ROTATION_INVALID", "ROTATION:DATA_START", f"ROTATION:DATA_START "
                        f"{ds} does not point past the header; no rotations read", raw=ds,
                        chosen=0, severity=Severity.ERROR, error=InvalidDataError)
            R = 0
        start, fb = section_geometry(ds, R, ratio) if R and ds is not None else (0, 0)
        frames = _frames(f, source, start, fb, sink) if R else f.frame_count
        reader = _RotationReader(source, start, fb)
        n = frames * ratio
        mats, valid, rel = _decode(f, sink, R, ratio)

        def lazy(name: str, shape: tuple[int, ...], dtype: Any, fn: Any) -> Any:
            def guarded(recs: np.ndarray, sel: Any) -> np.ndarray:
                f._check_open()
                with guard(f"decoding {name}"):
                    return fn(recs, sel)
            cls = Rotations if name == "rotations" else LazyArray
            return cls(name, shape, dtype, reader, guarded, ratio, f.read_cap)  # type: ignore

        out = lazy("rotations", (n, R, 4, 4), np.float32, mats)
        out.valid = lazy("rotations.valid", (n, R), np.bool_, valid)
        out.reliability = lazy("rotations.reliability", (n, R), np.float32, rel)
        labels = f.parameter_index.strings("ROTATION:LABELS")
        out.labels = (labels + [f"R{i + 1:03d}" for i in range(len(labels), R)])[:R]
        out.rate = f.point_rate * ratio
        out.ratio = ratio
        return out
