"""The writer: round trips on every processor, long captures, many labels, parameter records,
byte layout, streaming, and a lossless re-encode of every corpus file."""

from __future__ import annotations

import io
import math
import struct

import numpy as np
import pytest
from conftest import CORPUS, corpus_files, corpus_id
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import c3dlazy
from c3dlazy.errors import Severity
from c3dlazy.numbers import FORMATS
from c3dlazy.testing import C3DSample, c3d_files, chunk_sizes, write_kwargs
from c3dlazy.writer import GroupSpec, ParamSpec, Writer, copy, write

PROCS = ("intel", "dec", "mips")
STORAGES = ("float", "int")
SETTINGS = settings(max_examples=60, deadline=None,
                    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])


def _open(data: bytes, mode: str = "strict"):
    return c3dlazy.open(data, mode=mode)


def _sample(P=3, F=12, A=2, S=2, storage="float", processor="intel", seed=0, **kw) -> C3DSample:
    rng = np.random.default_rng(seed)
    if storage == "int":
        scale = 0.1
        pts = rng.uniform(-3000, 3000, (F, P, 3))
        an = rng.normal(0, 2, (F * S, A))                 # volts: the writer picks SCALE
    else:
        scale = -0.1
        pts = rng.normal(0, 500, (F, P, 3)).astype(np.float32).astype(np.float64)
        an = rng.normal(0, 2, (F * S, A)).astype(np.float32).astype(np.float64)
    inval = rng.random((F, P)) < 0.2
    pts[inval] = np.nan
    units = rng.integers(0, 256, (F, P))
    s32 = float(np.float32(abs(scale)))
    res = units * s32
    cams = rng.integers(0, 128, (F, P)).astype(np.uint8)
    kwargs = dict(points=pts, residuals=res, camera_masks=cams, analogs=an, point_rate=100.0,
                  storage=storage, scale=scale, processor=processor,
                  analog_samples_per_frame=S, **kw)
    buf = io.BytesIO()
    write(buf, **kwargs)
    return C3DSample(buf.getvalue(), pts, np.where(inval, np.nan, res),
                     np.where(inval, 0, cams).astype(np.uint8), an, kwargs)


def _no_warnings(f) -> None:
    bad = [d for d in f.diagnostics if d.severity != Severity.INFO]
    assert not bad, bad


# -- round trips -----------------------------------------------------------------------
@pytest.mark.parametrize("processor", PROCS)
@pytest.mark.parametrize("storage", STORAGES)
def test_roundtrip_each_processor(processor, storage):
    s = _sample(storage=storage, processor=processor,
                point_labels=["LASI", "RASI", "LPSI"], analog_labels=["FX", "FY"],
                events=[("RHS", 0.25, True), ("LTO", 1.5, False)])
    with _open(s.data) as f:
        s.check(f)
        _no_warnings(f)
        assert f.processor == processor
        assert f["POINT:SCALE"] == pytest.approx(abs(s.scale) * (1 if storage == "int" else -1))
        assert float(f["ANALOG:GEN_SCALE"]) == 1.0
        if storage == "float":
            assert f["ANALOG:SCALE"].tolist() == [1.0, 1.0]
            assert f["ANALOG:OFFSET"].tolist() == [0, 0]
        else:     # each channel spans (nearly) the whole 16-bit range
            raw = np.asarray(f.raw_analogs[:], dtype=np.int64)
            assert np.all(raw.max(axis=0) - raw.min(axis=0) >= 65000)
        assert f.analog_rate == 200.0


@SETTINGS
@given(c3d_files())
def test_roundtrip_property(sample):
    with _open(sample.data) as f:
        sample.check(f)
        _no_warnings(f)


@SETTINGS
@given(st.data())
def test_streamed_chunks_equal_one_shot(data):
    kwargs, _extra, _r, _m = data.draw(write_kwargs(max_frames=25))
    one = io.BytesIO()
    write(one, **kwargs)
    pts, res, cam, an = (kwargs.pop(k) for k in ("points", "residuals", "camera_masks",
                                                   "analogs"))
    S = kwargs.pop("analog_samples_per_frame")
    F, P = pts.shape[:2]
    A = an.shape[1]
    sizes = data.draw(chunk_sizes(F))
    with _open(one.getvalue()) as f:    # the streaming writer is given the calibration
        kwargs["analog_scale"] = f.parameter_index.numbers("ANALOG:SCALE")
        kwargs["analog_offset"] = f.parameter_index.numbers("ANALOG:OFFSET")
    out = io.BytesIO()
    with Writer(out, n_points=P, n_analog=A, analog_samples_per_frame=S, **kwargs) as w:
        i = 0
        for n in sizes:
            w.write_frames(pts[i:i + n], res[i:i + n], cam[i:i + n], an[i * S:(i + n) * S])
            i += n
    assert w.frames == F
    assert out.getvalue() == one.getvalue()


