"""Streaming, truncation and "read only what is asked for" (issue 3, "Must show" 4-5).

* ``iter_chunks`` over a non-seekable pipe gives the same data as the mapped file, for
  Intel / DEC / MIPS and integer / real files;
* a truncated stream: strict raises TruncatedError, lenient yields exactly the whole frames
  present and records TRUNCATED with the declared and available counts;
* a truncated file: strict raises TruncatedError at open, lenient exposes exactly the
  frames present (never a phantom or padded frame);
* reading a middle frame range of a large generated file touches only those bytes.
"""

from __future__ import annotations

import io
import os
import struct
import threading
from pathlib import Path

import numpy as np
import pytest
from conftest import corpus_path, requires_corpus

import c3dlazy

pytestmark = requires_corpus

STREAM_FILES = [
    "c3d.org/sample_01/Eb015vr.c3d",          # DEC real
    "c3d.org/sample_01/Eb015sr.c3d",          # MIPS real
    "c3d.org/sample_01/Eb015si.c3d",          # MIPS int
    "c3d.org/sample_04/sub_labels.c3d",       # DEC int, 800 KB (larger than the open buffer)
    "c3d.org/sample_17/128analogchannels.c3d",  # Intel real, UNSIGNED analog format
    "c3d.org/sample_34/AlbertoINT.c3d",       # Intel int, points only
    "c3d.org/sample_30/emgwl.c3d",            # analog only
    "c3d.org/sample_00/Vicon Motion Systems/pyCGM2 lower limb CGM24 Walking01.c3d",  # NaN xyz
]

FIELDS = ("points", "residuals", "camera_masks", "analogs")


# --------------------------------------------------------------------------- helpers
class _Pipe:
    """A real OS pipe fed by a writer thread in small pieces (non-seekable for the reader)."""

    def __init__(self, data: bytes, piece: int = 7919) -> None:
        r, w = os.pipe()
        self.reader = os.fdopen(r, "rb", buffering=0)
        self._w = w
        self._data = data
        self._piece = piece
        self.thread = threading.Thread(target=self._write, daemon=True)
        self.thread.start()

    def _write(self) -> None:
        try:
            with os.fdopen(self._w, "wb", buffering=0) as fw:
                for i in range(0, len(self._data), self._piece):
                    fw.write(self._data[i:i + self._piece])
        except (BrokenPipeError, OSError):
            pass      # the reader stopped early (strict mode raised): fine

    def close(self) -> None:
        self.reader.close()
        self.thread.join(timeout=10)


def _collect(chunks) -> tuple[dict[str, np.ndarray], list[tuple[int, int]]]:
    parts: dict[str, list[np.ndarray]] = {k: [] for k in FIELDS}
    bounds = []
    for ch in chunks:
        bounds.append((ch.start, ch.stop))
        assert len(ch) == ch.stop - ch.start
        for k in FIELDS:
            parts[k].append(getattr(ch, k))
    return {k: np.concatenate(v) if v else None for k, v in parts.items()}, bounds


def _mapped(path: Path) -> dict[str, np.ndarray]:
    with c3dlazy.open(path, mode="lenient") as f:
        return {k: np.asarray(getattr(f, k)) for k in FIELDS}


