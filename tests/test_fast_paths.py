"""The fast decode paths (issue 14): caller buffers, selective decode, the compaction kernel.

Every fast path must give exactly what the plain path gives; the values of the plain path
are checked against independent readers in test_corpus_data.py, and here additionally
against the values the writer was given.
"""

from __future__ import annotations

import numpy as np
import pytest

import c3dlazy
from c3dlazy import decode
from c3dlazy.limits import Limits
from c3dlazy.numbers import ieee_to_vax, vax_to_ieee

KINDS = [("intel", "float"), ("intel", "int"), ("mips", "float"), ("mips", "int"),
         ("dec", "float"), ("dec", "int")]
F, P, A, S = 301, 9, 5, 3


def _values(seed: int = 0):
    rng = np.random.default_rng(seed)
    pts = rng.integers(-3000, 3000, (F, P, 3)).astype(np.float32) / np.float32(4)
    pts[rng.random((F, P)) < 0.1] = np.nan
    res = np.where(np.isnan(pts[..., 0]), np.nan, rng.integers(0, 200, (F, P)) / 8)
    cam = np.where(np.isnan(pts[..., 0]), 0, rng.integers(0, 128, (F, P))).astype(np.uint8)
    ana = rng.integers(-1000, 1000, (F * S, A)).astype(np.float32)
    return pts, res.astype(np.float32), cam, ana


@pytest.fixture(scope="module", params=KINDS, ids=lambda k: "-".join(k))
def capture(request, tmp_path_factory):
    proc, storage = request.param
    path = tmp_path_factory.mktemp("fast") / f"{proc}-{storage}.c3d"
    pts, res, cam, ana = _values()
    with c3dlazy.Writer(path, n_points=P, n_analog=A, analog_samples_per_frame=S,
                        point_rate=100.0, storage=storage, processor=proc,
                        scale=0.25 if storage == "int" else -0.125,
                        analog_scale=0.5, analog_offset=3) as w:
        w.write_frames(pts, residuals=res, camera_masks=cam, analogs=ana)
    with c3dlazy.open(path) as f:
        yield f, pts, cam


NAMES = ["points", "residuals", "camera_masks", "analogs", "raw_analogs"]


def test_values_are_what_was_written(capture):
    f, pts, cam = capture
    # X, Y, Z are multiples of 1/4 within +-750: exact in every storage used here
    np.testing.assert_array_equal(np.asarray(f.points), pts)
    np.testing.assert_array_equal(np.asarray(f.camera_masks), cam)


@pytest.mark.parametrize("name", NAMES)
def test_read_into_out_equals_plain_read(capture, name):
    f, _pts, _cam = capture
    arr = getattr(f, name)
    plain = np.asarray(arr)
    out = np.full_like(plain, 7)
    assert arr.read(out=out) is out
    np.testing.assert_array_equal(out, plain)
    # re-reading into the same buffer after it was scribbled on
    out[...] = 3
    arr.read(out=out)
    np.testing.assert_array_equal(out, plain)
    n = len(arr)
    for a, b in [(0, 1), (1, 2), (5, n - 4), (n - 1, n), (7, 7), (0, n)]:
        part = np.empty((b - a, *plain.shape[1:]), plain.dtype)
        np.testing.assert_array_equal(arr.read(slice(a, b), out=part), plain[a:b])
        np.testing.assert_array_equal(arr.read(slice(a, b)), plain[a:b])


def test_read_into_out_in_small_steps_and_partial_analog_frames(capture, monkeypatch):
    f, _pts, _cam = capture
    monkeypatch.setattr("c3dlazy.arrays.OUT_CHUNK_BYTES", 1)   # one frame per step
    plain = np.asarray(f.analogs)
    for a, b in [(1, 2), (1, 3 * S + 2), (S, 10 * S), (2, len(plain) - 1)]:
        out = np.empty((b - a, A), np.float32)
        np.testing.assert_array_equal(f.analogs.read(slice(a, b), out=out), plain[a:b])
    pts = np.asarray(f.points)
    out = np.empty_like(pts)
    np.testing.assert_array_equal(f.points.read(out=out), pts)


def test_read_out_is_checked(capture):
    f, _pts, _cam = capture
    good = np.empty((F, P, 3), np.float32)
    for bad in [np.empty((F, P, 3), np.float64), np.empty((F - 1, P, 3), np.float32),
                np.empty((F, P, 6), np.float32)[..., ::2], np.empty((F, P, 3), np.float32)[::-1]]:
        with pytest.raises(ValueError, match="out must be"):
            f.points.read(out=bad)
    ro = good.copy()
    ro.flags.writeable = False
    with pytest.raises(ValueError):
        f.points.read(out=ro)
    with pytest.raises(ValueError, match="step 1"):
        f.points.read(slice(0, 10, 2), out=good[:5])
    with pytest.raises(TypeError):
        f.points.read(3)  # type: ignore[arg-type]