def test_write_to_path_and_seekable_offset(tmp_path):
    s = _sample()
    p = tmp_path / "x.c3d"
    write(p, **s.kwargs)
    assert p.read_bytes() == s.data
    with c3dlazy.open(p) as f:
        s.check(f)
    # a seekable file object that already holds bytes: the C3D file starts at tell()
    buf = io.BytesIO()
    buf.write(b"prefix")
    write(buf, **s.kwargs)
    assert buf.getvalue()[6:] == s.data


class _Pipe(io.RawIOBase):
    def __init__(self):
        self.chunks = []

    def writable(self):
        return True

    def seekable(self):
        return False

    def write(self, b):
        self.chunks.append(bytes(b))
        return len(b)


def test_non_seekable_target():
    s = _sample()
    pipe = _Pipe()
    write(pipe, **s.kwargs)          # write() knows F up front
    assert b"".join(pipe.chunks) == s.data
    with pytest.raises(ValueError, match="non-seekable"):
        Writer(_Pipe(), n_points=1, point_rate=100.0)
    w = Writer(_Pipe(), n_points=1, point_rate=100.0, n_frames=3)
    w.write_frames(np.zeros((2, 1, 3)))
    with pytest.raises(ValueError, match="declared"):
        w.close()


def test_writer_patches_counts_on_close():
    out = io.BytesIO()
    rng = np.random.default_rng(1)
    chunks = [rng.normal(size=(n, 2, 3)).astype(np.float32) for n in (5, 1, 17, 0, 9)]
    with Writer(out, n_points=2, n_analog=1, analog_rate=300.0, point_rate=100.0) as w:
        for c in chunks:
            w.write_frames(c, analogs=np.ones((len(c) * 3, 1)))
    with _open(out.getvalue()) as f:
        assert f.frame_count == 32
        assert f.header.last_frame == 32
        assert int(f["POINT:FRAMES"]) == 32
        assert f["TRIAL:ACTUAL_END_FIELD"].tolist() == [32, 0]
        assert f.analog_samples_per_frame == 3
        assert np.array_equal(np.asarray(f.points[:]), np.concatenate(chunks))
        _no_warnings(f)


# -- long captures and many labels --------------------------------------------------------
@pytest.mark.parametrize("processor", PROCS)
@pytest.mark.parametrize("storage", STORAGES)
def test_70000_frames(processor, storage):
    F = 70000
    t = np.arange(F, dtype=np.float64)
    pts = np.stack([t % 1000, -(t % 777), np.full(F, 12.5)], axis=1)[:, None, :]
    pts[123] = np.nan
    out = io.BytesIO()
    write(out, pts, point_rate=1000.0, storage=storage, scale=0.5 if storage == "int" else None,
          processor=processor, long_frames=True)
    with _open(out.getvalue()) as f:
        assert f.frame_count == F
        assert (f.header.first_frame, f.header.last_frame) == (1, 65535)
        p = f.parameters["POINT:FRAMES"]
        assert p.type == "float" and float(p.value) == F
        assert float(f["POINT:LONG_FRAMES"]) == F
        assert f["TRIAL:ACTUAL_START_FIELD"].astype(np.uint16).tolist() == [1, 0]
        assert f["TRIAL:ACTUAL_END_FIELD"].astype(np.uint16).tolist() == [F & 0xFFFF, F >> 16]
        got = np.asarray(f.points[:], dtype=np.float64)
        assert np.array_equal(got, pts, equal_nan=True)
        assert np.array_equal(np.asarray(f.points[69990:70000]), pts[69990:], equal_nan=True)
        _no_warnings(f)


@pytest.mark.parametrize("F", [32767, 40000, 65534, 65535])
def test_frame_counts_around_16_bits(F):
    out = io.BytesIO()
    write(out, np.zeros((F, 1, 3)), point_rate=100.0, processor="mips")
    with _open(out.getvalue()) as f:
        assert f.frame_count == F
        p = f.parameters["POINT:FRAMES"]
        if F < 65535:           # integer, unsigned pattern above 32767 (C3D-FORMAT.md 6.1, 7.2)
            assert p.type == "int" and int(p.unsigned[0]) == F
        else:                   # 65535 as an int16 would be the "saturated" -1 marker
            assert p.type == "float" and float(p.value) == F
        assert f.header.last_frame == min(F, 65535)
        _no_warnings(f)


