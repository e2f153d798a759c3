"""C3D-FORMAT.md 9.2 (rows 1-38) and 9.3, both modes: one input per row, built with the
independent byte builder (fuzz/rawc3d.py), and the expected outcome per mode (an error code,
or a value plus a diagnostic code). Test ids carry the row number: ``row21-strict``.

Rows read differently from C3D-FORMAT.md 9.2 (and why):

* rows 6, 13, 25 -- 9.2 has no failure column: the test shows the check holds (the walk
  stops at ``hard``; dimensions 128..255 are element counts; FB in Python ints refuses
  frames the bytes cannot hold). Nothing to raise or recover.
* rows 18/22 -- a rate parameter that holds no number (char-typed, empty) is row 18 (strict
  raises ``PARAM_TYPE_UNEXPECTED`` / ``PARAM_VALUE_INVALID``); a number that is not a rate
  (non-finite, <= 0, >= 1e7) is row 22 (warn in both modes). Why: the rows' own checks.
* row 21 -- a non-finite ``POINT:SCALE`` is ``SCALE_INVALID`` (strict raises); lenient falls
  back to the header scale when that is finite, else to the storage the file size gives
  with magnitude 1.0. Why: the header copy states the same value again; using it is a
  recovery, 1.0 would be invented.
* row 21 -- a zero scale with points is ``SCALE_INVALID`` in strict mode unless the file
  size decisively selects float storage. Why: the row's "for integer data".
* row 22 -- both modes fall back and report (``RATE_INVALID`` + ``RATE_FALLBACK``):
  POINT:RATE -> header rate, ANALOG:RATE -> point rate x S. Why: "warn" in both columns.
* row 29 -- the 1e9 sentinel applies with ``invalid_points="keep"`` (lenient only); by
  default a coordinate >= 1e9 of a point flagged valid is returned as stored. Why: 9.3
  lists the sentinel among the lenient opt-ins.
* row 30 -- reserved operands are tested in the frame data (NaN + report, both modes); a
  parameter value decodes to NaN and its consumer judges it (e.g. ``SCALE_INVALID``).
  Why: parameter values are decoded lazily, not by the walk.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import pytest

import c3dlazy
from tests.conftest import (
    BLOCK,
    build_c3d,
    char_data,
    enc_i16,
    enc_real,
    enc_u16,
    group_record,
    header_block,
    int_param,
    param_record,
    real_param,
)

N = 4          # frames of the small base file


def _frames(n: int = N, p: int = 1, a: int = 0, w4: float = 0.0) -> bytes:
    """Float frames: point k of frame i at (i+1, k+1, 10*(i+1)), W4 ``w4``; analog = i."""
    out = np.zeros((n, 4 * p + a), "<f4")
    for k in range(p):
        out[:, 4 * k] = np.arange(1, n + 1)
        out[:, 4 * k + 1] = k + 1
        out[:, 4 * k + 2] = 10 * np.arange(1, n + 1)
        out[:, 4 * k + 3] = w4
    out[:, 4 * p:] = np.arange(n)[:, None]
    return out.tobytes()


def _point_group(p: int = 1, *, scale: float | None = -1.0, rate: float | None = 100.0,
                 frames: int | None = N, labels: bool = True) -> list[bytes]:
    recs = [group_record("POINT", 1, "3-D point parameters"), int_param("USED", 1, p)]
    if scale is not None:
        recs.append(real_param("SCALE", 1, scale))
    if rate is not None:
        recs.append(real_param("RATE", 1, rate))
    if frames is not None:
        recs.append(int_param("FRAMES", 1, frames))
    if labels and p:
        recs.append(param_record("LABELS", 1, -1, (4, p),
                                 char_data([f"M{k}" for k in range(p)], 4)))
    return recs


def _base(extra: list[bytes] = (), *, p: int = 1, n: int = N, data: bytes | None = None,
          recs: list[bytes] | None = None, **hdr) -> bytes:
    records = [*(_point_group(p) if recs is None else recs), *extra]
    hdr.setdefault("points", p)
    hdr.setdefault("last", n)
    hdr.setdefault("scale", -1.0)
    hdr.setdefault("rate", 100.0)
    return build_c3d(records, data=_frames(n, p) if data is None else data, **hdr)


def _codes(f) -> list[str]:
    return [d.code for d in f.diagnostics]


def _raises(raw: bytes, code: str, mode: str = "strict", **kw) -> None:
    with pytest.raises(c3dlazy.C3DError) as e:
        c3dlazy.open(raw, mode=mode, **kw)
    assert e.value.code == code, str(e.value)


def _opens(raw: bytes, mode: str, **kw) -> c3dlazy.C3DFile:
    return c3dlazy.open(raw, mode=mode, **kw)


def _points_ok(f, n: int = N) -> None:
    """The base file's frames decode as built."""
    assert f.frame_count == n
    assert f.points[:, 0, 0].tolist() == [float(i + 1) for i in range(n)]
    assert f.points[:, 0, 2].tolist() == [10.0 * (i + 1) for i in range(n)]


