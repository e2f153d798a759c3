"""Block padding is never a frame (C3D-FORMAT.md 6.3 last paragraph, 5.6; issue 9 item 2).

Files are built with the independent byte builder (fuzz/rawc3d.py): integer storage, one
point plus ``k`` analog channels (one sample) so a frame is ``(4 + k) * 2`` bytes, and
frame ``i`` stores X = ``i % 30000 + 1`` so no real frame is all zero. The data are
padded with zeros to the next 512-byte block; when they already end on a block boundary
a whole zero block is appended, as ezc3d 1.7 does (6.3). ezc3d's long-capture encoding:
``POINT:FRAMES`` = -1, header frames 1..65535, no 32-bit source.

With minimal padding, 65535 frames leave exactly ``fb % 512`` bytes of padding, so at
65535 frames the padding is equal to (fb < 512) or smaller than (fb > 512) a frame; the
"frame smaller than the padding" case occurs at 65536 (whole extra block) and 70000.
"""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np
import pytest

import c3dlazy
from c3dlazy.layout import padding_frames
from c3dlazy.sample import SAMPLE_PATH
from tests.conftest import BLOCK, build_c3d, group_record, int_param, real_param

FRAME_BYTES = (8, 16, 24, 512, 600)
COUNTS = (65535, 65536, 70000)