@pytest.mark.parametrize("processor", PROCS)
def test_300_points_and_300_channels(processor):
    P, A, F = 300, 300, 3
    labels = [f"M{i:03d}" for i in range(P)]
    alabels = [f"CH_{i}" for i in range(A)]
    rng = np.random.default_rng(3)
    pts = rng.normal(size=(F, P, 3)).astype(np.float32).astype(np.float64)
    an = rng.normal(size=(F, A)).astype(np.float32).astype(np.float64)
    scales = np.linspace(0.5, 2.0, A).astype(np.float32)
    offsets = np.arange(A) - 100
    out = io.BytesIO()
    write(out, pts, analogs=an, point_labels=labels, analog_labels=alabels, point_rate=50.0,
          processor=processor, raw_analogs=True, analog_scale=scales, analog_offset=offsets,
          parameters={"ANALOG": {"UNITS": ["V"] * 200 + ["N"] * 100}})
    with _open(out.getvalue()) as f:
        assert f.point_count == P and f.analog_channel_count == A
        assert f.point_labels == labels
        assert f.analog_labels == alabels
        assert f.parameters["POINT:LABELS"].dims == (4, 255)
        assert f.parameters["POINT:LABELS2"].dims == (4, 45)
        assert f.parameters["POINT:DESCRIPTIONS2"].dims[1] == 45
        assert f.parameters["ANALOG:LABELS2"].dims[1] == 45
        assert f.parameters["ANALOG:SCALE2"].dims == (45,)
        assert f.parameters["ANALOG:OFFSET2"].dims == (45,)
        assert f.parameter_index.strings("ANALOG:UNITS") == ["V"] * 200 + ["N"] * 100
        assert np.array_equal(f.parameter_index.numbers("ANALOG:OFFSET"), offsets)
        assert np.array_equal(np.asarray(f.points[:]), pts)
        assert np.array_equal(np.asarray(f.raw_analogs[:]), an)
        cal = (an - offsets) * scales.astype(np.float64)
        assert np.allclose(np.asarray(f.analogs[:]), cal, rtol=1e-6)
        _no_warnings(f)


def test_analog_only_and_point_only():
    an = np.arange(40, dtype=np.float64).reshape(20, 2)
    out = io.BytesIO()
    write(out, None, analogs=an, point_rate=10.0, analog_rate=40.0)
    with _open(out.getvalue()) as f:
        assert (f.point_count, f.frame_count, f.analog_samples_per_frame) == (0, 5, 4)
        assert np.array_equal(np.asarray(f.analogs[:]), an)
    out = io.BytesIO()
    write(out, np.ones((4, 2, 3)), point_rate=10.0)
    with _open(out.getvalue()) as f:
        assert (f.point_count, f.analog_channel_count, f.frame_count) == (2, 0, 4)


def test_int_storage_auto_scale_and_limits():
    pts = np.array([[[1000.0, -2000.0, 3.0]]])
    out = io.BytesIO()
    write(out, pts, point_rate=10.0, storage="int")
    with _open(out.getvalue()) as f:
        scale = float(f["POINT:SCALE"])
        assert scale > 0
        assert np.abs(np.asarray(f.points[:]) - pts).max() <= scale / 2 * 1.0001
    with pytest.raises(ValueError, match="overflow"):
        write(io.BytesIO(), pts, point_rate=10.0, storage="int", scale=0.01)
    with pytest.raises(ValueError, match="7 bits"):
        write(io.BytesIO(), pts, camera_masks=[[128]], point_rate=10.0)
    with pytest.raises(ValueError, match=r"0\.\.255"):
        write(io.BytesIO(), pts, residuals=[[300.0]], point_rate=10.0)
    with pytest.raises(ValueError, match=r"-32768\.\.32767"):
        write(io.BytesIO(), pts, analogs=[[40000.0]], point_rate=10.0, storage="int", scale=1,
              raw_analogs=True)