# -- the rows ---------------------------------------------------------------------------

def row01(mode: str) -> None:
    _raises(b"\x02\x50" + bytes(300), "FILE_TOO_SMALL", mode)


def row02(mode: str) -> None:
    raw = bytearray(_base())
    raw[1] = 0x51
    _raises(bytes(raw), "NOT_C3D", mode)


def row03(mode: str) -> None:
    # parameter pointer beyond the file; the header alone describes 4 frames at block 2
    raw = bytes(header_block(pb=200, points=1, last=N, data_start=2, scale=-1.0)) + _frames()
    if mode == "strict":
        _raises(raw, "PARAM_POINTER_INVALID")
    else:
        with _opens(raw, mode) as f:
            assert "PARAM_POINTER_INVALID" in _codes(f)
            assert len(f.parameters) == 0
            _points_ok(f)


def row04(mode: str) -> None:
    raw = _base(proc=0)
    if mode == "strict":
        _raises(raw, "PROC_UNKNOWN")
    else:
        with _opens(raw, mode) as f:
            assert f.processor == "intel"
            assert {"PROC_UNKNOWN", "PROC_GUESSED"} <= set(_codes(f))
            _points_ok(f)


def row05(mode: str) -> None:
    # records use 2 blocks, the section declares 1: informational, warned in both modes
    big = param_record("NOTE", 1, -1, (200, 3), b"x" * 600)
    with _opens(_base([big], block_count=1), mode) as f:
        assert "PARAM_BLOCK_COUNT_SHORT" in _codes(f)
        assert f["POINT:NOTE"] == ["x" * 200] * 3
        _points_ok(f)


def row06(mode: str) -> None:
    # no terminator: the last record ends 1 byte before the data start; the walk stops at
    # pos + 2 > hard without reading past it (3.12)
    recs = _point_group()
    used = 4 + sum(len(r) for r in recs)
    filler_len = BLOCK - 1 - used - len(param_record("FILL", 1, 1, (0,), b""))
    assert filler_len > 255
    recs.append(param_record("FILL", 1, 1, (filler_len - 255, 1), b"a" * (filler_len - 255),
                             desc=b"d" * 254))
    filler_len -= 255
    assert 4 + sum(len(r) for r in recs) == BLOCK - 1
    raw = build_c3d(recs, terminate=False, pad=b"\x05", data=_frames(), points=1, last=N,
                    scale=-1.0)
    with _opens(raw, mode) as f:
        assert f.parameters["POINT:FILL"].flat().size == filler_len
        _points_ok(f)


def _bad_after_point(record: bytes) -> bytes:
    return _base([record, real_param("LATE", 1, 5.0)])