def _frames(n: int, fb: int) -> bytes:
    words = np.ones((n, fb // 2), dtype="<i2")
    words[:, 0] = np.arange(n) % 30000 + 1      # X
    words[:, 3] = 0                              # W4 = 0: valid
    return words.tobytes()


def _padded(data: bytes, extra_block_if_aligned: bool = True) -> bytes:
    pad = -len(data) % BLOCK
    if pad == 0 and extra_block_if_aligned:
        pad = BLOCK
    return data + bytes(pad)


def _file(n: int, fb: int, *, frames_param: int | None = -1, last: int = 65535,
          data: bytes | None = None) -> bytes:
    k = fb // 2 - 4
    recs = [group_record("POINT", 1), int_param("USED", 1, 1), real_param("SCALE", 1, 1.0),
            real_param("RATE", 1, 100.0)]
    if frames_param is not None:
        recs.append(int_param("FRAMES", 1, frames_param))
    recs += [group_record("ANALOG", 2), int_param("USED", 2, k), real_param("RATE", 2, 100.0)]
    body = _padded(_frames(n, fb)) if data is None else data
    return build_c3d(recs, data=body, points=1, analog=k, samples=1 if k else 0, first=1,
                     last=last, scale=1.0, rate=100.0)


def _data_offset(raw: bytes) -> int:
    return (int.from_bytes(raw[16:18], "little") - 1) * BLOCK


def _expected_padding_frames(raw: bytes, n: int, fb: int) -> int:
    """Whole frames the zero padding after ``n`` real frames holds (computed from the bytes)."""
    return (len(raw) - _data_offset(raw) - n * fb) // fb


def _open_all(raw: bytes, tmp_path: Path, mode: str = "lenient"):
    path = tmp_path / "f.c3d"
    path.write_bytes(raw)
    yield "bytes", c3dlazy.open(raw, mode=mode)
    yield "mmap", c3dlazy.open(path, mode=mode)
    yield "pread", c3dlazy.open(path, mode=mode, backend="pread")
    yield "file object", c3dlazy.open(io.BytesIO(raw), mode=mode)


def _cases():
    for n in COUNTS:
        for fb in FRAME_BYTES:
            yield pytest.param(n, fb, id=f"{n}-fb{fb}")


@pytest.mark.parametrize("n,fb", list(_cases()))
def test_saturated_count_excludes_padding(n: int, fb: int, tmp_path: Path) -> None:
    raw = _file(n, fb)
    pad_frames = _expected_padding_frames(raw, n, fb)
    for backend, f in _open_all(raw, tmp_path):
        with f:
            codes = [d.code for d in f.diagnostics]
            assert f.frame_count == n, (backend, pad_frames, codes)
            assert f.points[n - 1, 0, 0] == float((n - 1) % 30000 + 1)
            assert ("BLOCK_PADDING" in codes) == (pad_frames > 0), (backend, codes)
            if pad_frames:
                d = next(d for d in f.diagnostics if d.code == "BLOCK_PADDING")
                assert d.severity is c3dlazy.Severity.INFO
                assert d.raw == n + pad_frames and d.chosen == n
                assert "6.3" in d.message
                assert f.interpretation["padding_frames"] == pad_frames
    # strict mode follows the same rule (it is not a recovery)
    with c3dlazy.open(raw, mode="strict") as f:
        assert f.frame_count == n


def test_the_matrix_covers_smaller_equal_and_larger_frames() -> None:
    seen: dict[int, set[str]] = {n: set() for n in COUNTS}
    for n in COUNTS:
        for fb in FRAME_BYTES:
            raw = _file(n, fb)
            pad = len(raw) - _data_offset(raw) - n * fb
            seen[n].add("smaller" if fb < pad else "equal" if fb == pad else "larger")
    assert seen[65535] == {"equal", "larger"}
    assert seen[65536] == {"smaller", "equal", "larger"}
    assert seen[70000] >= {"smaller", "larger"}


def test_issue_example_65535_frames_of_32_bytes(tmp_path: Path) -> None:
    # the issue's report: 65535 frames of 32 bytes read as 65536 frames
    raw = _file(65535, 32)
    for _backend, f in _open_all(raw, tmp_path):
        with f:
            assert f.frame_count == 65535
            assert f.points.shape == (65535, 1, 3)


def test_no_stated_count_excludes_padding(tmp_path: Path) -> None:
    # no POINT:FRAMES and no header range: the size is the only source
    n, fb = 70000, 16
    raw = _file(n, fb, frames_param=None, last=0)
    for backend, f in _open_all(raw, tmp_path):
        with f:
            assert f.frame_count == n, backend
            assert "BLOCK_PADDING" in [d.code for d in f.diagnostics]
            assert f.interpretation["frame_count_source"] == "file size"


def test_lenient_truncation_excludes_padding(tmp_path: Path) -> None:
    # POINT:FRAMES (real) declares more frames than present: lenient keeps what is there
    n, fb = 1000, 16
    k = fb // 2 - 4
    recs = [group_record("POINT", 1), int_param("USED", 1, 1), real_param("SCALE", 1, 1.0),
            real_param("RATE", 1, 100.0), real_param("FRAMES", 1, 1100.0),
            group_record("ANALOG", 2), int_param("USED", 2, k), real_param("RATE", 2, 100.0)]
    raw = build_c3d(recs, data=_padded(_frames(n, fb)), points=1, analog=k, samples=1,
                    first=1, last=1100, scale=1.0)
    assert _expected_padding_frames(raw, n, fb) > 0
    for backend, f in _open_all(raw, tmp_path):
        with f:
            codes = [d.code for d in f.diagnostics]
            assert f.frame_count == n, backend
            assert "TRUNCATED" in codes and "BLOCK_PADDING" in codes
    with pytest.raises(c3dlazy.TruncatedError):
        c3dlazy.open(raw, mode="strict")


def test_stated_count_is_never_changed_by_padding() -> None:
    # POINT:FRAMES states 65535 exactly (real type): the zero frame room after it stays unused
    n, fb = 65535, 16
    k = fb // 2 - 4
    recs = [group_record("POINT", 1), int_param("USED", 1, 1), real_param("SCALE", 1, 1.0),
            real_param("FRAMES", 1, float(n)), group_record("ANALOG", 2),
            int_param("USED", 2, k)]
    raw = build_c3d(recs, data=_padded(_frames(n, fb)), points=1, analog=k, samples=1,
                    first=1, last=65535, scale=1.0)
    with c3dlazy.open(raw, mode="lenient") as f:
        assert f.frame_count == n
        assert "BLOCK_PADDING" not in [d.code for d in f.diagnostics]
    # and a stated count that includes an all-zero last frame in the final block keeps it
    data = bytearray(_frames(n, fb))
    data[-fb:] = bytes(fb)
    recs[4] = real_param("FRAMES", 1, float(n))
    raw = build_c3d(recs, data=_padded(bytes(data)), points=1, analog=k, samples=1,
                    first=1, last=65535, scale=1.0)
    with c3dlazy.open(raw, mode="lenient") as f:
        assert f.frame_count == n
        assert f.points[n - 1, 0].tolist() == [0.0, 0.0, 0.0]


def test_real_zero_last_frame_outside_the_padding_stays_a_frame(tmp_path: Path) -> None:
    # 24-byte frames: the all-zero last real frame straddles the start of the final block
    # (it is not wholly inside it), so it is a frame; only the zero frames after it that lie
    # wholly inside the final block are padding.
    fb = 24
    # choose n so that the last real frame starts before and ends after a block boundary
    n = next(m for m in range(70000, 70100)
             if (m - 1) * fb % BLOCK > BLOCK - fb and -(m * fb) % BLOCK >= fb)
    data = bytearray(_frames(n, fb))
    data[-fb:] = bytes(fb)
    raw = _file(n, fb, data=_padded(bytes(data)))
    pad_frames = _expected_padding_frames(raw, n, fb)
    assert pad_frames >= 1
    last_start = _data_offset(raw) + (n - 1) * fb
    assert last_start < len(raw) - BLOCK < last_start + fb       # straddles the final block
    for backend, f in _open_all(raw, tmp_path):
        with f:
            assert f.frame_count == n, backend
            assert f.points[n - 1, 0].tolist() == [0.0, 0.0, 0.0]
            assert f.points[n - 2, 0, 0] == float((n - 2) % 30000 + 1)


def test_unpadded_file_keeps_a_zero_last_frame(tmp_path: Path) -> None:
    # the file is not block-padded (size % 512 != 0): nothing is padding
    n, fb = 70000, 16
    data = bytearray(_frames(n, fb))
    data[-2 * fb:] = bytes(2 * fb)
    raw = _file(n, fb, data=bytes(data))
    assert len(raw) % BLOCK
    for backend, f in _open_all(raw, tmp_path):
        with f:
            assert f.frame_count == n, backend
            assert "BLOCK_PADDING" not in [d.code for d in f.diagnostics]


def test_nonzero_padding_is_a_frame_and_reported(tmp_path: Path) -> None:
    # the room after the last frame is not zero: a frame (the size rule), and reported
    n, fb = 70000, 16
    data = bytearray(_padded(_frames(n, fb)))
    pad = len(data) - n * fb
    data[-1] = 7                                  # last padding byte
    raw = _file(n, fb, data=bytes(data))
    for backend, f in _open_all(raw, tmp_path):
        with f:
            # the zero frames before the dirty one are not trailing: they are frames
            assert f.frame_count == n + pad // fb, backend
            assert "BLOCK_PADDING" not in [d.code for d in f.diagnostics]
    # a stated count with non-zero padding after it: TRAILING_BYTES names the dirty bytes
    recs_raw = _file(n, fb, frames_param=None, last=0, data=bytes(data))
    with c3dlazy.open(recs_raw, mode="lenient") as f:
        assert f.frame_count == n + pad // fb
    k = fb // 2 - 4
    recs = [group_record("POINT", 1), int_param("USED", 1, 1), real_param("SCALE", 1, 1.0),
            real_param("FRAMES", 1, float(n)), group_record("ANALOG", 2),
            int_param("USED", 2, k)]
    raw = build_c3d(recs, data=bytes(data), points=1, analog=k, samples=1, first=1,
                    last=65535, scale=1.0)
    with c3dlazy.open(raw, mode="lenient") as f:
        trailing = [d for d in f.diagnostics if d.code == "TRAILING_BYTES"]
        assert f.frame_count == n
        assert len(trailing) == 1 and "non-zero" in trailing[0].message
        assert trailing[0].raw == pad


def _stated(n: int, fb: int, data: bytes) -> bytes:
    k = fb // 2 - 4
    recs = [group_record("POINT", 1), int_param("USED", 1, 1), real_param("SCALE", 1, 1.0),
            int_param("FRAMES", 1, n), group_record("ANALOG", 2), int_param("USED", 2, k)]
    return build_c3d(recs, data=data, points=1, analog=k, samples=1, first=1, last=n,
                     scale=1.0)


def test_zero_padding_to_the_block_is_not_trailing_bytes() -> None:
    n, fb = 100, 24
    data = _padded(_frames(n, fb), extra_block_if_aligned=False)
    assert len(data) > n * fb
    with c3dlazy.open(_stated(n, fb, data), mode="lenient") as f:
        assert "TRAILING_BYTES" not in [d.code for d in f.diagnostics]


def test_bytes_beyond_the_block_padding_are_trailing_bytes() -> None:
    n, fb = 100, 24
    data = _padded(_frames(n, fb), extra_block_if_aligned=False) + bytes(BLOCK)
    beyond = BLOCK
    with c3dlazy.open(_stated(n, fb, data), mode="lenient") as f:
        trailing = [d for d in f.diagnostics if d.code == "TRAILING_BYTES"]
        assert [d.raw for d in trailing] == [beyond]


def test_sample_file_reports_no_trailing_bytes() -> None:
    with c3dlazy.open(SAMPLE_PATH) as f:
        assert "TRAILING_BYTES" not in [d.code for d in f.diagnostics]
        size = SAMPLE_PATH.stat().st_size
        assert size % BLOCK == 0 and size > f.layout.data_end      # it is block-padded


# -- the pure rule, as the stream side uses it ---------------------------------------

def test_padding_frames_pure_rule() -> None:
    # data at 1024, frames of 100 bytes; end 2048: final block [1536, 2048)
    frames = 10                                   # 1024 + 10*100 = 2024 <= 2048
    tail = bytearray(512)
    tail_start = 1536
    # frames 5..9 start at 1524, 1624, ... : frame 5 (1524) straddles, 6..9 inside
    assert padding_frames(bytes(tail), tail_start, frames, 100, 1024) == 4
    tail[1824 - tail_start + 3] = 1               # frame 8 not zero: only frame 9 is padding
    assert padding_frames(bytes(tail), tail_start, frames, 100, 1024) == 1
    tail[1924 - tail_start] = 1                   # frame 9 not zero: none
    assert padding_frames(bytes(tail), tail_start, frames, 100, 1024) == 0
    # an end that is not a block boundary: no padding at all
    assert padding_frames(bytes(510), 1537, frames, 100, 1024) == 0   # end 2047
    # a tail shorter than the final block only vouches for the frames it covers
    assert padding_frames(bytes(200), 1848, frames, 100, 1024) == 1
    assert padding_frames(b"", 2048, frames, 100, 1024) == 0
    assert padding_frames(bytes(512), 1536, 0, 100, 1024) == 0
