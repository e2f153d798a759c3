"""The decode kernels: raw frame records -> points, residuals, camera masks, analogs.

**One decode path**: lazy arrays, ``iter_chunks``, export and the writer's
self-check all call these functions on a structured record array (one row per
frame, dtype from :meth:`FrameLayout.record_dtype`). Everything is vectorised;
there is no Python loop per frame or per value.
"""

from __future__ import annotations

import math
import sys
from dataclasses import dataclass

import numpy as np

from . import _accel, parallel
from .errors import Diagnostics, Severity
from .layout import FrameLayout
from .numbers import vax_to_ieee

__all__ = [
    "SENTINEL",
    "AnalogCalibration",
    "FlagStats",
    "PointDecoder",
    "decode_analogs",
    "decode_points",
    "decode_raw_analogs",
]


@dataclass(frozen=True)
class AnalogCalibration:
    """Per-channel ``offset`` and combined ``factor = SCALE * GEN_SCALE`` (float64)."""

    offset: np.ndarray
    factor: np.ndarray
    unsigned: np.ndarray | None = None   # per channel: integer samples read as uint16


def _as_words(a: np.ndarray) -> np.ndarray:
    """The same bytes as native unsigned words (copies between them are bit-exact)."""
    return a.view(f"u{a.dtype.itemsize}")


def _compact_by_columns(src: np.ndarray, dst: np.ndarray) -> None:
    s, d = _as_words(src), _as_words(dst)
    for k in range(3):
        d[..., k] = s[..., k]


def _compact_overlapping(src: np.ndarray, dst: np.ndarray) -> None:
    """Copy words 0..2 of every 4-word point record of ``src`` (n, P, 4) into ``dst`` (n, P, 3).

    One strided copy of whole 4-word records, each written 3 words after the previous
    one: the fourth word of record i lands on the first word of record i+1, which the
    forward copy overwrites next. The last record of the block goes by its 3 words, so
    nothing is written outside ``dst``. Bit-exact (a byte copy), any byte order.
    """
    n, p = src.shape[:2]
    w = src.dtype.itemsize
    rec = np.dtype(f"V{4 * w}")
    whole = src.view(rec)[..., 0]                  # (n, P) records, 4w bytes each
    buf = dst.reshape(-1).view(np.uint8)
    if n > 1:
        np.copyto(np.ndarray((n - 1, p), rec, buf, 0, (3 * w * p, 3 * w)), whole[:-1])
    if p > 1:
        np.copyto(np.ndarray((p - 1,), rec, buf, 3 * w * p * (n - 1), (3 * w,)), whole[-1, :-1])
    _as_words(dst)[-1, -1] = _as_words(src)[-1, -1, :3]


def _overlapping_copy_works() -> bool:
    """numpy copies a strided array front to back (checked once, here, on both word sizes)."""
    for dtype, out in (("<f4", "<f4"), (">f4", "=f4"), (">i2", ">i2")):
        src = np.arange(5 * 7 * 4 + 1, dtype=dtype)[1:].reshape(5, 7, 4)   # unaligned too
        for sub in (src, src[:, 1:6], src[:1], src[:, :1]):
            got = np.zeros((*sub.shape[:2], 3), out)
            _compact_overlapping(sub, got)
            if got.tobytes() != np.ascontiguousarray(sub[..., :3]).tobytes():
                return False
    return True


#: copies the X, Y, Z words of (n, P, 4) point records into a contiguous (n, P, 3) array:
#: the fast overlapping record copy when this numpy does it as assumed, else column by column
compact_xyz = _compact_overlapping if _overlapping_copy_works() else _compact_by_columns

#: (low, high): the byte of a native 16-bit word that holds its low / high 8 bits
_BYTE_OF_WORD = (0, 1) if sys.byteorder == "little" else (1, 0)

#: the ``kind`` of :func:`c3dlazy._kernels.points_real` for each processor's reals
_REAL_KIND = {"intel": 0, "mips": 1, "dec": 2}