def row07(mode: str) -> None:
    raw = _bad_after_point(bytes([0x80, 1]) + b"NAME" + enc_i16(10))
    if mode == "strict":
        _raises(raw, "RECORD_INVALID")
    else:
        with _opens(raw, mode) as f:
            assert "RECORD_INVALID" in _codes(f)
            assert "POINT:LATE" not in f              # the walk stopped
            _points_ok(f)


def row08(mode: str) -> None:
    # control bytes in a name: not a record
    raw = _bad_after_point(bytes([4, 1]) + b"A\x01BC" + enc_i16(8) + bytes([2, 0]) + b"\0\0\0")
    if mode == "strict":
        _raises(raw, "RECORD_INVALID")
    else:
        with _opens(raw, mode) as f:
            assert "RECORD_INVALID" in _codes(f) and "POINT:LATE" not in f
            _points_ok(f)
    # other characters (lower case, space): accepted in both modes, reported
    with _opens(_base([real_param("my value", 1, 2.0)]), mode) as f:
        assert "NAME_CHARSET" in _codes(f)
        assert f["POINT:MY VALUE"] == 2.0


def row09(mode: str) -> None:
    raw = _bad_after_point(bytes([4, 0x80]) + b"NAME" + enc_i16(10))
    if mode == "strict":
        _raises(raw, "RECORD_INVALID")
    else:
        with _opens(raw, mode) as f:
            assert "RECORD_INVALID" in _codes(f) and "POINT:LATE" not in f
            _points_ok(f)


def row10(mode: str) -> None:
    # (a) offset backwards, computed end is a record: follow it, reported, both modes
    bad_off = real_param("ODD", 1, 3.0, offset=-20)
    with _opens(_base([bad_off, real_param("NEXT", 1, 4.0)]), mode) as f:
        assert "OFFSET_FALLBACK" in _codes(f)
        assert f["POINT:ODD"] == 3.0 and f["POINT:NEXT"] == 4.0
    # (b) neither the offset nor the computed end is a plausible record
    junk = real_param("ODD", 1, 3.0, offset=-20) + bytes([0x80, 0x80])
    raw = _base([junk])
    if mode == "strict":
        _raises(raw, "RECORD_INVALID")
    else:
        with _opens(raw, mode) as f:
            assert "RECORD_INVALID" in _codes(f)
            _points_ok(f)


def row11(mode: str) -> None:
    raw = _bad_after_point(param_record("BAD", 1, 3, (), b"\0\0\0"))
    if mode == "strict":
        _raises(raw, "RECORD_INVALID")
    else:
        with _opens(raw, mode) as f:
            assert "RECORD_INVALID" in _codes(f) and "POINT:LATE" not in f
            _points_ok(f)


def row12(mode: str) -> None:
    eight = param_record("D8", 1, 1, (1,) * 8, b"\x07")
    with _opens(_base([eight]), mode) as f:
        assert "PARAM_DIMS_OVER_7" in _codes(f)
        assert f.parameters["POINT:D8"].flat().tolist() == [7]
    seventeen = param_record("D17", 1, 1, (1,) * 17, b"\x07")
    raw = _bad_after_point(seventeen)
    if mode == "strict":
        _raises(raw, "RECORD_INVALID")
    else:
        with _opens(raw, mode) as f:
            assert "RECORD_INVALID" in _codes(f) and "POINT:LATE" not in f


def row13(mode: str) -> None:
    # a dimension byte of 200 is 200 elements (unsigned), not -56
    with _opens(_base([param_record("WIDE", 1, 1, (200,), bytes(range(200)))]), mode) as f:
        p = f.parameters["POINT:WIDE"]
        assert p.dims == (200,) and p.flat().size == 200


