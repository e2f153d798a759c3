"""The decode kernels: raw frame records -> points, residuals, camera masks, analogs.

**One decode path**: lazy arrays, ``iter_chunks``, export and the writer's
self-check all call these functions on a structured record array (one row per
frame, dtype from :meth:`FrameLayout.record_dtype`). Everything is vectorised;
there is no Python loop per frame or per value.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import Diagnostics, Severity
from .layout import FrameLayout
from .numbers import vax_to_ieee

__all__ = ["AnalogCalibration", "PointDecoder", "decode_points", "decode_analogs",
           "decode_raw_analogs"]


@dataclass(frozen=True)
class AnalogCalibration:
    """Per-channel ``offset`` and combined ``factor = SCALE * GEN_SCALE`` (float64)."""

    offset: np.ndarray
    factor: np.ndarray
    unsigned: np.ndarray | None = None   # per channel: integer samples read as uint16

    @property
    def identity(self) -> bool:
        return bool(np.all(self.offset == 0) and np.all(self.factor == 1))


class PointDecoder:
    """Decodes the point block of frame records for one file (holds the report-once state)."""

    def __init__(self, layout: FrameLayout, sink: Diagnostics) -> None:
        self.layout = layout
        self.sink = sink
        self.scale = abs(layout.scale) if layout.scale else 1.0
        self._reported: set[str] = set()

    def _once(self, code: str, message: str, raw, chosen, severity=Severity.WARN) -> None:
        if code not in self._reported:
            self._reported.add(code)
            self.sink.report(code, "data section", message, raw=raw, chosen=chosen,
                             severity=severity)

    def _reals(self, raw: np.ndarray) -> np.ndarray:
        """Stored reals -> native float32 (one copy; DEC converted)."""
        if self.layout.processor == "dec":
            vals, reserved = vax_to_ieee(np.ascontiguousarray(raw))
            if reserved:
                self._once("DEC_RESERVED_OPERAND",
                           f"{reserved} VAX reserved operands in frame data read as NaN",
                           reserved, "nan")
            return vals
        return raw.astype(np.float32)

    def decode(self, raw_points: np.ndarray, want: tuple[bool, bool, bool] = (True, True, True)
               ) -> tuple[np.ndarray | None, np.ndarray | None, np.ndarray | None]:
        """``raw_points`` (n, P, 4) as stored -> (xyz (n,P,3), residual (n,P), cameras (n,P))."""
        want_xyz, want_res, want_cam = want
        n, p = raw_points.shape[:2]
        if self.layout.storage == "int":
            w4 = raw_points[..., 3].astype(np.int32)
            invalid = w4 < 0
            word = w4 & 0xFFFF
            unknown = None
            finite = None          # int16 coordinates are always finite
            xyz = None
            if want_xyz:
                xyz = raw_points[..., :3].astype(np.float32)
                xyz *= np.float32(self.layout.scale)
        else:
            if self.layout.processor == "dec":
                vals = self._reals(raw_points.reshape(n, p * 4)).reshape(n, p, 4)
                xyz = vals[..., :3] if want_xyz else None
                w4f = vals[..., 3]
            else:
                # Intel/MIPS: the coordinates are copied exactly once, here.
                xyz = raw_points[..., :3].astype(np.float32) if want_xyz else None
                w4f = raw_points[..., 3].astype(np.float32)
            # 5.4: NaN/inf coordinates are missing whatever W4 says; decided from the stored
            # coordinates so points, residuals and camera masks agree on validity even when
            # only one of them is decoded.
            coords = vals[..., :3] if self.layout.processor == "dec" else raw_points[..., :3]
            finite = np.isfinite(coords).all(axis=-1)
            w4_finite = np.isfinite(w4f)
            in_range = w4_finite & (w4f > -32769.0) & (w4f < 65536.0)
            unknown = ~in_range
            safe = np.where(in_range, w4f, 0.0)
            word = np.trunc(safe).astype(np.int64) & 0xFFFF
            invalid = in_range & ((safe < 0) | (word >= 0x8000))
            if unknown.any():
                self._once("W4_NONSTANDARD",
                           f"{int(unknown.sum())} fourth words are not a 16-bit residual/camera "
                           "word (non-integral, huge or NaN); residual and cameras unknown, "
                           "validity from the coordinates", "non-standard", "unknown")
            sat = in_range & (word == 0x7FFF)
            if sat.any():
                zero = np.all(raw_points[..., :3] == 0, axis=-1) if self.layout.processor != "dec" \
                    else np.all(vals[..., :3] == 0, axis=-1)
                odd = sat & zero
                if odd.any():
                    if self.sink.strict:
                        self._once("W4_NONSTANDARD",
                                   f"{int(odd.sum())} points at (0,0,0) with fourth word 32767 "
                                   "read as valid (the rule); lenient mode treats them as invalid",
                                   32767, "valid")
                    else:
                        invalid = invalid | odd
                        self._once("W4_32767_INVALID",
                                   f"{int(odd.sum())} points at (0,0,0) with fourth word 32767 "
                                   "treated as invalid", 32767, "invalid")
        missing = invalid
        if finite is not None:
            bad_xyz = ~finite
            if bad_xyz.any():
                newly = bad_xyz & ~invalid
                if newly.any():
                    self._once("NAN_COORDINATES",
                               f"{int(newly.sum())} points flagged valid have non-finite "
                               "coordinates; read as missing", "nan", "missing", Severity.INFO)
                missing = invalid | bad_xyz
        if xyz is not None:
            xyz[missing] = np.nan
        res = cam = None
        if want_res:
            res = (word & 0xFF).astype(np.float32)
            res *= np.float32(self.scale)
            res[missing] = np.nan
            if unknown is not None:
                res[unknown] = np.nan
        if want_cam:
            cam = ((word >> 8) & 0x7F).astype(np.uint8)
            cam[missing] = 0
            if unknown is not None:
                cam[unknown] = 0
        return xyz, res, cam


def decode_points(decoder: PointDecoder, records: np.ndarray, point_sel=slice(None),
                  want=(True, True, True)):
    raw = records["points"][:, point_sel]
    if raw.ndim == 2:      # a single point selected by an int
        raw = raw[:, None, :]
    return decoder.decode(raw, want)


def decode_raw_analogs(layout: FrameLayout, records: np.ndarray, sink: Diagnostics | None = None
                       ) -> np.ndarray:
    """Analog samples as stored, (n*S, A): int16/uint16 for integer files, float32 reals."""
    raw = records["analog"]
    n = raw.shape[0]
    flat = raw.reshape(n * layout.analog_samples_per_frame, layout.analog_channel_count)
    if layout.storage == "int":
        return flat.astype(np.uint16 if not layout.analog_signed else np.int16)
    if layout.processor == "dec":
        vals, reserved = vax_to_ieee(np.ascontiguousarray(flat))
        if reserved and sink is not None:
            sink.report("DEC_RESERVED_OPERAND", "analog data",
                        f"{reserved} VAX reserved operands in analog data read as NaN",
                        raw=reserved, chosen="nan")
        return vals
    return flat.astype(np.float32)


def decode_analogs(layout: FrameLayout, records: np.ndarray, cal: AnalogCalibration,
                   channel_sel=slice(None), sink: Diagnostics | None = None) -> np.ndarray:
    """Calibrated analogs ``(raw - OFFSET) * SCALE * GEN_SCALE`` as float32, (n*S, A').

    The subtraction and scaling run in float32 on values converted from int16 /
    uint16 (exact below 2**24), never in 16-bit arithmetic.
    """
    raw = records["analog"]
    n = raw.shape[0]
    S, A = layout.analog_samples_per_frame, layout.analog_channel_count
    flat = raw.reshape(n * S, A)
    if layout.processor == "dec" and layout.storage == "float":
        out = decode_raw_analogs(layout, records, sink)[:, channel_sel]
    else:
        out = flat[:, channel_sel].astype(np.float32)
    off = np.atleast_1d(cal.offset[channel_sel])
    fac = np.atleast_1d(cal.factor[channel_sel])
    if out.ndim == 1:
        out = out[:, None]
    if cal.unsigned is not None and layout.storage == "int" and layout.analog_signed:
        cols = np.nonzero(np.atleast_1d(cal.unsigned[channel_sel]))[0]
        if cols.size:
            sub = out[:, cols]
            sub[sub < 0] += np.float32(65536.0)
            out[:, cols] = sub
    if np.any(off != 0):
        out -= off.astype(np.float32)
    if np.any(fac != 1):
        out *= fac.astype(np.float32)
    return out