def test_out_is_not_limited_by_the_read_cap(capture):
    f0, _pts, _cam = capture
    with c3dlazy.open(f0.name, limits=Limits(max_read_bytes=4096)) as f:
        with pytest.raises(c3dlazy.LimitExceededError):
            np.asarray(f.points)
        out = np.empty((F, P, 3), np.float32)
        np.testing.assert_array_equal(f.points.read(out=out), np.asarray(f0.points))


@pytest.mark.parametrize("key", [
    (slice(None), [3, 7]), (slice(None), [-1, 0, 0]), (slice(2, 50), np.array([8, 1])),
    (slice(None), np.arange(P) % 2 == 0), (slice(None, None, -3), [2]),
    (slice(None), [3, 7], 1), (slice(None), [3, 7], slice(0, 2)), ([1, 2], [3, 4]),
    (5, [3, 7]), (slice(None), []),
])
def test_axis1_arrays(capture, key):
    f, _pts, _cam = capture
    for name in ("points", "residuals", "camera_masks"):
        arr = getattr(f, name)
        k = key if arr.ndim == 3 or len(key) < 3 else key[:2]
        np.testing.assert_array_equal(arr[k], np.asarray(arr)[k])

    def for_channels(x):
        if isinstance(x, (list, np.ndarray)) and len(x):
            x = np.asarray(x)
            return np.arange(A) % 2 == 0 if x.dtype == bool else x % A
        return x

    ka = tuple(for_channels(x) for x in key[:2])
    np.testing.assert_array_equal(f.analogs[ka], np.asarray(f.analogs)[ka])


def test_axis1_array_decodes_only_the_points_asked_for(capture, monkeypatch):
    f, _pts, _cam = capture
    seen = []
    real = decode.PointDecoder.decode

    def spy(self, raw, *a, **k):
        seen.append(raw.shape)
        return real(self, raw, *a, **k)

    monkeypatch.setattr(decode.PointDecoder, "decode", spy)
    f.points[:, [3, 7]]
    assert seen == [(F, 2, 4)]


def test_axis1_bad_indices(capture):
    f, _pts, _cam = capture
    with pytest.raises(IndexError):
        f.points[:, [P]]
    with pytest.raises(IndexError):
        f.points[:, np.ones(P + 1, bool)]


@pytest.mark.parametrize("dtype", ["<f4", ">f4", "<u4", "<i2", ">i2"])
@pytest.mark.parametrize("shape", [(1, 1), (1, 5), (6, 1), (4, 7), (200, 33)])
@pytest.mark.parametrize("unaligned", [False, True])
def test_compaction_kernel(dtype, shape, unaligned):
    n, p = shape
    extra = 3      # other words between frames, as the analog block of a record
    raw = np.random.default_rng(1).integers(0, 2 ** 15, n * (4 * p + extra) + 1)
    words = raw.astype(dtype)[1:] if unaligned else raw.astype(dtype)[:-1]
    frames = np.lib.stride_tricks.as_strided(
        words, shape=(n, p, 4), strides=(words.strides[0] * (4 * p + extra),
                                         4 * words.strides[0], words.strides[0]))
    want = np.empty((n, p, 3), dtype)
    for k in range(3):
        want[..., k] = frames[..., k]
    got = np.zeros((n, p, 3), dtype)
    decode.compact_xyz(frames, got)
    assert got.tobytes() == want.tobytes()


def test_the_fast_compaction_is_in_use():
    # the overlapping copy is what makes point reads fast; numpy must do it front to back
    assert decode.compact_xyz is decode._compact_overlapping


def test_vax_conversion_in_place_matches():
    rng = np.random.default_rng(2)
    vals = (rng.standard_normal(200_000) * 10.0 ** rng.integers(-30, 30, 200_000))
    bits = ieee_to_vax(vals.astype(np.float32))
    # the rare patterns: zero, dirty zero, exponents 1 and 2, reserved operands
    rare = np.array([0x0, 0x00000001, 0x00008000, 0x0080_0000 >> 16, 0x0001_0080,
                     0x0000_0100, 0x1234_0080], dtype="<u4")
    bits = np.concatenate([bits, rare, bits[:7]]).astype("<u4")
    want, n_want = vax_to_ieee(bits)
    buf = bits.copy()
    got, n_got = vax_to_ieee(buf, out=buf)
    assert n_got == n_want
    assert got is buf
    assert buf.view("<f4").tobytes() == want.tobytes()
    other = np.empty(bits.shape, np.float32)
    vax_to_ieee(bits, out=other)
    assert other.tobytes() == want.tobytes()
    with pytest.raises(ValueError):
        vax_to_ieee(bits, out=np.empty(3, np.float32))