def row14(mode: str) -> None:
    # the last record's data run past the end of the file (no data section)
    recs = [*_point_group(frames=0), param_record("BIG", 1, 4, (255, 255), b"")]
    raw = build_c3d(recs, terminate=False, points=1, last=0, scale=-1.0)
    if mode == "strict":
        _raises(raw, "PARAM_DATA_TRUNCATED")
    else:
        with _opens(raw, mode) as f:
            assert "PARAM_DATA_TRUNCATED" in _codes(f)
            assert "POINT:BIG" not in f and f["POINT:USED"] == 1


def row15(mode: str) -> None:
    # group records without the description-length byte (misc/short-copy.c3d)
    recs = [group_record("POINT", 1, "3-D", omit_desc_len=True), *_point_group()[1:]]
    with _opens(_base(recs=recs), mode) as f:
        assert "DESC_LENGTH_MISSING" in _codes(f)
        assert f.groups["POINT"].description in ("", "3-D")
        _points_ok(f)


def row16(mode: str) -> None:
    limits = c3dlazy.Limits(max_parameter_records=3)
    raw = _base()
    if mode == "strict":
        _raises(raw, "LIMIT_PARAMETER_RECORDS", limits=limits)
    else:
        with _opens(raw, mode, limits=limits) as f:
            assert "LIMIT_PARAMETER_RECORDS" in _codes(f)
            assert len(f.parameters) == 2          # group + 2 parameters = 3 records


def row17(mode: str) -> None:
    extra = [real_param("ORPH", 9, 1.5), real_param("DUP", 1, 1.0), real_param("DUP", 1, 2.0)]
    with _opens(_base(extra), mode) as f:
        codes = _codes(f)
        assert "ORPHAN_PARAM" in codes and "DUPLICATE_PARAM" in codes
        assert f["POINT:DUP"] == 2.0                             # last one wins
        orphan = [k for k in f.parameters if k.endswith(":ORPH")]
        assert orphan and f[orphan[0]] == 1.5
        _points_ok(f)


def row18(mode: str) -> None:
    # POINT:USED stored as the real 1.5: not a count
    recs = _point_group()
    recs[1] = real_param("USED", 1, 1.5)
    raw = _base(recs=recs)
    if mode == "strict":
        _raises(raw, "PARAM_VALUE_INVALID")
    else:
        with _opens(raw, mode) as f:
            assert "PARAM_VALUE_INVALID" in _codes(f)
            assert f.point_count == 1                            # header word 2
            _points_ok(f)


def row19(mode: str) -> None:
    # (a) POINT:USED 2, header word 2 says 1: the size (4 one-point frames) decides
    recs = _point_group()
    recs[1] = int_param("USED", 1, 2)
    with _opens(_base(recs=recs), mode) as f:
        assert "POINTS_CONFLICT" in _codes(f)
        assert f.point_count == 1
        _points_ok(f)
    # (b) no frame count anywhere: the size cannot decide
    recs = _point_group(frames=None)
    recs[1] = int_param("USED", 1, 2)
    raw = _base(recs=recs, data=_frames(8), last=0)
    if mode == "strict":
        _raises(raw, "POINTS_CONFLICT")
    else:
        with _opens(raw, mode) as f:
            assert "POINTS_CONFLICT" in _codes(f) and f.point_count in (1, 2)


def row20(mode: str) -> None:
    # ANALOG:USED 2 x S 1 but header word 3 = 4 (and word 10 = 1): the size decides
    analog = [group_record("ANALOG", 2), int_param("USED", 2, 2), real_param("RATE", 2, 100.0)]
    data = _frames(N, 1, a=2)
    with _opens(_base(analog, data=data, analog=4, samples=1), mode) as f:
        assert "ANALOG_CONFLICT" in _codes(f)
        assert (f.analog_channel_count, f.analog_samples_per_frame) == (2, 1)
        _points_ok(f)


def _int_file(scale_param: float | None, header_scale: float) -> bytes:
    n = N
    rec = np.zeros((n, 4), "<i2")
    rec[:, 0] = np.arange(1, n + 1)
    rec[:, 2] = 10 * np.arange(1, n + 1)
    recs = _point_group(scale=scale_param)
    return build_c3d(recs, data=rec.tobytes(), points=1, last=n, scale=header_scale)