# -- parameters ---------------------------------------------------------------------------
def test_parameter_types_dims_descriptions():
    cube = np.arange(24, dtype=np.int16).reshape(2, 3, 4)
    corners = np.arange(3 * 4 * 2, dtype=np.float32).reshape(3, 4, 2)
    params = {
        "POINT": {"UNITS": "m", "X_SCREEN": ParamSpec("+X", description="screen x", locked=True)},
        "SUBJECTS": GroupSpec({
            "NAMES": ["Alice", "Bob"],
            "USED": np.int16(2),
            "FLAGS": np.array([1, -2, 127], dtype=np.int8),
            "BODYMASS": np.float32(71.5),
            "CUBE": cube,
            "PAIRS": np.array([["ANGLES", "ANGLE"], ["FORCES", "FORCE"]]).T,  # (2, N) strings
            "GEN": ParamSpec([1, 2, 3], type="float", description="as real"),
            "EMPTY": ParamSpec([], type="float"),
            "BIG": ParamSpec(np.arange(300, dtype=np.int16)),
        }, description="Subjects", locked=True),
        "FORCE_PLATFORM": {"CORNERS": corners, "USED": 2},
        "lower": {"Mixed": "case kept"},
    }
    out = io.BytesIO()
    write(out, np.zeros((2, 1, 3)), point_rate=100.0, parameters=params, processor="dec")
    with _open(out.getvalue()) as f:
        _no_warnings(f)
        assert f["POINT:UNITS"] == "m"
        x = f.parameters["POINT:X_SCREEN"]
        assert (x.value, x.description, x.locked) == ("+X", "screen x", True)
        g = f.groups["SUBJECTS"]
        assert (g.description, g.locked) == ("Subjects", True)
        assert f["SUBJECTS:NAMES"] == ["Alice", "Bob"]
        assert f.parameters["SUBJECTS:NAMES"].dims == (5, 2)
        assert f.parameters["SUBJECTS:USED"].type == "int" and f["SUBJECTS:USED"] == 2
        assert f.parameters["SUBJECTS:FLAGS"].type == "byte"
        assert f["SUBJECTS:FLAGS"].tolist() == [1, -2, 127]
        assert f.parameters["SUBJECTS:BODYMASS"].type == "float"
        assert f.parameters["SUBJECTS:BODYMASS"].dims == ()
        assert float(f["SUBJECTS:BODYMASS"]) == 71.5
        c = f.parameters["SUBJECTS:CUBE"]
        assert c.dims == (2, 3, 4) and np.array_equal(c.value, cube)
        # Fortran order: the first dimension varies fastest in the file
        assert np.frombuffer(c.raw, "<i2").tolist() == cube.ravel(order="F").tolist()
        pairs = f.parameters["SUBJECTS:PAIRS"]
        assert pairs.dims == (6, 2, 2)
        assert pairs.value == ["ANGLES", "ANGLE", "FORCES", "FORCE"]
        assert f.parameters["SUBJECTS:GEN"].type == "float"
        assert f["SUBJECTS:GEN"].tolist() == [1.0, 2.0, 3.0]
        assert f.parameters["SUBJECTS:EMPTY"].dims == (0,)
        assert f.parameters["SUBJECTS:BIG"].dims == (255,)
        assert f.parameters["SUBJECTS:BIG2"].dims == (45,)
        assert np.array_equal(f.parameter_index.numbers("SUBJECTS:BIG"), np.arange(300))
        assert np.array_equal(f["FORCE_PLATFORM:CORNERS"], corners)
        assert f["LOWER:MIXED"] == "case kept"
        assert "Mixed" in [r.name for r in f.parameter_index.walk.records]


def test_managed_parameters_rejected():
    for g, p in (("POINT", "FRAMES"), ("point", "used"), ("POINT", "DATA_START"),
                 ("TRIAL", "ACTUAL_END_FIELD"), ("ANALOG", "USED"), ("ANALOG", "SCALE"),
                 ("analog", "offset"), ("ANALOG", "GEN_SCALE")):
        with pytest.raises(ValueError, match="written by the writer"):
            write(io.BytesIO(), np.zeros((1, 1, 3)), point_rate=1.0, parameters={g: {p: 1}})


def test_header_events():
    ev = [(f"E{i}", i * 0.5, i % 2 == 0) for i in range(18)]
    out = io.BytesIO()
    write(out, np.zeros((3, 1, 3)), point_rate=100.0, events=ev, processor="mips")
    with _open(out.getvalue()) as f:
        assert [(e.label, e.time, e.display) for e in f.header.events] == ev
        assert f.header.event_label_key == 12345
    with pytest.raises(ValueError, match="18"):
        write(io.BytesIO(), np.zeros((1, 1, 3)), point_rate=1.0, events=[*ev, ("X", 0.0)])
    with pytest.raises(ValueError, match="4 characters"):
        write(io.BytesIO(), np.zeros((1, 1, 3)), point_rate=1.0, events=[("TOOLONG", 0.0)])