def test_analog_blocks_of_any_size(capture, monkeypatch):
    f, _pts, _cam = capture
    whole = np.asarray(f.analogs)
    if f.storage == "float":
        # physical values written: integers, scale 0.5, offset 3 -> exact in float32
        np.testing.assert_array_equal(whole, _values()[3])
    for block in (4, 60, 4 * A * 7 + 4):     # one row, rows + a ragged tail, odd sizes
        monkeypatch.setattr(decode, "ANALOG_BLOCK_BYTES", block)
        np.testing.assert_array_equal(np.asarray(f.analogs), whole)
        np.testing.assert_array_equal(f.analogs[:, [4, 1]], whole[:, [4, 1]])


#: fourth words and what C3D-FORMAT.md 5.4 makes of them: valid, invalid or unknown
W4_RULE = [(0.0, "valid"), (5.0, "valid"), (32766.0, "valid"), (-0.0, "valid"),
           (-1.0, "invalid"), (-0.5, "invalid"), (-1e-40, "invalid"), (-32768.5, "invalid"),
           (40000.0, "invalid"), (32768.0, "invalid"), (-32769.0, "unknown"),
           (65536.0, "unknown"), (np.inf, "unknown"), (np.nan, "unknown"), (-np.inf, "unknown")]


@pytest.mark.parametrize("only_negative", [True, False])
def test_fourth_word_classes(tmp_path, only_negative):
    rule = [r for r in W4_RULE if r[1] == "valid" or (r[0] < 0 and r[1] == "invalid")] \
        if only_negative else W4_RULE
    n = len(rule)
    path = tmp_path / "w4.c3d"
    pts = np.arange(3 * n * 2, dtype=np.float32).reshape(2, n, 3) + 1
    with c3dlazy.Writer(path, n_points=n, point_rate=10.0, scale=-1.0) as w:
        w.write_frames(pts)
    data = bytearray(path.read_bytes())
    with c3dlazy.open(bytes(data)) as f:
        start = f.layout.data_offset
    for frame in range(2):
        for i, (w4, _kind) in enumerate(rule):
            at = start + frame * 16 * n + 16 * i + 12
            data[at:at + 4] = np.float32(w4).tobytes()
    with c3dlazy.open(bytes(data), mode="lenient") as f:
        xyz, res = np.asarray(f.points), np.asarray(f.residuals)
    for i, (w4, kind) in enumerate(rule):
        assert np.isnan(xyz[:, i]).all() == (kind == "invalid"), (w4, kind)
        assert np.isnan(res[:, i]).all() == (kind != "valid"), (w4, kind)
        if kind == "valid":
            assert (res[:, i] == (int(w4) & 0xFF)).all()


def test_calibration_median_is_numpys():
    from c3dlazy.calibration import _median
    rng = np.random.default_rng(3)
    for shape in [(1, 3), (2, 3), (7, 4), (256, 16), (5,), (6,)]:
        a = rng.integers(-40000, 40000, shape).astype(np.float64)
        np.testing.assert_array_equal(_median(a), np.median(a, axis=0))
        a[min(2, shape[0] - 1)] = np.nan
        np.testing.assert_array_equal(_median(a), np.median(a, axis=0))


def _rss_file_kib() -> int | None:
    try:
        with open("/proc/self/status") as fh:
            for line in fh:
                if line.startswith("RssFile:"):
                    return int(line.split()[1])
    except OSError:
        return None
    return None


@pytest.mark.skipif(_rss_file_kib() is None, reason="needs /proc/self/status RssFile (Linux)")
def test_streaming_a_mapped_file_keeps_its_pages_released(tmp_path):
    path = tmp_path / "long.c3d"
    frames, points = 10_000, 160                 # 25.6 MB of frames
    rng = np.random.default_rng(4)
    with c3dlazy.Writer(path, n_points=points, point_rate=100.0) as w:
        for _ in range(frames // 1000):
            w.write_frames(rng.uniform(-1, 1, (1000, points, 3)).astype(np.float32))
    with c3dlazy.open(path) as f:
        f.calibration  # noqa: B018
        before = _rss_file_kib()
        peak = 0
        for i, _chunk in enumerate(f.iter_chunks(frames=8)):    # 20 KB chunks: many faults
            if i % 50 == 0:
                peak = max(peak, _rss_file_kib() - before)
    # without the look-back every chunk left its fault-around pages mapped: ~the whole file
    assert peak < 8 * 1024, f"mapped file pages grew by {peak} KiB while streaming"