def row21(mode: str) -> None:
    # integer storage (the size says so: 4 frames of 8 bytes), POINT:SCALE = 0
    raw = _int_file(0.0, 0.0)
    if mode == "strict":
        _raises(raw, "SCALE_INVALID")
    else:
        with _opens(raw, mode) as f:
            codes = _codes(f)
            assert "SCALE_INVALID" in codes and "FORMAT_AMBIGUOUS" in codes
            assert f.storage == "int" and f.layout.scale == 1.0
            _points_ok(f)
    # a non-finite POINT:SCALE: strict raises; lenient uses the finite header scale
    raw = _int_file(math.nan, 1.0)
    if mode == "strict":
        _raises(raw, "SCALE_INVALID")
    else:
        with _opens(raw, mode) as f:
            assert "SCALE_INVALID" in _codes(f)
            assert f.storage == "int" and f.layout.scale == 1.0
            _points_ok(f)


@pytest.mark.parametrize("bad", [math.nan, math.inf, 0.0, -5.0, 1e7, 1e9])
def test_row22_bad_point_rate_warns_and_falls_back(bad: float) -> None:
    for mode in ("strict", "lenient"):
        with _opens(_base(recs=_point_group(rate=bad), rate=50.0), mode) as f:
            assert f.point_rate == 50.0
            codes = _codes(f)
            assert "RATE_INVALID" in codes and "RATE_FALLBACK" in codes
            assert all(d.severity is not c3dlazy.Severity.ERROR for d in f.diagnostics)


def row22(mode: str) -> None:
    # POINT:RATE NaN: the header rate (50); ANALOG:RATE inf: POINT rate x S
    analog = [group_record("ANALOG", 2), int_param("USED", 2, 1),
              real_param("RATE", 2, math.inf)]
    raw = _base(analog, recs=_point_group(rate=math.nan), data=_frames(N, 1, a=2),
                analog=2, samples=2, rate=50.0)
    with _opens(raw, mode) as f:
        assert f.point_rate == 50.0 and f.analog_rate == 100.0
        invalid = [d.where for d in f.diagnostics if d.code == "RATE_INVALID"]
        assert "POINT:RATE" in invalid and "ANALOG:RATE" in invalid
        assert _codes(f).count("RATE_FALLBACK") == 2
        _points_ok(f)
    # a char-typed POINT:RATE is not a bad rate but no number: row 18
    recs = [*_point_group(rate=None), param_record("RATE", 1, -1, (3,), b"100")]
    if mode == "strict":
        _raises(_base(recs=recs, rate=50.0), "PARAM_TYPE_UNEXPECTED")
    else:
        with _opens(_base(recs=recs, rate=50.0), mode) as f:
            assert f.point_rate == 50.0 and "PARAM_TYPE_UNEXPECTED" in _codes(f)
    # no usable rate at all: times are unavailable, data still read
    with _opens(_base(recs=_point_group(rate=math.nan), rate=math.nan), mode) as f:
        assert f.point_rate == 0.0 and "RATE_INVALID" in _codes(f)
        _points_ok(f)


def row23(mode: str) -> None:
    # (a) POINT:DATA_START 1 (points at the header block): header word 9 used, reported
    with _opens(_base([int_param("DATA_START", 1, 1)]), mode) as f:
        assert "DATA_START_CONFLICT" in _codes(f)
        _points_ok(f)
    # (b) neither copy plausible (header 0, parameter 1)
    raw = _base([int_param("DATA_START", 1, 1)], data_start=0)
    raw = raw[:16] + enc_u16(0) + raw[18:]
    if mode == "strict":
        _raises(raw, "DATA_START_INVALID")
    else:
        with _opens(raw, mode) as f:
            assert "DATA_START_INVALID" in _codes(f)
            _points_ok(f)                         # first block after the parameters