#: three NaN coordinates as one 12-byte item, scattered by point index
_NAN_XYZ = np.full(3, np.nan, np.float32).view("V12")[0]


def _check_out(out: np.ndarray | None, shape: tuple[int, ...], dtype: type) -> np.ndarray | None:
    if out is not None and (out.shape != shape or out.dtype != np.dtype(dtype)
                            or not out.flags.c_contiguous or not out.flags.writeable):
        raise ValueError(f"out must be a writeable C-contiguous {np.dtype(dtype)} array of "
                         f"shape {shape}, not {out.dtype} {out.shape}")
    return out


#: giant.c3d (c3d.org/sample_16) marks gaps with the coordinate 1.0e9 (C3D-FORMAT.md 5.4)
SENTINEL = 1e9


@dataclass
class FlagStats:
    """What one decode pass saw of the fourth-word flags (C3D-FORMAT.md 5.4, 9.2 #29).

    ``flagged`` counts samples whose fourth word says invalid; over those, ``nonfinite``
    counts non-finite coordinates and ``lo``/``hi`` bound the others (sentinels excluded).
    """

    samples: int = 0
    flagged: int = 0
    nonfinite: int = 0
    lo: float = float("inf")
    hi: float = float("-inf")

    def add(self, samples: int, flagged_xyz: np.ndarray) -> None:
        self.samples += samples
        self.flagged += len(flagged_xyz)
        if not len(flagged_xyz):
            return
        finite = np.isfinite(flagged_xyz)
        self.nonfinite += int(flagged_xyz.size - np.count_nonzero(finite))
        real = flagged_xyz[finite & (np.abs(flagged_xyz) < SENTINEL)]
        if real.size:
            self.lo = min(self.lo, float(real.min()))
            self.hi = max(self.hi, float(real.max()))

    def merge(self, other: FlagStats) -> None:
        """Add the counts of another pass over other frames (a parallel range)."""
        self.samples += other.samples
        self.flagged += other.flagged
        self.nonfinite += other.nonfinite
        self.lo = min(self.lo, other.lo)
        self.hi = max(self.hi, other.hi)

    @property
    def all_invalid_but_real(self) -> bool:
        """Every sample flagged, every coordinate finite, and the coordinates vary."""
        return (self.samples > 0 and self.flagged == self.samples and self.nonfinite == 0
                and self.hi > self.lo)


class _RangeWork:
    """What one thread needs to decode one range of frames: block-sized buffers (the
    compacted integer words, the fourth words, contiguous and native), its own flag
    counters, and the diagnostics it found, kept in order until the range is done (so
    the file reports them as a single-threaded decode would: first range first)."""

    def __init__(self, storage: str, rows: int, points: int, raw_dtype: np.dtype,
                 count_flags: bool) -> None:
        self.words = np.empty((rows, points, 3), raw_dtype) if storage == "int" else None
        self.w4 = np.empty((rows, points), np.int16 if storage == "int" else np.float32)
        self._words16: np.ndarray | None = None
        self._records: np.ndarray | None = None
        self.stats = FlagStats() if count_flags else None
        self.reports: list[tuple] = []
        self._special: tuple[np.ndarray, np.ndarray] | None = None

    def special_buffers(self) -> tuple[np.ndarray, np.ndarray]:
        """Reused (index int64, value float32) buffers of a block's size, which the kernels
        fill with the special fourth words (every point, at most)."""
        if self._special is None:
            size = self.w4.size
            self._special = (np.empty(size, np.int64), np.empty(size, np.float32))
        return self._special

    def vax_records(self, rows: int) -> np.ndarray:
        """A reused float32 (rows, P, 4) buffer for a block's converted VAX records."""
        if self._records is None:
            self._records = np.empty((*self.w4.shape, 4), np.float32)
        return self._records[:rows]

    def int16_words(self, w4: np.ndarray) -> np.ndarray:
        """The block's real fourth words cast to int16 (truncated) in a reused buffer."""
        if self._words16 is None:
            self._words16 = np.empty(self.w4.shape, np.int16)
        out = self._words16[:len(w4)]
        np.copyto(out, w4, casting="unsafe")
        return out

    def once(self, code: str, message: str, raw, chosen, severity=Severity.WARN) -> None:
        self.reports.append((code, message, raw, chosen, severity))

    def reserved(self, count: int) -> None:
        """Report a block's VAX reserved operands (read as NaN), if it had any."""
        if count:
            self.once("DEC_RESERVED_OPERAND",
                      f"{count} VAX reserved operands in frame data read as NaN", count, "nan")


