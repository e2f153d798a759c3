"""Physical analog values -> stored samples, and the calibration that undoes it (writer side).

The reader returns ``value = (raw - OFFSET[c]) * SCALE[c] * GEN_SCALE``
(C3D-FORMAT.md 5.5). The writer inverts it: ``raw = value / (SCALE[c] *
GEN_SCALE) + OFFSET[c]``, rounded to a 16-bit code for integer storage.

Choosing the calibration for integer storage (:func:`choose_calibration`)
-------------------------------------------------------------------------
``OFFSET`` is a 16-bit *integer* parameter (a real-typed OFFSET is legal but
ezc3d refuses it and py-c3d reinterprets its bytes as int16), and ezc3d
applies ``abs(OFFSET)``, so with signed samples the writer keeps
``0 <= OFFSET <= 32767``: the code of the value zero is ``OFFSET``, so the
codes below it (32768..65535 of them) hold the channel's larger side. When
the positive side is the larger one, the channel is mirrored with a
**negative** ``SCALE`` (ezc3d, py-c3d and c3dlazy all apply the sign). With
``lo0 = min(lo, 0)``, ``hi0 = max(hi, 0)`` (the range extended to include zero):

* ``|SCALE[c] * GEN_SCALE| = (hi0 - lo0) / 65534`` (one spare step absorbs
  the rounding of the integer offset and of SCALE to float32);
* ``OFFSET[c]`` = the integer that maps the larger side's end to code -32768
  (0 with ``ANALOG:FORMAT = UNSIGNED``, where OFFSET may be 0..65535 and no
  mirroring is needed).

Every channel thus uses the whole 16-bit range of its range extended to zero:
round-trip error <= half a step ``= (hi0 - lo0) / 131068``. For a channel
centred on zero (EMG, forces) that is its range / 131068; a one-sided channel
(0..5 V) gets ``max|v| / 131068``; a DC level far larger than its spread is
limited by the level the same way (subtract it before writing, or store
floats, for finer steps). A constant channel is exact to float32 rounding; an
all-zero channel gets SCALE 1, OFFSET 0.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

__all__ = ["AnalogCalibrationSpec", "check_finite", "choose_calibration", "encode_physical",
           "resolve"]

STEPS = 65534


class AnalogCalibrationSpec:
    """Per-channel ``scale`` (float32), ``offset`` (integers) and the common ``gen_scale``."""

    def __init__(self, scale: np.ndarray, offset: np.ndarray, gen_scale: float) -> None:
        self.scale = scale
        self.offset = offset
        self.gen_scale = gen_scale

    @property
    def factor(self) -> np.ndarray:
        """``SCALE * GEN_SCALE`` as the reader computes it (float64 of the float32 values)."""
        return self.scale.astype(np.float64) * float(np.float32(self.gen_scale))

    def __repr__(self) -> str:
        return (f"AnalogCalibrationSpec(scale={self.scale.tolist()}, "
                f"offset={self.offset.tolist()}, gen_scale={self.gen_scale:g})")


def _per_channel(name: str, value: Any, n: int) -> np.ndarray:
    a = np.asarray(value, dtype=np.float64)
    if a.ndim == 0:
        a = np.full(n, float(a))
    if a.shape != (n,):
        raise ValueError(f"{name} must be a scalar or have {n} entries, not shape {a.shape}")
    return a


def _offsets(value: Any, n: int, unsigned: bool) -> np.ndarray:
    o = _per_channel("analog_offset", value, n)
    if not np.all(np.isfinite(o)) or not np.all(o == np.round(o)):
        raise ValueError("analog_offset must be integers (ANALOG:OFFSET is a 16-bit integer)")
    lo, hi = (0, 65535) if unsigned else (-32768, 32767)
    if o.size and (o.min() < lo or o.max() > hi):
        raise ValueError(f"analog_offset must lie in {lo}..{hi}")
    return o.astype(np.int64)


def _scales(value: Any, n: int) -> np.ndarray:
    s = _per_channel("analog_scale", value, n).astype(np.float32)
    if not np.all(np.isfinite(s)) or np.any(s == 0):
        raise ValueError("analog_scale must be finite and non-zero (after rounding to float32)")
    return s


def _gen(gen_scale: Any) -> float:
    g = float(np.float32(1.0 if gen_scale is None else gen_scale))
    if not math.isfinite(g) or g == 0:
        raise ValueError(f"gen_scale must be finite and non-zero, not {gen_scale!r}")
    return g


def check_finite(values: np.ndarray, first_sample: int = 0) -> None:
    """``ValueError`` naming the channel and sample of the first non-finite value."""
    bad = ~np.isfinite(values)
    if bad.any():
        row, col = np.argwhere(bad)[0]
        raise ValueError(f"analog channel {int(col)} sample {first_sample + int(row)} is "
                         f"{values[row, col]}; integer storage cannot hold it")


def choose_calibration(lo: np.ndarray, hi: np.ndarray, *, gen_scale: float = 1.0,
                       unsigned: bool = False, offset: np.ndarray | None = None) -> np.ndarray:
    """Per-channel SCALE (float32) so ``[lo, hi]`` fits the 16-bit codes (module doc).

    Returns ``(scale, offset)`` stacked as a (2, A) float64 array. With a given
    integer ``offset`` the scale is the smallest that fits the codes that offset leaves.
    """
    lo0, hi0 = np.minimum(lo, 0.0), np.maximum(hi, 0.0)
    g = float(np.float32(gen_scale))
    low_code = 0 if unsigned else -32768
    a_max = 0 if unsigned else -32768              # OFFSET >= 0 (ezc3d applies abs(OFFSET))
    A = lo.shape[0]
    scale = np.ones(A, np.float32)
    off = np.zeros(A, np.int64) if offset is None else offset.astype(np.int64)
    for c in range(A):
        if offset is None:
            width = hi0[c] - lo0[c]
            if width == 0:
                continue
            # mirror (negative SCALE) so the larger side gets the codes below OFFSET
            sign = -1.0 if not unsigned and hi0[c] > -lo0[c] else 1.0
            low = lo0[c] if sign > 0 else -hi0[c]          # the larger side, mirrored
            step = max(width / STEPS, (width + low) / (a_max + 65535))
            scale[c] = _float32_scale(sign * step / g, c)
            f = float(scale[c]) * g
            a = min(a_max, max(-65535, math.floor(low / abs(f))))
            off[c] = low_code - a
        else:
            a = low_code - int(off[c])            # q = round(v / f) must lie in a..a+65535
            need = [0.0]
            if lo0[c] < 0:
                if a >= 0:
                    raise ValueError(f"analog channel {c}: offset {off[c]} leaves no codes "
                                     f"below zero for {lo[c]}")
                need.append(lo0[c] / a)
            if hi0[c] > 0:
                top = a + 65535
                if top <= 0:
                    raise ValueError(f"analog channel {c}: offset {off[c]} leaves no codes "
                                     f"above zero for {hi[c]}")
                need.append(hi0[c] / top)
            s = max(need)
            if s > 0:
                scale[c] = _float32_scale(s / g * (1 + 1e-6), c)
    return np.stack([scale.astype(np.float64), off.astype(np.float64)])


def _float32_scale(s: float, channel: int) -> np.float32:
    """``s`` as a float32 SCALE: at least the smallest normal float32 (values below it
    are zero to float32 precision anyway), ``ValueError`` when it overflows float32."""
    tiny = float(np.finfo(np.float32).tiny)
    if abs(s) < tiny:
        s = math.copysign(tiny, s)
    with np.errstate(over="ignore"):
        out = np.float32(s)
    if not np.isfinite(out):
        raise ValueError(f"analog channel {channel}: values too large for a float32 "
                         f"ANALOG:SCALE ({s:g} per code)")
    return out


def resolve(analogs: np.ndarray | None, n_channels: int, *, storage: str, raw: bool,
            scale: Any, offset: Any, gen_scale: Any, unsigned: bool) -> AnalogCalibrationSpec:
    """The calibration to write: the caller's overrides, else chosen from ``analogs``.

    ``analogs`` (physical, (n, A)) is needed only to choose integer-storage
    scales; ``None`` with integer storage and no ``scale`` raises ``ValueError``.
    """
    A = n_channels
    g = _gen(gen_scale)
    off = None if offset is None else _offsets(offset, A, unsigned)
    if scale is not None:
        return AnalogCalibrationSpec(_scales(scale, A),
                                     np.zeros(A, np.int64) if off is None else off, g)
    if raw or storage == "float" or A == 0:
        return AnalogCalibrationSpec(np.ones(A, np.float32),
                                     np.zeros(A, np.int64) if off is None else off, g)
    if analogs is None:
        raise ValueError("integer storage of physical analog values needs analog_scale= (and "
                         "analog_offset=) up front when streaming; write() picks them from the "
                         "data, raw_analogs=True writes stored codes as they are")
    check_finite(analogs)
    if analogs.shape[0]:
        lo, hi = analogs.min(axis=0).astype(np.float64), analogs.max(axis=0).astype(np.float64)
    else:
        lo = hi = np.zeros(A)
    chosen = choose_calibration(lo, hi, gen_scale=g, unsigned=unsigned, offset=off)
    return AnalogCalibrationSpec(chosen[0].astype(np.float32), chosen[1].astype(np.int64), g)


def encode_physical(values: np.ndarray, cal: AnalogCalibrationSpec, *, storage: str,
                    unsigned: bool, first_sample: int) -> np.ndarray:
    """Stored values of physical ``values`` (n, A): float64 codes (int) or reals (float)."""
    stored = values / cal.factor + cal.offset
    if storage == "float":
        return stored
    q = np.round(stored)                           # values are finite (checked by the caller)
    lo, hi = (0, 65535) if unsigned else (-32768, 32767)
    bad = (q < lo) | (q > hi)
    if bad.any():
        row, col = np.argwhere(bad)[0]
        raise ValueError(f"analog channel {int(col)} sample {first_sample + int(row)}: value "
                         f"{values[row, col]:g} needs code {q[row, col]:g}, outside {lo}..{hi} "
                         f"with SCALE {cal.scale[col]:g}, OFFSET {cal.offset[col]}, GEN_SCALE "
                         f"{cal.gen_scale:g}")
    return q