def _assert_same(got: dict, want: dict, n: int | None = None, what: str = "") -> None:
    for k in FIELDS:
        w = want[k]
        if n is not None:
            rows = n * (w.shape[0] // max(1, want["points"].shape[0])) if k == "analogs" else n
            w = w[:rows]
        g = got[k]
        if g is None:
            assert w.shape[0] == 0, f"{what} {k}: nothing streamed"
            continue
        np.testing.assert_array_equal(g, w, err_msg=f"{what} {k}")


# --------------------------------------------------------------------------- streams
@pytest.mark.parametrize("rel", STREAM_FILES)
@pytest.mark.parametrize("mode", ["strict", "lenient"])
def test_pipe_stream_equals_mapped_file(rel: str, mode: str) -> None:
    path = corpus_path(rel)
    want = _mapped(path)
    with c3dlazy.open(path, mode="lenient") as ref:
        if mode == "strict":
            try:
                c3dlazy.open(path, mode="strict").close()
            except c3dlazy.C3DError:
                pytest.skip("strict mode refuses this file (covered by the meta tests)")
        F = ref.frame_count
    pipe = _Pipe(path.read_bytes())
    try:
        with c3dlazy.open(pipe.reader, mode=mode) as f:
            assert f.frame_count == F
            got, bounds = _collect(f.iter_chunks(frames=97))
    finally:
        pipe.close()
    assert bounds == [(lo, min(F, lo + 97)) for lo in range(0, F, 97)]
    _assert_same(got, want, what=rel)


def test_pipe_stream_random_access_is_refused_but_chunks_work() -> None:
    path = corpus_path("c3d.org/sample_04/sub_labels.c3d")
    pipe = _Pipe(path.read_bytes())
    try:
        with c3dlazy.open(pipe.reader, mode="lenient") as f:
            with pytest.raises(c3dlazy.C3DError):
                f.points[10:20]
            got, _ = _collect(f.iter_chunks(frames=50))
    finally:
        pipe.close()
    _assert_same(got, _mapped(path))


def _cut_points(data_offset: int, fb: int, frames: int) -> list[tuple[int, int]]:
    """(cut byte, whole frames before it): mid-frame, on a frame boundary, inside the first
    frame, and after the last-but-one frame."""
    k = frames // 3
    return [(data_offset + k * fb + fb // 2, k), (data_offset + (k + 1) * fb, k + 1),
            (data_offset + fb // 3, 0), (data_offset + (frames - 1) * fb + 1, frames - 1)]


@pytest.mark.parametrize("rel", ["c3d.org/sample_04/sub_labels.c3d",        # DEC int
                                 "c3d.org/sample_17/128analogchannels.c3d",  # Intel real
                                 "c3d.org/sample_01/Eb015sr.c3d"])           # MIPS real
def test_truncated_stream(rel: str) -> None:
    path = corpus_path(rel)
    data = path.read_bytes()
    want = _mapped(path)
    with c3dlazy.open(path, mode="lenient") as ref:
        D, FB, F = ref.layout.data_offset, ref.layout.frame_bytes, ref.frame_count
    for cut, whole in _cut_points(D, FB, F):
        # strict: TruncatedError (at open when the stream already ended while the header
        # and parameters were buffered, else while streaming) -- never silently short data
        pipe = _Pipe(data[:cut])
        try:
            with pytest.raises(c3dlazy.TruncatedError), \
                    c3dlazy.open(pipe.reader, mode="strict") as f:
                for _ in f.iter_chunks(frames=64):
                    pass
        finally:
            pipe.close()
        # lenient: exactly the whole frames present, then a TRUNCATED record
        pipe = _Pipe(data[:cut])
        try:
            with c3dlazy.open(pipe.reader, mode="lenient") as f:
                got, bounds = _collect(f.iter_chunks(frames=64))
                diags = [d for d in f.diagnostics if d.code == "TRUNCATED"]
        finally:
            pipe.close()
        n = bounds[-1][1] if bounds else 0
        assert n == whole, f"{rel} cut at {cut}: {n} frames streamed, {whole} present"
        assert all(b - a > 0 for a, b in bounds)
        if whole:
            _assert_same(got, want, whole, what=f"{rel} cut {cut}")
        assert diags, "no TRUNCATED diagnostic"
        d = diags[-1]
        declared = d.raw if isinstance(d.raw, int) else max(d.raw.values())
        assert declared == F and d.chosen == whole, (d.raw, d.chosen)


def test_truncated_stream_of_a_small_file_detected_at_open() -> None:
    """A stream that ends while the header and parameters are still being buffered: the
    layout already knows the size (strict raises at open, lenient clips the count)."""
    path = corpus_path("c3d.org/sample_02/dec_real.c3d")
    data = path.read_bytes()
    want = _mapped(path)
    with c3dlazy.open(path) as ref:
        D, FB = ref.layout.data_offset, ref.layout.frame_bytes
    cut = D + 40 * FB + 100
    pipe = _Pipe(data[:cut])
    try:
        with pytest.raises(c3dlazy.TruncatedError):
            c3dlazy.open(pipe.reader, mode="strict")
    finally:
        pipe.close()
    pipe = _Pipe(data[:cut])
    try:
        with c3dlazy.open(pipe.reader, mode="lenient") as f:
            assert f.frame_count == 40
            got, _ = _collect(f.iter_chunks(frames=7))
            assert "TRUNCATED" in [d.code for d in f.diagnostics]
    finally:
        pipe.close()
    _assert_same(got, want, 40)


# --------------------------------------------------------------------------- truncated files
@pytest.mark.parametrize("rel", ["c3d.org/sample_02/pc_int.c3d",            # Intel int
                                 "c3d.org/sample_01/Eb015vr.c3d",           # DEC real
                                 "c3d.org/sample_01/Eb015si.c3d",           # MIPS int
                                 "c3d.org/sample_22/BKINtechnologies.c3d"])  # Intel real
def test_truncated_file(rel: str, tmp_path: Path) -> None:
    path = corpus_path(rel)
    data = path.read_bytes()
    want = _mapped(path)
    with c3dlazy.open(path, mode="lenient") as ref:
        D, FB, F = ref.layout.data_offset, ref.layout.frame_bytes, ref.frame_count
        S = ref.analog_samples_per_frame
    for cut, whole in _cut_points(D, FB, F):
        p = tmp_path / f"cut{cut}.c3d"
        p.write_bytes(data[:cut])
        with pytest.raises(c3dlazy.TruncatedError):
            c3dlazy.open(p, mode="strict")
        for source in (p, data[:cut]):                 # mapped file and in-memory bytes
            with c3dlazy.open(source, mode="lenient") as f:
                assert f.frame_count == whole
                assert f.points.shape[0] == f.residuals.shape[0] == whole
                assert f.analogs.shape[0] == whole * S
                got = {k: np.asarray(getattr(f, k)) for k in FIELDS}
                _assert_same(got, want, whole, what=f"{rel} cut {cut}")
                with pytest.raises(IndexError):
                    f.points[whole]
                chunks, bounds = _collect(f.iter_chunks(frames=33))
                assert (bounds[-1][1] if bounds else 0) == whole
                if whole:
                    _assert_same(chunks, want, whole)
                codes = [d.code for d in f.diagnostics]
                assert "TRUNCATED" in codes or "FRAMES_EXCEEDS_FILE" in codes


# --------------------------------------------------------------------------- read ranges
def _param_data_offset(data: bytes, group: str, name: str) -> tuple[int, int]:
    """(file offset, type) of a parameter's value bytes -- a minimal record walk after
    C3D-FORMAT.md 3.1-3.4 for a well-formed Intel file (independent of c3dlazy)."""
    pos = (data[0] - 1) * 512 + 4
    gids: dict[int, str] = {}
    params = []
    while True:
        nlen = struct.unpack_from("b", data, pos)[0]
        gid = struct.unpack_from("b", data, pos + 1)[0]
        if nlen == 0:
            break
        n = abs(nlen)
        nm = data[pos + 2:pos + 2 + n].decode("latin-1").upper()
        off = struct.unpack_from("<h", data, pos + 2 + n)[0]
        body = pos + 4 + n
        if gid < 0:
            gids[-gid] = nm
        else:
            params.append((gid, nm, body))
        if off == 0:
            break
        pos = pos + 2 + n + off
    for gid, nm, body in params:
        if gids.get(gid) == group and nm == name:
            typ = struct.unpack_from("b", data, body)[0]
            nd = data[body + 1]
            return body + 2 + nd, typ
    raise KeyError(f"{group}:{name}")


def _big_file(rel: str, frames: int) -> tuple[bytes, int, int, int]:
    """The corpus file's header + parameters with its frames repeated up to ``frames``;
    header last frame and POINT:FRAMES patched. Returns (bytes, D, FB, original F)."""
    src = corpus_path(rel).read_bytes()
    with c3dlazy.open(src) as f:
        D, FB, F0, first = f.layout.data_offset, f.layout.frame_bytes, f.frame_count, \
            f.first_frame
    assert frames <= 32767
    body = src[D:D + F0 * FB]
    reps = -(-frames // F0)
    out = bytearray(src[:D]) + (body * reps)[:frames * FB]
    struct.pack_into("<H", out, 8, first + frames - 1)          # header word 5
    off, typ = _param_data_offset(bytes(out), "POINT", "FRAMES")
    assert typ == 2
    struct.pack_into("<h", out, off, frames)
    return bytes(out), D, FB, F0


class _RecordingFile(io.RawIOBase):
    """A seekable binary file object without a file descriptor (so c3dlazy reads it with
    seek + read) that records the (offset, length) of every read."""

    def __init__(self, data: bytes) -> None:
        self._b = io.BytesIO(data)
        self.reads: list[tuple[int, int]] = []

    def readable(self) -> bool:
        return True

    def seekable(self) -> bool:
        return True

    def fileno(self) -> int:
        raise io.UnsupportedOperation("no fileno")

    def seek(self, pos: int, whence: int = 0) -> int:
        return self._b.seek(pos, whence)

    def tell(self) -> int:
        return self._b.tell()

    def read(self, n: int = -1) -> bytes:
        pos = self._b.tell()
        data = self._b.read(n)
        self.reads.append((pos, len(data)))
        return data

    def readinto(self, b) -> int:
        data = self.read(len(b))
        b[:len(data)] = data
        return len(data)


class _RecordingBuffer(c3dlazy.source.BufferSource):
    """A zero-copy buffer source that records every ``view`` (the mapped-file access path)."""

    def __init__(self, data) -> None:
        super().__init__(data)
        self.reads: list[tuple[int, int]] = []

    def view(self, offset: int, n: int, what: str = "bytes"):
        self.reads.append((offset, n))
        return super().view(offset, n, what)


def _assert_reads_within(reads, lo: int, hi: int, exact: int | None = None) -> None:
    assert reads, "nothing was read"
    for off, n in reads:
        assert lo <= off and off + n <= hi, f"read {off}..{off + n} outside {lo}..{hi}"
    if exact is not None:
        assert sum(n for _, n in reads) == exact


@pytest.mark.parametrize("rel", ["c3d.org/sample_02/pc_int.c3d",   # Intel int, with analogs
                                 "c3d.org/sample_02/dec_real.c3d"])  # DEC real
def test_middle_range_reads_only_its_bytes(rel: str, monkeypatch) -> None:
    N = 30000
    big, D, FB, F0 = _big_file(rel, N)
    a, b = 12345, 12345 + 321
    with c3dlazy.open(big, mode="lenient") as whole:
        assert whole.frame_count == N
        ref_points = np.asarray(whole.points[a:b])
        ref_analogs = np.asarray(whole.analogs[a * whole.analog_samples_per_frame:
                                               b * whole.analog_samples_per_frame])
    # the repeated frames really are the corpus frames
    with c3dlazy.open(corpus_path(rel), mode="lenient") as small:
        np.testing.assert_array_equal(ref_points[:5], np.asarray(small.points[a % F0:a % F0 + 5]))

    # (1) seekable file object: positioned reads through FileSource
    fobj = _RecordingFile(big)
    with c3dlazy.open(fobj, mode="lenient") as f:
        assert f.frame_count == N and f.layout.data_offset == D and f.layout.frame_bytes == FB
        assert all(off + n <= D for off, n in fobj.reads), "open touched frame data"
        S = f.analog_samples_per_frame
        fobj.reads.clear()
        np.testing.assert_array_equal(np.asarray(f.points[a:b]), ref_points)
        _assert_reads_within(fobj.reads, D + a * FB, D + b * FB, exact=(b - a) * FB)
        for key, (lo, hi) in [(5000, (5000, 5001)), (-1, (N - 1, N)),
                              (slice(b - 1, a - 1, -7), (a, b)),
                              (slice(a, b, 50), (a, b))]:
            fobj.reads.clear()
            np.asarray(f.residuals[key])
            _assert_reads_within(fobj.reads, D + lo * FB, D + hi * FB)
        fobj.reads.clear()
        np.asarray(f.camera_masks[[a + 3, b - 1, a]])
        _assert_reads_within(fobj.reads, D + a * FB, D + b * FB)
        # analogs: the calibration looks at the first frames once (7.2 heuristics); after
        # that a sample range reads only its frames
        f.calibration  # noqa: B018
        fobj.reads.clear()
        np.testing.assert_array_equal(np.asarray(f.analogs[a * S:b * S]), ref_analogs)
        _assert_reads_within(fobj.reads, D + a * FB, D + b * FB, exact=(b - a) * FB)

    # (2) zero-copy buffer source (the access path of mapped files)
    made: list[_RecordingBuffer] = []

    def fake_make_source(source, backend=None, **kw):
        src = _RecordingBuffer(source)
        made.append(src)
        return src, True

    monkeypatch.setattr(c3dlazy.file, "make_source", fake_make_source)
    with c3dlazy.open(big, mode="lenient") as f:
        src = made[-1]
        src.reads.clear()
        np.testing.assert_array_equal(np.asarray(f.points[a:b]), ref_points)
        _assert_reads_within(src.reads, D + a * FB, D + b * FB, exact=(b - a) * FB)
        src.reads.clear()
        np.asarray(f.points[a:b, 3:5, 1])
        _assert_reads_within(src.reads, D + a * FB, D + b * FB)


# --------------------------------------------------------------------------- memory
def _load_bench():
    import importlib.util
    p = Path(__file__).resolve().parent.parent / "benchmarks" / "bench_stream_memory.py"
    spec = importlib.util.spec_from_file_location("bench_stream_memory", p)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _peak_rss_mb(bench, path: str, kind: str, F: int) -> float:
    D = os.path.getsize(path) - F * bench.FB
    return bench.run_child(path, kind, 1024, D, F)["maxrss_mb"]


@pytest.fixture(scope="module")
def big_generated_file(tmp_path_factory):
    bench = _load_bench()
    path = str(tmp_path_factory.mktemp("big") / "big.c3d")
    F = bench.build(path, 320)
    yield bench, path, F
    os.remove(path)


def test_iter_chunks_pread_memory_is_bounded(big_generated_file) -> None:
    """Positioned reads: peak RSS stays near the idle interpreter, whatever the file size."""
    bench, path, F = big_generated_file
    idle = bench.idle_rss_mb()
    assert _peak_rss_mb(bench, path, "pread", F) < idle + 96


def test_iter_chunks_mmap_memory_is_bounded(big_generated_file) -> None:
    bench, path, F = big_generated_file
    # measured against the bounded pread run of the same file, same session
    pread = _peak_rss_mb(bench, path, "pread", F)
    mapped = _peak_rss_mb(bench, path, "mmap", F)
    assert mapped < pread + 64, f"mmap peak {mapped:.0f} MiB vs pread {pread:.0f} MiB"