def row24(mode: str) -> None:
    raw = _base(recs=_point_group(frames=10), last=10)           # 4 frames present
    if mode == "strict":
        _raises(raw, "TRUNCATED")
    else:
        with _opens(raw, mode) as f:
            assert "TRUNCATED" in _codes(f)
            _points_ok(f)


def row25(mode: str) -> None:
    # 30000 points: FB = 480000 bytes, computed in Python ints; no frame fits the 64 bytes
    recs = _point_group(p=30000, labels=False)
    raw = build_c3d(recs, data=_frames(), points=30000, last=N, scale=-1.0)
    if mode == "strict":
        _raises(raw, "TRUNCATED")
    else:
        with _opens(raw, mode) as f:
            assert f.frame_count == 0 and f.layout.frame_bytes == 480000


def row26(mode: str) -> None:
    analog = [group_record("ANALOG", 2), int_param("USED", 2, 2), real_param("RATE", 2, 100.0),
              param_record("SCALE", 2, 4, (1,), enc_real(2.0)),
              param_record("OFFSET", 2, 2, (1,), enc_i16(1))]
    raw = _base(analog, data=_frames(N, 1, a=2), analog=2, samples=1)
    with _opens(raw, mode) as f:
        a = np.asarray(f.analogs)
        assert "ANALOG_ARRAY_SHORT" in _codes(f)
        assert a[:, 0].tolist() == [(i - 1) * 2.0 for i in range(N)]    # (raw - 1) * 2
        assert a[:, 1].tolist() == [float(i) for i in range(N)]         # padded: 0, 1.0


def row27(mode: str) -> None:
    analog = [group_record("ANALOG", 2), int_param("USED", 2, 1), real_param("RATE", 2, 100.0),
              param_record("FORMAT", 2, -1, (6,), b"BINARY")]
    with _opens(_base(analog, data=_frames(N, 1, a=1), analog=1, samples=1), mode) as f:
        assert "PARAM_VALUE_INVALID" in _codes(f)
        assert f.layout.analog_signed is True


def row28(mode: str) -> None:
    data = bytearray(_frames())
    data[12:16] = enc_real(1.5e38)                   # frame 0: a non-standard fourth word
    with _opens(_base(data=bytes(data)), mode) as f:
        res = np.asarray(f.residuals)
        assert "W4_NONSTANDARD" in _codes(f)
        assert math.isnan(res[0, 0]) and f.points[0, 0, 0] == 1.0     # valid by coordinates
        _points_ok(f)


def row29(mode: str) -> None:
    data = bytearray(_frames())
    data[16:20] = enc_real(math.nan)                 # frame 1 X = NaN, flagged valid
    data[32:36] = enc_real(2e9)                      # frame 2 X = 2e9 (sentinel)
    with _opens(_base(data=bytes(data)), mode) as f:
        pts = np.asarray(f.points)
        assert np.isnan(pts[1, 0]).all() and "NAN_COORDINATES" in _codes(f)
        assert pts[2, 0, 0] == np.float32(2e9)      # default: as stored
    if mode == "lenient":
        with _opens(_base(data=bytes(data)), mode, invalid_points="keep") as f:
            pts = np.asarray(f.points)
            assert np.isnan(pts[2, 0]).all()        # the sentinel option
    else:
        with pytest.raises(ValueError):
            _opens(_base(data=bytes(data)), mode, invalid_points="keep")


def _dec(value_bytes: bytes) -> bytes:
    recs = [group_record("POINT", 1), int_param("USED", 1, 1, fmt="dec"),
            real_param("SCALE", 1, -1.0, fmt="dec"), real_param("RATE", 1, 100.0, fmt="dec"),
            int_param("FRAMES", 1, N, fmt="dec")]
    data = b"".join(enc_real(v, "dec") for i in range(N)
                    for v in (i + 1.0, 1.0, 10.0 * (i + 1), 0.0))
    data = value_bytes + data[4:]                    # frame 0's X
    return build_c3d(recs, fmt="dec", data=data, points=1, last=N, scale=-1.0)


