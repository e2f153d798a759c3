"""Byte sources (paths, buffers, file objects, streams) and lazy opening.

Issue 2 "Must show" 4 (opening reads only the header and the parameter section) and 5 (every
source kind gives the same header and parameters; a mapped file that shrinks raises
TruncatedError instead of SIGBUS)."""

from __future__ import annotations

import array
import contextlib
import io
import os
import shutil
import threading
from pathlib import Path

import numpy as np
import pytest
from conftest import (
    BLOCK,
    build_c3d,
    char_data,
    corpus_path,
    group_record,
    int_param,
    param_record,
    real_param,
    requires_corpus,
)

import c3dlazy
from c3dlazy.source import BufferSource, FileSource, MmapSource, StreamSource, make_source

SAMPLES = ["c3d.org/sample_01/Eb015pi.c3d", "c3d.org/sample_02/sgi_int.c3d",
           "c3d.org/sample_01/Eb015vr.c3d", "c3d.org/sample_33/bigparlove.c3d",
           "c3d.org/sample_20/phasespace_sample.c3d"]


def snapshot(f: c3dlazy.C3DFile) -> tuple:
    """Everything open() exposes about header and parameters, as comparable plain values."""
    params = {}
    for k, p in f.parameters.items():
        v = p.value
        if p.type_code != -1:
            v = np.asarray(v).tobytes()
        params[k] = (p.type_code, p.dims, v, p.description, p.locked, p.offset)
    groups = {k: (g.name, tuple(g.ids), g.description, g.locked) for k, g in f.groups.items()}
    return (f.header, f.processor, groups, params, f.point_count, f.analog_channel_count,
            f.analog_samples_per_frame, f.point_rate, f.analog_rate, f.point_labels,
            f.analog_labels)


# --------------------------------------------------------------------------- wrappers
class RecordingFile(io.RawIOBase):
    """A seekable binary file object that records every byte range read; no fileno()."""

    def __init__(self, data: bytes, seekable: bool = True) -> None:
        self._data = data
        self._pos = 0
        self._seekable = seekable
        self.reads: list[tuple[int, int]] = []

    def readable(self) -> bool:
        return True

    def seekable(self) -> bool:
        return self._seekable

    def fileno(self) -> int:
        raise io.UnsupportedOperation("no file descriptor")

    def seek(self, offset: int, whence: int = io.SEEK_SET) -> int:
        if not self._seekable:
            raise io.UnsupportedOperation("not seekable")
        base = {io.SEEK_SET: 0, io.SEEK_CUR: self._pos, io.SEEK_END: len(self._data)}[whence]
        self._pos = base + offset
        return self._pos

    def tell(self) -> int:
        if not self._seekable:
            raise io.UnsupportedOperation("not seekable")
        return self._pos

    def readinto(self, b) -> int:
        chunk = self._data[self._pos:self._pos + len(b)]
        b[:len(chunk)] = chunk
        if chunk:
            self.reads.append((self._pos, len(chunk)))
        self._pos += len(chunk)
        return len(chunk)

    @property
    def furthest(self) -> int:
        return max((o + n for o, n in self.reads), default=0)


def big_file(frames: int = 20000, points: int = 50) -> tuple[bytes, int]:
    """A float file whose data section (frames x points x 16 bytes) dwarfs its parameters."""
    recs = [group_record("POINT", 1, "points"), int_param("USED", 1, points),
            real_param("SCALE", 1, -1.0), real_param("RATE", 1, 100.0),
            int_param("FRAMES", 1, frames),
            param_record("LABELS", 1, -1, (4, points),
                         char_data([f"M{i}" for i in range(points)], 4)),
            group_record("ANALOG", 2), int_param("USED", 2, 0)]
    frame = np.arange(points * 4, dtype="<f4").tobytes()
    data = build_c3d(recs, points=points, last=frames, scale=-1.0, rate=100.0,
                     data=frame * frames)
    data_offset = (data[16] | data[17] << 8) * BLOCK - BLOCK
    return data, data_offset


# --------------------------------------------------------------------------- 4. laziness
@pytest.mark.parametrize("mode", ["strict", "lenient"])
def test_open_reads_only_header_and_parameters(mode: str) -> None:
    data, data_offset = big_file()
    assert len(data) - data_offset == 20000 * 50 * 16
    rec = RecordingFile(data)
    with c3dlazy.open(rec, mode=mode) as f:
        assert f.point_count == 50 and f.frame_count == 20000
        assert f.point_labels[-1] == "M49" and f["POINT:RATE"] == 100.0
        assert rec.reads, "the file object was used"
        assert rec.furthest <= data_offset, f"open() read up to byte {rec.furthest}"
        # the distinct bytes read are the header and the parameter section only
        touched = set()
        for o, n in rec.reads:
            touched.update(range(o, o + n))
        assert len(touched) <= data_offset


