"""Reading a whole large capture needs no configuration (issue 9 item 6).

For sources of known size the default read cap is ``read_bytes_base`` plus
``READ_EXPANSION`` times the data bytes the file really holds; an explicit
``max_read_bytes`` is absolute. Nothing here materialises more than a few MB: the >1 GiB
case uses a sparse file and checks the cap against the array's ``nbytes``.
"""

from __future__ import annotations

import io
import os
from pathlib import Path

import numpy as np
import pytest

import c3dlazy
from c3dlazy.limits import READ_EXPANSION
from tests.conftest import BLOCK, build_c3d, group_record, int_param, real_param

GiB = 1024 ** 3
MiB = 1024 ** 2


def _float_points_file(n_frames: int, n_points: int, frames: bytes | None = None) -> bytes:
    """Header + parameters for float points; ``frames`` appended when given."""
    recs = [group_record("POINT", 1), int_param("USED", 1, n_points),
            real_param("SCALE", 1, -1.0), real_param("RATE", 1, 100.0),
            real_param("FRAMES", 1, float(n_frames))]
    return build_c3d(recs, data=frames or b"", points=n_points, first=1,
                     last=min(n_frames, 65535), scale=-1.0)


def test_policy_function() -> None:
    lim = c3dlazy.Limits()
    assert lim.max_read_bytes is None                      # auto by default
    assert lim.read_cap(None) == 1024 * MiB                # size unknown: the constant
    assert lim.read_cap(0) == 1024 * MiB
    assert lim.read_cap(2 * GiB) == 1024 * MiB + READ_EXPANSION * 2 * GiB
    assert c3dlazy.Limits(read_bytes_base=10).read_cap(5) == 10 + READ_EXPANSION * 5
    # explicit absolute caps apply whatever the file holds
    assert c3dlazy.Limits(max_read_bytes=123).read_cap(10 ** 12) == 123
    assert c3dlazy.Limits(max_read_bytes=0).read_cap(None) == 0
    with pytest.raises(ValueError):
        c3dlazy.Limits(max_read_bytes=-1)
    with pytest.raises(ValueError):
        c3dlazy.Limits(read_bytes_base=None)               # type: ignore[arg-type]


def test_sparse_capture_over_one_gib_is_readable_by_default(tmp_path: Path) -> None:
    # 1.5 GiB of (sparse, all-zero) float frames: the decoded points are 1.125 GiB, over the
    # old fixed cap of 1 GiB. Nothing is read here beyond two frames.
    n_points = 64
    fb = 16 * n_points
    n_frames = (3 * GiB // 2) // fb
    head = _float_points_file(n_frames, n_points)
    data_offset = -(-len(head) // BLOCK) * BLOCK
    path = tmp_path / "sparse.c3d"
    with open(path, "wb") as fh:
        fh.write(head)
        fh.truncate(data_offset + n_frames * fb)
    if os.stat(path).st_blocks * 512 > 64 * MiB:
        pytest.skip("the file system does not make sparse files")
    for backend in ("mmap", "pread"):
        with c3dlazy.open(path, backend=backend) as f:
            assert f.frame_count == n_frames
            assert f.points.nbytes > GiB                    # over the old default
            present = n_frames * fb
            assert f.read_cap == 1024 * MiB + READ_EXPANSION * present
            for arr in (f.points, f.residuals, f.camera_masks):
                assert arr.nbytes <= f.read_cap, arr
            assert f.point_times.shape[0] * 8 <= f.read_cap
            assert f.points[-2:].shape == (2, n_points, 3)
        # an explicit absolute cap still applies: refused before anything is allocated
        with c3dlazy.open(path, backend=backend,
                          limits=c3dlazy.Limits(max_read_bytes=GiB)) as f:
            assert f.read_cap == GiB
            with pytest.raises(c3dlazy.LimitExceededError) as e:
                f.points[:]
            assert e.value.code == "LIMIT_READ_BYTES"


def _real_file(n_frames: int, n_points: int) -> tuple[bytes, np.ndarray]:
    rng = np.random.default_rng(5)
    xyz = rng.normal(0, 500, (n_frames, n_points, 3)).astype("<f4")
    rec = np.zeros((n_frames, n_points, 4), "<f4")
    rec[..., :3] = xyz
    return _float_points_file(n_frames, n_points, rec.tobytes()), xyz


def test_whole_read_above_the_constant_works_by_default(tmp_path: Path) -> None:
    # a small constant (1 MiB) stands for the 1 GiB default: a 4.8 MB decoded read of a file
    # whose bytes are all present works with the auto cap, fails with the same absolute cap
    raw, xyz = _real_file(20000, 20)
    assert xyz.nbytes > 4 * MiB           # 4.8 MB
    path = tmp_path / "f.c3d"
    path.write_bytes(raw)
    auto = c3dlazy.Limits(read_bytes_base=MiB)
    fixed = c3dlazy.Limits(max_read_bytes=MiB)
    for src, kw in ((raw, {}), (path, {}), (path, {"backend": "pread"}),
                    (io.BytesIO(raw), {})):
        if isinstance(src, io.BytesIO):
            src.seek(0)
        with c3dlazy.open(src, limits=auto, **kw) as f:
            got = np.asarray(f.points)
            np.testing.assert_array_equal(got, xyz)
            assert len(f.read_raw_frames(0, f.frame_count)) == len(raw) - f.layout.data_offset
            assert f.frame_numbers.shape == (20000,)
        if isinstance(src, io.BytesIO):
            src.seek(0)
        with c3dlazy.open(src, limits=fixed, **kw) as f, \
                pytest.raises(c3dlazy.LimitExceededError):
            np.asarray(f.points)


def test_a_claim_beyond_the_bytes_present_is_still_refused() -> None:
    # the file claims 10**9 frames and holds 10: lenient exposes the 10 present, and the
    # cap stays the constant plus the bytes present (the claim buys nothing)
    recs_raw = _float_points_file(10 ** 9, 2, np.zeros((10, 2, 4), "<f4").tobytes())
    lim = c3dlazy.Limits(read_bytes_base=MiB)
    with c3dlazy.open(bytes(recs_raw), mode="lenient", limits=lim) as f:
        assert f.frame_count == 10
        assert f.read_cap == MiB + READ_EXPANSION * 10 * 32
    with pytest.raises(c3dlazy.TruncatedError):
        c3dlazy.open(bytes(recs_raw), mode="strict", limits=lim)


def test_stream_uses_the_constant() -> None:
    raw, _ = _real_file(10, 2)

    class Pipe(io.RawIOBase):
        def __init__(self, data: bytes) -> None:
            self._b = io.BytesIO(data)

        def readable(self) -> bool:
            return True

        def readinto(self, b) -> int:           # type: ignore[override]
            chunk = self._b.read(len(b))
            b[:len(chunk)] = chunk
            return len(chunk)

    with c3dlazy.open(Pipe(raw), limits=c3dlazy.Limits(read_bytes_base=12345)) as f:
        assert f.read_cap == 12345