def row30(mode: str) -> None:
    reserved = bytes([0x00, 0x80, 0x00, 0x00])       # e = 0, s = 1
    with _opens(_dec(reserved), mode) as f:
        pts = np.asarray(f.points)
        assert np.isnan(pts[0, 0]).all() and pts[1, 0, 0] == 2.0
        assert "DEC_RESERVED_OPERAND" in _codes(f)


def row31(mode: str) -> None:
    raw = bytearray(_base())
    raw[300:302] = enc_u16(25)
    with _opens(bytes(raw), mode) as f:
        assert "HEADER_EVENTS_CLAMPED" in _codes(f)
        assert len(f.header.events) == 18


def _warned(f, *codes: str) -> None:
    """Each of ``codes`` is reported, and only as WARN (rows 32, 33: "warn" when strict)."""
    for code in codes:
        sev = {d.severity for d in f.diagnostics if d.code == code}
        assert sev == {c3dlazy.Severity.WARN}, (code, _codes(f))


def row32(mode: str) -> None:
    # EVENT:USED 3, 2 labels, a non-finite time: strict warns, lenient clips (both do both)
    extra = [group_record("EVENT", 3), int_param("USED", 3, 3),
             param_record("LABELS", 3, -1, (4, 2), char_data(["A", "B"], 4)),
             param_record("TIMES", 3, 4, (2, 3), b"".join(
                 enc_real(v) for v in (0.0, 0.01, 0.0, math.inf, 0.0, 0.02)))]
    with _opens(_base(extra), mode) as f:
        _points_ok(f)                               # opening and the data are unaffected
        assert f.parameters["EVENT:TIMES"].dims == (2, 3)
        ev = f.events
        assert [e.label for e in ev] == ["A", "B"]                   # clipped to the shortest
        assert ev[0].time == np.float32(0.01) and ev[0].frame == 1
        assert math.isnan(ev[1].time) and ev[1].frame is None
        _warned(f, "EVENT_ARRAYS_MISMATCH", "EVENT_TIME_INVALID")


def row33(mode: str) -> None:
    # channel 99 of A = 0: strict warns, lenient marks the plate unusable (both do both)
    extra = [group_record("FORCE_PLATFORM", 3), int_param("USED", 3, 1),
             param_record("TYPE", 3, 2, (1,), enc_i16(2)),
             param_record("CHANNEL", 3, 2, (6, 1), b"".join(enc_i16(c) for c in
                                                            (1, 2, 99, 4, 5, 6)))]
    with _opens(_base(extra), mode) as f:
        _points_ok(f)
        assert f["FORCE_PLATFORM:CHANNEL"].reshape(-1).tolist() == [1, 2, 99, 4, 5, 6]
        (fp,) = f.force_platforms
        assert fp.usable is False                                    # marked unusable
        _warned(f, "FP_CHANNEL_INVALID")
        with pytest.raises(c3dlazy.C3DError) as e:                  # no numbers, in any mode
            fp.forces[0]
        assert e.value.code == "FP_UNUSABLE"


def row34(mode: str) -> None:
    trial = [group_record("TRIAL", 3),
             param_record("ACTUAL_START_FIELD", 3, 2, (2,), enc_u16(9) + enc_u16(0)),
             param_record("ACTUAL_END_FIELD", 3, 2, (2,), enc_u16(5) + enc_u16(0))]
    with _opens(_base(trial), mode) as f:
        assert "TRIAL_RANGE_INVALID" in _codes(f)
        _points_ok(f)