@requires_corpus
def test_open_of_a_corpus_file_reads_no_frames(tmp_path: Path) -> None:
    path = corpus_path("c3d.org/sample_17/128analogchannels.c3d")   # 4038 frames, 128 channels
    data = path.read_bytes()
    data_offset = ((data[17] << 8 | data[16]) - 1) * BLOCK
    rec = RecordingFile(data)
    with c3dlazy.open(rec, mode="lenient") as f:
        assert f.analog_channel_count == 128 and len(f.parameters) > 50
        _ = [p.value for p in f.parameters.values()]
        assert rec.furthest <= data_offset


@pytest.mark.parametrize("kind", ["buffer", "mmap", "pread"])
def test_open_byte_counter_stays_below_the_data(kind: str, tmp_path: Path) -> None:
    # the same check through the sources' own byte counters (bytes handed out by read/view)
    data, data_offset = big_file()
    path = tmp_path / "big.c3d"
    path.write_bytes(data)
    source = {"buffer": data, "mmap": path, "pread": path}[kind]
    kw = {"backend": "pread"} if kind == "pread" else {}
    with c3dlazy.open(source, mode="strict", **kw) as f:
        assert f._source.kind == kind
        _ = (f.point_labels, [p.value for p in f.parameters.values()])
        # block 1 is read twice (word 1 first, 1.3), so allow one extra header; the data
        # section is 16 MB, three orders of magnitude more
        assert 0 < f._source.bytes_read <= data_offset + BLOCK + 2
        before = f._source.bytes_read
        assert f.points[5:7].shape == (2, 50, 3)   # reading frames is what touches the data
        assert f._source.bytes_read > before


# --------------------------------------------------------------------------- 5. every source
@requires_corpus
@pytest.mark.parametrize("rel", SAMPLES)
def test_every_source_kind_gives_the_same_result(rel: str, tmp_path: Path) -> None:
    path = corpus_path(rel)
    data = path.read_bytes()
    with c3dlazy.open(path, mode="lenient") as f:
        assert f._source.kind == "mmap"
        ref = snapshot(f)

    def check(source, **kw) -> None:
        with c3dlazy.open(source, mode="lenient", **kw) as g:
            assert snapshot(g) == ref

    check(str(path))
    check(data)
    check(bytearray(data))
    check(memoryview(data))
    check(memoryview(bytearray(data)))
    check(path, backend="pread")
    check(path, backend="stream")
    with open(path, "rb") as fh:               # seekable file object (fileno -> pread)
        check(fh)
        assert not fh.closed                   # the caller owns it
    check(RecordingFile(data))                 # seekable, no fileno (seek + read)
    check(io.BytesIO(data))
    check(RecordingFile(data, seekable=False))   # non-seekable -> stream
    # a non-ASCII path name (written to tmp, the corpus is never copied into the repo)
    odd = tmp_path / "über ñ.c3d"
    shutil.copyfile(path, odd)
    check(odd)
    check(str(odd), backend="pread")


@requires_corpus
def test_pipe_stream(tmp_path: Path) -> None:
    path = corpus_path("c3d.org/sample_01/Eb015pr.c3d")     # 150 KB: more than a pipe buffer
    data = path.read_bytes()
    with c3dlazy.open(path, mode="strict") as f:
        ref = snapshot(f)
    r, w = os.pipe()

    def feed() -> None:
        with os.fdopen(w, "wb") as out, contextlib.suppress(BrokenPipeError):
            out.write(data)

    t = threading.Thread(target=feed, daemon=True)
    t.start()
    with os.fdopen(r, "rb") as pipe:
        assert not pipe.seekable()
        with c3dlazy.open(pipe, mode="strict") as f:
            assert f._source.kind == "stream"
            assert snapshot(f) == ref
            pipe.read()      # drain, so the writer can finish
    t.join(5)


def test_memoryview_of_other_formats_is_cast_to_bytes() -> None:
    data, _ = big_file(frames=10, points=2)
    words = array.array("H")
    words.frombytes(data)
    with c3dlazy.open(memoryview(words), mode="strict") as f:
        assert f.point_count == 2 and f.frame_count == 10


def test_make_source_rejects_other_types_and_backends() -> None:
    with pytest.raises(TypeError):
        make_source(12345)
    with pytest.raises(ValueError):
        make_source(b"", backend="nope")


def test_missing_path() -> None:
    with pytest.raises(FileNotFoundError):
        c3dlazy.open("/nonexistent/über.c3d")


# --------------------------------------------------------------------------- bounds
@pytest.mark.parametrize("offset,n", [(-1, 2), (0, -1), (90, 11), (101, 0), (2 ** 62, 1)])
def test_buffer_source_bounds(offset: int, n: int) -> None:
    src = BufferSource(bytes(100))
    with pytest.raises(c3dlazy.TruncatedError):
        src.read(offset, n)
    assert src.read(90, 10) == bytes(10)


def test_stream_source_is_forward_only() -> None:
    src = StreamSource(io.BytesIO(bytes(range(256)) * 4))
    assert src.read(10, 4) == bytes([10, 11, 12, 13])
    src.release_before(100)
    with pytest.raises(c3dlazy.C3DError) as info:
        src.read(50, 4)
    assert info.value.code == "STREAM_BACKWARDS"
    with pytest.raises(c3dlazy.TruncatedError):
        src.read(1020, 10)
    assert src.size == 1024