class PointDecoder:
    """Decodes the point block of frame records for one file (holds the report-once state)."""

    def __init__(self, layout: FrameLayout, sink: Diagnostics, keep_invalid: bool = False
                 ) -> None:
        self.layout = layout
        self.sink = sink
        #: ``invalid_points="keep"``: flagged points keep their stored coordinates (not
        #: residuals or cameras); |coordinate| >= SENTINEL and non-finite stay missing
        self.keep_invalid = keep_invalid
        self.scale = abs(layout.scale) if layout.scale else 1.0
        self._reported: set[str] = set()

    def _once(self, code: str, message: str, raw, chosen, severity=Severity.WARN) -> None:
        if code not in self._reported:
            self._reported.add(code)
            self.sink.report(code, "data section", message, raw=raw, chosen=chosen,
                             severity=severity)

    #: raw point bytes per decode block: one block's raw records, outputs and temporaries
    #: stay in the CPU cache between the passes (measured: 1 << 19 to 1 << 20 is best here,
    #: smaller blocks lose to the fixed cost of the ~12 numpy calls a block takes)
    BLOCK_BYTES = 1 << 20

    def decode(self, raw_points: np.ndarray, want: tuple[bool, bool, bool] = (True, True, True),
               out: tuple[np.ndarray | None, np.ndarray | None, np.ndarray | None] | None = None,
               stats: FlagStats | None = None
               ) -> tuple[np.ndarray | None, np.ndarray | None, np.ndarray | None]:
        """``raw_points`` (n, P, 4) as stored -> (xyz (n,P,3), residual (n,P), cameras (n,P)).

        Outputs are allocated once (or are the caller's ``out`` arrays: C-contiguous,
        of the output's shape and dtype) and filled block by block, each block in one
        cache-sized pass: the X, Y, Z words are compacted by one record copy straight
        into the output and converted in place, the fourth words copied once into a
        contiguous block buffer; the common case (a standard fourth word, finite
        coordinates) then costs one comparison of the fourth words and one dot product;
        the rare cases (invalid, non-standard words, non-finite coordinates) go by index.
        A large read is cut into frame ranges on block boundaries, decoded in parallel
        threads (:mod:`c3dlazy.parallel`); their reports are replayed in range order.
        """
        want_xyz, want_res, want_cam = want
        n, p = raw_points.shape[:2]
        o_xyz, o_res, o_cam = out if out is not None else (None, None, None)
        record_bytes = 4 * raw_points.dtype.itemsize * p        # stored bytes per frame
        step = max(1, self.BLOCK_BYTES // max(1, record_bytes))
        xyz = None
        if want_xyz:
            xyz = _check_out(o_xyz, (n, p, 3), np.float32)
            if xyz is None:
                xyz = np.empty((n, p, 3), np.float32)
        res = cam = None
        if want_res:
            res = _check_out(o_res, (n, p), np.float32)
            res = np.empty((n, p), np.float32) if res is None else res
        if want_cam:
            cam = _check_out(o_cam, (n, p), np.uint8)
            cam = np.empty((n, p), np.uint8) if cam is None else cam

        def work(lo: int, hi: int) -> _RangeWork:
            return self._decode_range(raw_points[lo:hi],
                                      None if xyz is None else xyz[lo:hi],
                                      None if res is None else res[lo:hi],
                                      None if cam is None else cam[lo:hi],
                                      step, stats is not None)

        for done in parallel.run_parts(work, parallel.split(n, record_bytes, align=step)):
            for report in done.reports:
                self._once(*report)
            if stats is not None and done.stats is not None:
                stats.merge(done.stats)
        return xyz, res, cam

    def _decode_range(self, raw: np.ndarray, xyz: np.ndarray | None, res: np.ndarray | None,
                      cam: np.ndarray | None, step: int, count_flags: bool) -> _RangeWork:
        """Frames of one range, block by block (runs in a worker thread)."""
        n, p = raw.shape[:2]
        work = _RangeWork(self.layout.storage, min(n, step), p, raw.dtype, count_flags)
        # validity needs the coordinates even when only residuals or cameras are asked
        # for: then they go to a block-sized scratch buffer, not a full-size output
        coords_scratch = None if xyz is not None else np.empty((min(n, step), p, 3),
                                                               np.float32)
        # casts of non-standard fourth words (NaN, huge) are fixed by index afterwards
        with np.errstate(invalid="ignore", over="ignore"):
            for lo in range(0, n, step):
                hi = min(n, lo + step)
                coords = xyz[lo:hi] if xyz is not None else coords_scratch[:hi - lo]  # type: ignore[index]
                self._decode_block(raw[lo:hi], coords,
                                   None if res is None else res[lo:hi],
                                   None if cam is None else cam[lo:hi],
                                   work)
        return work

    def _decode_block(self, raw: np.ndarray, xyz: np.ndarray, res: np.ndarray | None,
                      cam: np.ndarray | None, work: _RangeWork) -> None:
        stats = work.stats
        if raw.size == 0:
            if stats is not None:
                stats.add(0, xyz.reshape(-1, 3)[:0])
            return
        kernels = _accel.kernels()
        if kernels is None:
            flagged, unknown, finite = self._numpy_block(raw, xyz, res, cam, work)
        else:
            flagged, unknown, finite = self._fused_block(kernels, raw, xyz, res, cam, work)
        missing = flagged
        if self.layout.storage != "int":
            missing = self._with_nonfinite(xyz, flagged, work, finite)
        flat = xyz.reshape(-1, 3)
        if stats is not None:
            stats.add(flat.shape[0], flat[flagged])
        if self.keep_invalid:
            self._keep_flagged(flat, flagged)
        elif missing.size:
            xyz.view("V12").reshape(-1)[missing] = _NAN_XYZ
        if res is not None or cam is not None:
            gone = missing if unknown is None or not unknown.size else np.union1d(missing,
                                                                                  unknown)
            if res is not None:
                res.reshape(-1)[gone] = np.nan
            if cam is not None:
                cam.reshape(-1)[gone] = 0

    def _numpy_block(self, raw: np.ndarray, xyz: np.ndarray, res: np.ndarray | None,
                     cam: np.ndarray | None, work: _RangeWork
                     ) -> tuple[np.ndarray, np.ndarray | None, bool | None]:
        """The reference path: coordinates into ``xyz``, residuals and cameras of every
        fourth word; returns (flagged index, unknown index, None: finiteness not known)."""
        unknown = None
        if self.layout.storage == "int":
            w4 = self._int_coordinates(raw, xyz, work)
            flagged = np.flatnonzero(w4 < 0)
        else:
            w4 = self._real_coordinates(raw, xyz, work)
            # 0 <= W4 < 32767.0 is the common, standard case: everything else goes by index
            special = np.flatnonzero(w4.view(np.uint32) >= np.uint32(0x46FFFE00))
            flagged, unknown = self._classify_specials(w4.reshape(-1)[special], special, xyz,
                                                       work)
        if res is not None or cam is not None:
            self._residuals_and_cameras(w4, work, res, cam)
        return flagged, unknown, None

    def _fused_block(self, kernels, raw: np.ndarray, xyz: np.ndarray, res: np.ndarray | None,
                     cam: np.ndarray | None, work: _RangeWork
                     ) -> tuple[np.ndarray, np.ndarray | None, bool | None]:
        """:meth:`_numpy_block` in one compiled pass per block (``c3dlazy._kernels``): the
        same values, then the same handling of the special fourth words by index."""
        idx, w4v = work.special_buffers()
        if self.layout.storage == "int":
            big = raw.dtype.byteorder == ">" or (raw.dtype.byteorder == "="
                                                 and sys.byteorder == "big")
            count = kernels.points_int(raw, big, self.layout.scale, self.scale, xyz, res, cam,
                                       idx)
            return idx[:count], None, None
        kind = _REAL_KIND[self.layout.processor]
        count, finite, reserved = kernels.points_real(raw, kind, self.scale, xyz, res, cam,
                                                      idx, w4v)
        work.reserved(reserved)
        special = idx[:count]
        flagged, unknown = self._classify_specials(w4v[:count], special, xyz, work)
        return flagged, unknown, finite

    def _int_coordinates(self, raw: np.ndarray, xyz: np.ndarray, scratch: _RangeWork
                         ) -> np.ndarray:
        """Integers: X, Y, Z compacted into block scratch, converted, scaled in place;
        returns the fourth words (int16, contiguous)."""
        n = len(raw)                      # the last block of a range is shorter
        assert scratch.words is not None  # made for integer storage
        words, w4 = scratch.words[:n], scratch.w4[:n]
        compact_xyz(raw, words)
        np.copyto(xyz, words, casting="unsafe")
        xyz *= np.float32(self.layout.scale)
        np.copyto(w4, raw[..., 3], casting="unsafe")
        return w4

    def _real_coordinates(self, raw: np.ndarray, xyz: np.ndarray, scratch: _RangeWork
                          ) -> np.ndarray:
        """Reals: X, Y, Z copied exactly once into ``xyz`` (IEEE: converted in place there;
        VAX: converted before, in block scratch); returns the fourth words as native
        float32 (contiguous)."""
        w4 = scratch.w4[:len(raw)]        # the last block of a range is shorter
        if self.layout.processor == "dec":
            # whole records converted into cache-resident scratch (one pass over
            # contiguous words), then compacted from there like IEEE records
            recs = scratch.vax_records(len(raw))
            _vals, reserved = vax_to_ieee(raw, out=recs)
            compact_xyz(recs, xyz)
            np.copyto(w4, recs[..., 3])
            scratch.reserved(reserved)
        else:
            compact_xyz(raw, xyz)
            if self.layout.processor == "mips":
                xyz.byteswap(inplace=True)
            np.copyto(w4, raw[..., 3])      # a byte-order conversion is bit-exact
        return w4

    def _with_nonfinite(self, xyz: np.ndarray, missing: np.ndarray, work: _RangeWork,
                        finite: bool | None) -> np.ndarray:
        """``missing`` plus the points with a non-finite coordinate (reported once).

        ``finite``: what the kernel saw (None: not known). Else the common case is one
        dot product: it is finite only if every coordinate is (an overflow of finite
        squares only sends the block to the exact test)."""
        if finite:
            return missing
        flat = xyz.reshape(-1)
        if finite is None and math.isfinite(np.dot(flat, flat)):
            return missing
        bad = np.flatnonzero(~np.isfinite(xyz).all(axis=-1))
        if not bad.size:
            return missing
        newly = np.setdiff1d(bad, missing, assume_unique=False)
        if newly.size:
            work.once("NAN_COORDINATES",
                       f"{newly.size} points flagged valid have non-finite "
                       "coordinates; read as missing", "nan", "missing", Severity.INFO)
        return np.union1d(missing, bad)

    def _residuals_and_cameras(self, w4: np.ndarray, work: _RangeWork, res: np.ndarray | None,
                               cam: np.ndarray | None) -> None:
        """Residual (low byte x scale) and camera mask (bits 8-14) of every fourth word
        (missing and unknown points are fixed by index afterwards).

        Reals are cast to 16-bit words first (truncation; every word outside 0..32767 is
        invalid or unknown and fixed by index), then each byte of the word is read
        through a byte view: no 32-bit or float64 temporaries."""
        word = w4 if w4.dtype == np.int16 else work.int16_words(w4)
        low, high = _BYTE_OF_WORD
        octets = word.view(np.uint8).reshape(*word.shape, 2)
        if res is not None:
            np.multiply(octets[..., low], np.float32(self.scale), out=res)
        if cam is not None:
            np.bitwise_and(octets[..., high], 0x7F, out=cam)

    def _keep_flagged(self, flat: np.ndarray, flagged: np.ndarray) -> None:
        """``invalid_points="keep"``: only non-finite and sentinel coordinates are missing."""
        if not flat.size:
            return
        with np.errstate(invalid="ignore"):
            bad = ~(np.abs(flat) < np.float32(SENTINEL)).all(axis=-1)   # NaN compares False
        if bad.any():
            flat[bad] = np.nan

    def _classify_specials(self, picked: np.ndarray, idx: np.ndarray, xyz: np.ndarray,
                           work: _RangeWork) -> tuple[np.ndarray, np.ndarray]:
        """Fourth words outside 0..32767 (C3D-FORMAT.md 5.4), ``picked`` at point index
        ``idx``: (invalid index, unknown index)."""
        if idx.size == 0:
            return idx, idx
        bits = picked.view(np.uint32)
        if ((bits > 0x80000000) & (bits < 0xC7000100)).all():
            # the usual case: every special is negative and above -32769.0 (e.g. -1.0):
            # all invalid, none unknown, none saturated, as the float64 rule below says
            return idx, idx[:0]
        v = picked.astype(np.float64)
        in_range = np.isfinite(v) & (v > -32769.0) & (v < 65536.0)
        unknown = idx[~in_range]
        safe = np.where(in_range, v, 0.0)
        word = np.trunc(safe).astype(np.int64) & 0xFFFF
        invalid = in_range & ((safe < 0) | (word >= 0x8000))
        if unknown.size:
            work.once("W4_NONSTANDARD",
                       f"{unknown.size} fourth words are not a 16-bit residual/camera word "
                       "(non-integral, huge or NaN); residual and cameras unknown, validity "
                       "from the coordinates", "non-standard", "unknown")
        sat = in_range & (word == 0x7FFF)
        if sat.any():
            zero = np.all(xyz.reshape(-1, 3)[idx[sat]] == 0, axis=-1)
            odd = idx[sat][zero]
            if odd.size:
                if self.sink.strict:
                    work.once("W4_NONSTANDARD",
                               f"{odd.size} points at (0,0,0) with fourth word 32767 read as "
                               "valid (the rule); lenient mode treats them as invalid",
                               32767, "valid")
                else:
                    work.once("W4_32767_INVALID",
                               f"{odd.size} points at (0,0,0) with fourth word 32767 treated "
                               "as invalid", 32767, "invalid")
                    invalid = invalid.copy()
                    invalid[np.nonzero(sat)[0][zero]] = True
        return idx[invalid], unknown


def decode_points(decoder: PointDecoder, records: np.ndarray, point_sel=slice(None),
                  want=(True, True, True), out=None, stats: FlagStats | None = None):
    """Points of ``records``; ``point_sel`` (an int, a slice or an int array of point
    indices) is applied to the stored records first, so only the selected points are
    decoded; ``out`` and ``stats`` as in :meth:`PointDecoder.decode`."""
    raw = records["points"]
    if isinstance(point_sel, np.ndarray):
        raw = raw[:, point_sel.reshape(-1)]       # gathers just those points' records
    else:
        raw = raw[:, point_sel]
    if raw.ndim == 2:      # a single point selected by an int
        raw = raw[:, None, :]
    return decoder.decode(raw, want, out, stats)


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


def _vax_into(src: np.ndarray, out: np.ndarray) -> int:
    """VAX reals of ``src`` (3-D, any strides) into ``out`` (C order); reserved operands."""
    kernels = _accel.kernels()
    if kernels is None:
        return vax_to_ieee(src, out=out)[1]
    return kernels.vax_3d(src, out)


#: bytes of float32 analog output decoded per block (conversion, offset and factor in cache)
ANALOG_BLOCK_BYTES = 1 << 18


def decode_analogs(layout: FrameLayout, records: np.ndarray, cal: AnalogCalibration,
                   channel_sel=slice(None), sink: Diagnostics | None = None,
                   out: np.ndarray | None = None) -> np.ndarray:
    """Calibrated analogs ``(raw - OFFSET) * SCALE * GEN_SCALE`` as float32, (n*S, A').

    The subtraction and scaling run in float32 on values converted from int16 /
    uint16 (exact below 2**24), never in 16-bit arithmetic. Works in cache-sized
    blocks of whole frames, read straight from the frame records (the analog block of
    a frame is not contiguous with the next one's: a flattening copy would be a pass
    of its own): convert the selected channels into the output, subtract the offsets
    and multiply by the factors (both tiled once to a block's length, so each step is
    one contiguous pass). ``out``: a C-contiguous float32 array of the result's shape.
    """
    raw = records["analog"]                       # (n, S, A), strided by the frame
    n = raw.shape[0]
    S = layout.analog_samples_per_frame
    if isinstance(channel_sel, np.ndarray):
        channel_sel = channel_sel.reshape(-1)
    src = raw[:, :, channel_sel]
    if src.ndim == 2:
        src = src[:, :, None]
    cols = src.shape[2]
    res = _check_out(out, (n * S, cols), np.float32)
    if res is None:
        res = np.empty((n * S, cols), np.float32)
    if not res.size:
        return res
    off = np.atleast_1d(cal.offset[channel_sel]).astype(np.float32)
    fac = np.atleast_1d(cal.factor[channel_sel]).astype(np.float32)
    fix_cols = None
    if cal.unsigned is not None and layout.storage == "int" and layout.analog_signed:
        fix_cols = np.nonzero(np.atleast_1d(cal.unsigned[channel_sel]))[0]
        fix_cols = fix_cols if fix_cols.size else None
    step = max(1, ANALOG_BLOCK_BYTES // max(1, 4 * cols * S))      # frames per block
    reps = min(n, step) * S
    off_t = np.tile(off, reps) if np.any(off != 0) else None
    fac_t = np.tile(fac, reps) if np.any(fac != 1) else None
    vax = layout.processor == "dec" and layout.storage == "float"

    def work(f0: int, f1: int) -> int:
        """Frames [f0, f1) block by block (runs in a worker thread); reserved operands."""
        found = 0
        for lo in range(f0, f1, step):
            hi = min(f1, lo + step)
            blk = res[lo * S:hi * S]
            if vax:    # only the selected channels are converted, straight into the result
                found += _vax_into(src[lo:hi], blk)
            else:
                np.copyto(blk.reshape(hi - lo, S, cols), src[lo:hi], casting="unsafe")
            if fix_cols is not None:
                part = blk[:, fix_cols]
                part[part < 0] += np.float32(65536.0)
                blk[:, fix_cols] = part
            line = blk.reshape(-1)
            if off_t is not None:
                np.subtract(line, off_t[:line.size], out=line)
            if fac_t is not None:
                np.multiply(line, fac_t[:line.size], out=line)
        return found

    # split by the bytes the frames hold, not those returned: one channel of many still
    # reads every cache line of the analog block
    frame_bytes = max(4 * cols, raw.shape[2] * raw.itemsize) * S
    reserved = sum(parallel.run_parts(work, parallel.split(n, frame_bytes, align=step)))
    if reserved and sink is not None:
        sink.report("DEC_RESERVED_OPERAND", "analog data",
                    f"{reserved} VAX reserved operands in analog data read as NaN",
                    raw=reserved, chosen="nan")
    return res
