"""Analog calibration: per-channel OFFSET / SCALE / GEN_SCALE and their signedness.

``value = (raw - OFFSET[c]) * SCALE[c] * GEN_SCALE`` (C3D-FORMAT.md 5.5). The
lists may be short, long, scalar, integer or real; OFFSET entries are read
unsigned when ``ANALOG:FORMAT`` is UNSIGNED. Without FORMAT, lenient mode
applies the data heuristics of C3D-FORMAT.md 7.2 (a negative offset whose
channel's samples lie near ``offset + 65536``; integer samples that wrap);
strict mode only reports that evidence.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from .decode import AnalogCalibration, decode_raw_analogs
from .errors import Diagnostics, Severity
from .layout import FrameLayout
from .parameters import ParameterIndex
from .unsigned import UnsignedEngine

__all__ = ["SAMPLE_BYTES", "analog_calibration"]

#: bytes of frame data the heuristics may look at (the first frames only)
SAMPLE_BYTES = 4 * 1024 * 1024


def _per_channel(values: np.ndarray, n: int, default: float, key: str,
                 sink: Diagnostics) -> np.ndarray:
    if values.size >= n:
        return values[:n].astype(np.float64)
    if n:
        sink.report("ANALOG_ARRAY_SHORT", key,
                    f"{key} holds {values.size} entries for {n} channels; missing ones use "
                    f"{default:g}", raw=int(values.size), chosen=default)
    out = np.full(n, default, dtype=np.float64)
    out[:values.size] = values
    return out


def _median(a: np.ndarray) -> Any:
    """``np.median(a, axis=0)`` (NaN where a column holds NaN) without its lazy import of
    ``numpy.ma``, which costs tens of milliseconds on the first read of a process."""
    n = a.shape[0]
    s = np.sort(a, axis=0)
    mid = s[n // 2] if n % 2 else (s[n // 2 - 1] + s[n // 2]) / 2
    nan = np.isnan(a).any(axis=0)
    return np.where(nan, np.nan, mid) if np.any(nan) else mid


def analog_calibration(index: ParameterIndex, layout: FrameLayout, sink: Diagnostics,
                       engine: UnsignedEngine, sample: np.ndarray | None) -> AnalogCalibration:
    """Build the calibration of every channel; ``sample`` = first frame records (or None)."""
    A = layout.analog_channel_count
    scale = _per_channel(index.numbers("ANALOG:SCALE"), A, 1.0, "ANALOG:SCALE", sink)
    gen_p = index.find("ANALOG:GEN_SCALE")
    gen = 1.0
    if gen_p is not None and gen_p.type_code != -1 and gen_p.flat().size:
        g = float(gen_p.flat()[0])
        if np.isfinite(g):
            gen = g
        else:
            sink.report("PARAM_VALUE_INVALID", "ANALOG:GEN_SCALE", f"GEN_SCALE {g} ignored",
                        raw=g, chosen=1.0)
    bad = ~np.isfinite(scale)
    if bad.any():
        sink.report("PARAM_VALUE_INVALID", "ANALOG:SCALE",
                    f"{int(bad.sum())} non-finite SCALE entries; using 1.0", raw="nan", chosen=1.0)
        scale[bad] = 1.0

    # offsets: keep the stored 16-bit patterns to decide signedness per channel
    offs_signed: list[float] = []
    offs_unsigned: list[float] = []
    integer_offsets: list[bool] = []
    for p in index.continued("ANALOG:OFFSET"):
        if p.type_code == -1:
            continue
        flat = p.flat()
        if p.type_code in (1, 2):
            offs_signed.extend(flat.astype(np.int64).tolist())
            offs_unsigned.extend(p.unsigned.astype(np.int64).tolist())
            integer_offsets.extend([True] * flat.size)
        else:
            vals = np.where(np.isfinite(flat), flat, 0.0).astype(np.float64).tolist()
            offs_signed.extend(vals)
            offs_unsigned.extend(vals)
            integer_offsets.extend([False] * flat.size)
    signed = _per_channel(np.asarray(offs_signed, dtype=np.float64), A, 0.0, "ANALOG:OFFSET", sink)
    unsigned_vals = np.asarray(offs_unsigned, dtype=np.float64)
    unsigned_vals = np.concatenate([unsigned_vals[:A], signed[unsigned_vals[:A].size:]])
    is_int = np.zeros(A, dtype=bool)
    is_int[:min(A, len(integer_offsets))] = integer_offsets[:A]

    offset = signed.copy()
    format_unsigned = not layout.analog_signed
    channel_unsigned = np.zeros(A, dtype=bool)
    neg = is_int & (signed < 0)
    if format_unsigned:
        for c in np.nonzero(neg)[0].tolist():
            engine.record(f"ANALOG:OFFSET[{c}]", int(unsigned_vals[c]), int(signed[c]),
                          int(unsigned_vals[c]), "analog: ANALOG:FORMAT is UNSIGNED")
        offset[neg] = unsigned_vals[neg]
    elif A and sample is not None and sample.size and not _format_says_signed(index):
        raw = decode_raw_analogs(layout, sample).astype(np.float64)
        med = _median(raw) if raw.size else np.zeros(A)
        for c in np.nonzero(neg)[0].tolist():
            near_unsigned = abs(med[c] - unsigned_vals[c]) < abs(med[c] - signed[c])
            if near_unsigned:
                rule = "analog: negative offset, channel data near offset + 65536, FORMAT absent"
                if sink.strict:
                    sink.report("UNSIGNED_ANALOG_HEURISTIC", f"ANALOG:OFFSET[{c}]",
                                f"offset {int(signed[c])} looks unsigned ({int(unsigned_vals[c])}; "
                                f"channel median {med[c]:g}); strict mode keeps ANALOG:FORMAT "
                                "(signed)", raw=int(signed[c]), chosen=int(signed[c]),
                                severity=Severity.WARN)
                    engine.evidence.append(_ev(f"ANALOG:OFFSET[{c}]", unsigned_vals[c],
                                               signed[c], signed[c],
                                               rule + " (strict: not applied)"))
                else:
                    engine.record(f"ANALOG:OFFSET[{c}]", int(unsigned_vals[c]), int(signed[c]),
                                  int(unsigned_vals[c]), rule)
                    sink.report("UNSIGNED_ANALOG_HEURISTIC", f"ANALOG:OFFSET[{c}]",
                                f"offset {int(signed[c])} read unsigned as {int(unsigned_vals[c])} "
                                f"(channel median {med[c]:g})", raw=int(signed[c]),
                                chosen=int(unsigned_vals[c]))
                    offset[c] = unsigned_vals[c]
        if layout.storage == "int":
            for c in range(A):
                col = raw[:, c]
                # 7.2 wrap-around: the signed samples jump between near +32767 and near
                # -32768 *and* the channel lives near that wrap point (|signed| mostly above
                # 16384, i.e. uint16 codes around 32768). A signed channel whose values merely
                # overflow int16 now and then (sample_25/analogfpscale04i.c3d channel 3,
                # values to -48401 in its float twin) also jumps, but sits near 0 and must
                # stay signed.
                wraps = col.size > 1 and (col.max() > 16384) and (col.min() < -16384) and \
                    np.any(np.abs(np.diff(col)) > 32768) and _median(np.abs(col)) > 16384
                low_vs_offset = col.size and col.min() <= -16384 and unsigned_vals[c] > 16384 \
                    and _median(col) <= -16384
                if wraps or low_vs_offset:
                    rule = ("analog: integer samples wrap between +32767 and -32768"
                            if wraps else "analog: samples <= -16384 with offset > 16384")
                    if sink.strict:
                        engine.evidence.append(_ev(f"ANALOG samples[{c}]", -1, -1, -1,
                                                   rule + " (strict: not applied)"))
                        sink.report("UNSIGNED_ANALOG_HEURISTIC", f"analog channel {c}",
                                    f"channel {c} looks unsigned ({rule}); strict mode keeps it "
                                    "signed", raw="int16", chosen="int16")
                    else:
                        channel_unsigned[c] = True
                        offset[c] = unsigned_vals[c]
                        engine.evidence.append(_ev(f"ANALOG samples[{c}]", -1, -1, 65535, rule))
                        sink.report("UNSIGNED_ANALOG_HEURISTIC", f"analog channel {c}",
                                    f"channel {c} read as uint16 ({rule})", raw="int16",
                                    chosen="uint16")
    elif engine.override is True:
        offset[neg] = unsigned_vals[neg]
    return AnalogCalibration(offset=offset, factor=scale * gen,
                             unsigned=channel_unsigned if channel_unsigned.any() else None)


def _format_says_signed(index: ParameterIndex) -> bool:
    """ANALOG:FORMAT present and SIGNED: the data heuristics of 7.2 (which are for files
    *without* FORMAT) must not override what the file states."""
    p = index.find("ANALOG:FORMAT")
    if p is None or p.type_code != -1:
        return False
    return "".join(p.strings).strip().upper() == "SIGNED"


def _ev(field: str, raw, signed, chosen, rule: str):
    from .unsigned import Evidence
    return Evidence(field, int(raw), int(signed), int(chosen), rule)