def test_stream_buffer_limit() -> None:
    data, _ = big_file(frames=100, points=2)
    with pytest.raises(c3dlazy.LimitExceededError):
        c3dlazy.open(RecordingFile(data, seekable=False), mode="lenient",
                     limits=c3dlazy.Limits(max_stream_header_bytes=600))


# --------------------------------------------------------------------------- shrinking files
@requires_corpus
@pytest.mark.parametrize("cls", [MmapSource, FileSource])
def test_truncated_after_open_raises_truncated_error(cls, tmp_path: Path) -> None:
    path = tmp_path / "shrinks.c3d"
    shutil.copyfile(corpus_path("c3d.org/sample_01/Eb015pi.c3d"), path)
    size = path.stat().st_size
    src = cls(path)
    try:
        assert src.size == size
        assert len(src.read(size - 4096, 4096)) == 4096
        os.truncate(path, 3 * BLOCK)
        # beyond the new size: TruncatedError, not SIGBUS
        with pytest.raises(c3dlazy.TruncatedError):
            src.read(size - 4096, 4096)
        with pytest.raises(c3dlazy.TruncatedError):
            src.view(3 * BLOCK, 1)
        assert src.read(0, 2)[1] == 0x50        # what still exists is readable
    finally:
        src.close()


@requires_corpus
def test_open_file_truncated_then_read_frames(tmp_path: Path) -> None:
    path = tmp_path / "shrinks.c3d"
    shutil.copyfile(corpus_path("c3d.org/sample_01/Eb015pr.c3d"), path)
    with c3dlazy.open(path, mode="strict") as f:
        meta = snapshot(f)
        os.truncate(path, 11 * BLOCK)
        with pytest.raises(c3dlazy.TruncatedError):
            f._source.read(20 * BLOCK, 16)
        assert snapshot(f) == meta      # metadata was read at open and stays valid


@requires_corpus
def test_open_reads_parameters_without_mapping_and_maps_on_first_data_access(
        tmp_path: Path) -> None:
    path = tmp_path / "lazy.c3d"
    shutil.copyfile(corpus_path("c3d.org/sample_01/Eb015pr.c3d"), path)
    with c3dlazy.open(path, mode="strict") as f:
        assert f._source._mm is None                    # header and parameters: pread
        assert f["POINT:USED"] == f.point_count > 0
        assert f._source._mm is None
        first = f.points[:2]
        assert f._source._mm is not None                # frames: the mapping
        assert np.array_equal(first, f.points[:2], equal_nan=True)


@requires_corpus
def test_file_shrunk_before_its_first_mapping(tmp_path: Path) -> None:
    """The mapping is made after the file shrank: TruncatedError (never SIGBUS), for the
    frames that are gone; the metadata read at open stays."""
    path = tmp_path / "shrinks.c3d"
    shutil.copyfile(corpus_path("c3d.org/sample_01/Eb015pr.c3d"), path)
    with c3dlazy.open(path, mode="strict") as f:
        meta = snapshot(f)
        last = f.frame_count - 1
        first = f.layout.frame_offset(0) + f.layout.frame_bytes
        os.truncate(path, first)                # frame 0 stays, the rest is gone
        with pytest.raises(c3dlazy.TruncatedError):
            f.points[last]
        with pytest.raises(c3dlazy.TruncatedError):
            f._source.read(first, 16)
        assert f.points[0].shape == (f.point_count, 3)  # mapped over what is left
        with pytest.raises(c3dlazy.TruncatedError):
            f.points[1]
        assert snapshot(f) == meta


class ShortReads(RecordingFile):
    """A raw file object that returns at most 7 bytes per read (legal for raw I/O)."""

    def readinto(self, b) -> int:
        return super().readinto(memoryview(b)[:7])


def test_file_object_with_short_reads() -> None:
    # RawIOBase.read may return fewer bytes than asked before the end of the file
    data, _ = big_file(frames=10, points=2)
    with c3dlazy.open(ShortReads(data), mode="strict") as f:
        assert f.point_count == 2 and f["POINT:RATE"] == 100.0
        assert f.points[9:10].shape == (1, 2, 3)


def test_stream_backend_closes_the_file_it_opened(tmp_path: Path) -> None:
    path = tmp_path / "s.c3d"
    path.write_bytes(big_file(frames=10, points=2)[0])
    f = c3dlazy.open(path, backend="stream")
    stream = f._source._stream
    f.close()
    assert stream.closed
    # ... but never a stream the caller passed in
    with open(path, "rb") as fh:
        c3dlazy.open(fh, backend="stream").close()
        assert not fh.closed


def test_empty_file_path(tmp_path: Path) -> None:
    path = tmp_path / "empty.c3d"
    path.write_bytes(b"")
    for backend in (None, "pread", "stream"):
        with pytest.raises(c3dlazy.C3DError) as info:
            c3dlazy.open(path, backend=backend)
        assert info.value.code == "FILE_TOO_SMALL"