# -- byte layout --------------------------------------------------------------------------
def _walk(data: bytes, fmt) -> list[tuple[int, int, int, bytes, int]]:
    """Independent record walk: (pos, name_len, gid, name, offset) following offsets."""
    base = (data[0] - 1) * 512
    pos = base + 4
    out = []
    while True:
        n = struct.unpack("b", data[pos:pos + 1])[0]
        g = struct.unpack("b", data[pos + 1:pos + 2])[0]
        if n == 0:
            return out
        name = data[pos + 2:pos + 2 + abs(n)]
        op = pos + 2 + abs(n)
        off = fmt.i16(data, op)
        out.append((pos, n, g, name, off))
        # natural size: group 3 + m; parameter 5 + d + T + m
        if g < 0:
            m = data[op + 2]
            assert off == 3 + m
        else:
            t = struct.unpack("b", data[op + 2:op + 3])[0]
            d = data[op + 3]
            dims = data[op + 4:op + 4 + d]
            T = abs(t) * math.prod(dims)
            m = data[op + 4 + d + T]
            assert off == 5 + d + T + m
        pos = op + off


@pytest.mark.parametrize("processor", PROCS)
@pytest.mark.parametrize("storage", STORAGES)
def test_byte_layout(processor, storage):
    s = _sample(storage=storage, processor=processor, P=4, F=7, A=3, S=5)
    data = s.data
    fmt = FORMATS[processor]
    assert data[0] == 2 and data[1] == 0x50
    psec = data[512:516]
    assert psec[3] == {"intel": 84, "dec": 85, "mips": 86}[processor]
    blocks = psec[2]
    data_start = fmt.u16(data, 16)
    assert data_start == 2 + blocks
    recs = _walk(data, fmt)
    end = recs[-1][0] + 2 + abs(recs[-1][1]) + recs[-1][4]
    assert end + 1 <= 512 + blocks * 512          # the terminator byte is inside the section
    assert data[end] == 0
    # block count is minimal, up to the 2 bytes reserved for a real POINT:FRAMES (streaming)
    assert (end - 512 + 2 + 2) > (blocks - 1) * 512
    with _open(data) as f:
        assert int(f["POINT:DATA_START"]) == data_start
        fb = (4 * 4 + 3 * 5) * (2 if storage == "int" else 4)
        assert len(data) == -(-((data_start - 1) * 512 + 7 * fb) // 512) * 512
        # header words
        assert (fmt.u16(data, 2), fmt.u16(data, 4), fmt.u16(data, 18)) == (4, 15, 5)
        assert f.header.frame_rate == 100.0
        assert (f.header.scale > 0) == (storage == "int")
    if processor == "mips":   # offsets big-endian too
        pos, n, _g, _name, off = recs[0]
        op = pos + 2 + abs(n)
        assert struct.unpack(">h", data[op:op + 2])[0] == off


def test_w4_encoding_int_and_float():
    pts = np.array([[[1.0, 2.0, 3.0], [np.nan, 0, 0]]])
    out = io.BytesIO()
    write(out, pts, residuals=[[0.3, 0]], camera_masks=[[0x3E, 0]], point_rate=1.0,
          storage="int", scale=0.1)
    d = out.getvalue()
    ds = FORMATS["intel"].u16(d, 16)
    words = np.frombuffer(d, "<i2", 8, (ds - 1) * 512)
    assert words.tolist() == [10, 20, 30, 0x3E03, 0, 0, 0, -1]
    out = io.BytesIO()
    write(out, pts, residuals=[[0.3, 0]], camera_masks=[[0x3E, 0]], point_rate=1.0,
          storage="float", scale=0.1, processor="mips")
    d = out.getvalue()
    ds = FORMATS["mips"].u16(d, 16)
    words = np.frombuffer(d, ">f4", 8, (ds - 1) * 512)
    assert words.tolist() == [1.0, 2.0, 3.0, float(0x3E03), 0, 0, 0, -1.0]


# -- corpus re-encode ---------------------------------------------------------------------
CORPUS_FILES = corpus_files()


def _same(a, b) -> bool:
    if isinstance(a, (np.ndarray, np.generic)) or isinstance(b, (np.ndarray, np.generic)):
        a, b = np.asarray(a), np.asarray(b)
        return a.shape == b.shape and a.dtype == b.dtype and \
            np.array_equal(a, b, equal_nan=a.dtype.kind == "f")
    return a == b


def _value(p):
    try:
        return p.value
    except c3dlazy.C3DError as exc:
        return ("error", exc.code)


def _compare(src, dst) -> None:
    assert list(src.parameters) == list(dst.parameters)
    assert list(src.groups) == list(dst.groups)
    for key in src.groups:
        a, b = src.groups[key], dst.groups[key]
        assert (a.name, a.ids, a.locked, a.description) == (b.name, b.ids, b.locked,
                                                            b.description), key
    for key in src.parameters:
        a, b = src.parameters[key], dst.parameters[key]
        assert (a.type, a.type_code, a.dims, a.locked) == (b.type, b.type_code, b.dims,
                                                           b.locked), key
        assert a.description == b.description, key
        if key == "POINT:DATA_START":
            continue
        assert _same(_value(a), _value(b)), key
    assert len(src.parameter_index.duplicates) == len(dst.parameter_index.duplicates)
    for attr in ("frame_count", "point_count", "analog_channel_count",
                 "analog_samples_per_frame", "storage", "point_rate", "analog_rate",
                 "first_frame", "point_labels", "analog_labels"):
        assert getattr(src, attr) == getattr(dst, attr), attr
    assert src.header.events == dst.header.events
    for attr in ("points", "residuals", "camera_masks", "analogs", "raw_analogs"):
        x, y = np.asarray(getattr(src, attr)[:]), np.asarray(getattr(dst, attr)[:])
        assert x.dtype == y.dtype and x.shape == y.shape, attr
        assert np.array_equal(x, y, equal_nan=x.dtype.kind == "f"), attr


@pytest.mark.skipif(not CORPUS_FILES, reason=f"corpus folder {CORPUS} is absent")
@pytest.mark.parametrize("path", CORPUS_FILES, ids=corpus_id)
def test_corpus_copy_same_processor(path):
    out = io.BytesIO()
    copy(path, out)
    with c3dlazy.open(path, mode="lenient") as src, _open(out.getvalue(), "lenient") as dst:
        assert dst.processor == src.processor
        _compare(src, dst)
    # the copy is a clean file: a second copy is byte-identical
    again = io.BytesIO()
    copy(out.getvalue(), again)
    assert again.getvalue() == out.getvalue()


@pytest.mark.skipif(not CORPUS_FILES, reason=f"corpus folder {CORPUS} is absent")
@pytest.mark.parametrize("processor", PROCS)
@pytest.mark.parametrize("path", CORPUS_FILES, ids=corpus_id)
def test_corpus_copy_other_processor(path, processor):
    out = io.BytesIO()
    try:
        copy(path, out, processor=processor)
    except c3dlazy.UnrepresentableError as exc:
        # the source holds reals VAX F cannot encode: refused, naming the record
        assert processor == "dec" and "VAX F cannot represent" in str(exc), exc
        assert exc.code == "UNREPRESENTABLE" and exc.where
        return
    with c3dlazy.open(path, mode="lenient") as src, _open(out.getvalue(), "lenient") as dst:
        assert dst.processor == processor
        _compare(src, dst)


def test_copy_to_path(tmp_path):
    s = _sample(storage="int", processor="dec")
    src = tmp_path / "a.c3d"
    src.write_bytes(s.data)
    dst = tmp_path / "b.c3d"
    copy(src, dst, processor="mips")
    with c3dlazy.open(dst) as f:
        s.kwargs["processor"] = "mips"
        s.check(f)


def test_full_range_signed_analogs_lenient():
    # ANALOG:FORMAT = SIGNED is written, so no unsigned heuristic may fire (7.2)
    an = np.array([[32000.0], [-32000.0], [32000.0], [-32000.0]])
    out = io.BytesIO()
    write(out, np.zeros((4, 1, 3)), analogs=an, point_rate=10.0, storage="int", scale=1.0,
          raw_analogs=True)
    with _open(out.getvalue(), "lenient") as f:
        assert f["ANALOG:FORMAT"] == "SIGNED"
        assert np.array_equal(np.asarray(f.analogs[:]), an)


def test_package_exports():
    assert c3dlazy.write is write and c3dlazy.Writer is Writer and c3dlazy.copy is copy
    assert {"write", "Writer", "copy"} <= set(c3dlazy.__all__)