def row35(mode: str) -> None:
    # (a) ROTATION:DATA_START 1 (the header block); (b) a section past the end of the file
    for ds, code, shape in ((1, "ROTATION_INVALID", (N, 0, 4, 4)),
                            (9, "ROTATION_TRUNCATED", (0, 1, 4, 4))):
        extra = [group_record("ROTATION", 3), int_param("USED", 3, 1),
                 int_param("DATA_START", 3, ds), int_param("RATIO", 3, 1)]
        with _opens(_base(extra), mode) as f:
            _points_ok(f)
            if mode == "strict":
                with pytest.raises(c3dlazy.C3DError) as e:
                    f.rotations                     # noqa: B018
                assert e.value.code == code
            else:
                assert f.rotations.shape == shape   # section ignored / clipped
                assert code in _codes(f)


def row36(mode: str) -> None:
    recs = [*_point_group(p=2, labels=False),
            param_record("LABELS", 1, -1, (4, 1), char_data(["ONLY"], 4))]
    with _opens(_base(recs=recs, p=2), mode) as f:
        assert f.point_labels == ["ONLY", "P002"]
        assert "LABELS_SHORT" in _codes(f)


def row37(mode: str) -> None:
    text = "Hüfte".encode("latin-1")
    extra = [param_record("DESCRIPTIONS", 1, -1, (len(text), 1), text)]
    with _opens(_base(extra), mode) as f:
        assert f.point_descriptions == ["Hüfte"]
        assert "TEXT_LATIN1_FALLBACK" in _codes(f)


def row38(mode: str) -> None:
    with _opens(_base(data=_frames() + bytes(2 * BLOCK)), mode) as f:
        d = [d for d in f.diagnostics if d.code == "TRAILING_BYTES"]
        assert len(d) == 1 and d[0].severity is c3dlazy.Severity.INFO
        _points_ok(f)


ROWS: dict[int, Callable[[str], None]] = {
    int(name[3:]): fn for name, fn in list(globals().items())
    if name.startswith("row") and name[3:].isdigit()}


def test_every_row_is_covered() -> None:
    assert sorted(ROWS) == list(range(1, 39))


_CASES = [(r, m) for r in range(1, 39) for m in ("strict", "lenient")]


@pytest.mark.parametrize("row,mode", _CASES, ids=[f"row{r:02d}-{m}" for r, m in _CASES])
def test_checklist(row: int, mode: str) -> None:
    ROWS[row](mode)


# -- 9.3: what differs between the modes, beyond the rows ---------------------------------

def test_9_3_unsigned_counts_in_both_modes() -> None:
    # a count negative when read signed is unsigned in both modes (it is not a guess)
    n = 40000
    recs = [*_point_group(frames=None), int_param("FRAMES", 1, n - 65536)]
    raw = build_c3d(recs, data=_frames(n), points=1, last=n, scale=-1.0)
    for mode in ("strict", "lenient"):
        with _opens(raw, mode) as f:
            assert f.frame_count == n and f.unsigned.is_unsigned


def test_9_3_misspelling_alias_lenient_only() -> None:
    analog = [group_record("ANALOG", 2), int_param("USED", 2, 1), real_param("RATE", 2, 100.0),
              param_record("OFFSETS", 2, 2, (1,), enc_i16(3))]
    raw = _base(analog, data=_frames(N, 1, a=1), analog=1, samples=1)
    with _opens(raw, "strict") as f:
        assert np.asarray(f.analogs)[:, 0].tolist() == [float(i) for i in range(N)]
    with _opens(raw, "lenient") as f:
        assert np.asarray(f.analogs)[:, 0].tolist() == [float(i - 3) for i in range(N)]
        assert "NAME_ALIAS" in _codes(f)


def test_9_3_resource_caps_in_both_modes() -> None:
    lim = c3dlazy.Limits(max_points=0)
    for mode in ("strict", "lenient"):
        _raises(_base(), "LIMIT_COUNTS", mode, limits=lim)
