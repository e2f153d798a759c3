"""Captures whose every point is flagged invalid (C3D-FORMAT.md 5.4, 9.2 #29; issue 9 item 4).

Where the claim is made: ``ALL_POINTS_INVALID`` is a statement about *every* sample, so it
is decided only from a pass that saw every sample of every point: the first decode of all
frames and all points (``f.points[:]``, ``np.asarray(f.residuals)`` ...), an ``iter_chunks``
pass run to the end, or ``f.all_points_invalid()`` (a bounded pass over the data section,
on demand). Opening the file or reading a slice makes no claim.
"""

from __future__ import annotations

import io
import struct
from pathlib import Path

import numpy as np
import pytest

import c3dlazy
from tests.conftest import build_c3d, corpus_path, group_record, int_param, real_param

SAMPLE_16 = ("c3d.org/sample_16/basketball.c3d", "c3d.org/sample_16/giant.c3d",
             "c3d.org/sample_16/golf.c3d")


def _stored_xyz_w4(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """Coordinates and fourth words straight from the bytes (Intel float, points only)."""
    raw = path.read_bytes()
    assert raw[1] == 0x50
    points, = struct.unpack_from("<H", raw, 2)
    first, last = struct.unpack_from("<HH", raw, 6)
    data_start, = struct.unpack_from("<H", raw, 16)
    n = last - first + 1
    recs = np.frombuffer(raw, "<f4", count=n * points * 4,
                         offset=(data_start - 1) * 512).reshape(n, points, 4)
    return recs[..., :3], recs[..., 3]


def _codes(f) -> list[str]:
    return [d.code for d in f.diagnostics]


@pytest.mark.parametrize("rel", SAMPLE_16)
def test_sample_16_flag_reports_and_keep_returns_the_stored_coordinates(rel: str) -> None:
    path = corpus_path(rel)
    xyz, w4 = _stored_xyz_w4(path)
    assert (w4 == -1.0).all()                               # the premise (10.2)
    expected = np.where(np.abs(xyz) >= 1e9, np.nan, xyz).astype(np.float32)
    expected[np.isnan(expected).any(axis=-1)] = np.nan      # a point is missing as a whole

    for mode in ("strict", "lenient"):                      # the default follows the flag
        with c3dlazy.open(path, mode=mode) as f:
            assert "ALL_POINTS_INVALID" not in _codes(f)     # no claim at open
            assert np.isnan(f.points[:5]).all()
            assert "ALL_POINTS_INVALID" not in _codes(f)     # nor from a slice
            assert np.isnan(np.asarray(f.points)).all()
            d = [d for d in f.diagnostics if d.code == "ALL_POINTS_INVALID"]
            assert len(d) == 1 and d[0].chosen == "missing"
            assert f.interpretation["all_points_invalid"] is True

    with c3dlazy.open(path, mode="lenient", invalid_points="keep") as f:
        got = np.asarray(f.points)
        np.testing.assert_array_equal(got, expected)
        assert np.isnan(np.asarray(f.residuals)).all()      # residuals still follow the flag
        assert not np.asarray(f.camera_masks).any()
        assert [d.chosen for d in f.diagnostics if d.code == "ALL_POINTS_INVALID"] == ["kept"]
        # every decode path honours the option: slices, fancy indices, chunks
        np.testing.assert_array_equal(f.points[3:9, 2], expected[3:9, 2])
        np.testing.assert_array_equal(f.points[[0, -1]], expected[[0, -1]])
        chunks = np.concatenate([c.points for c in f.iter_chunks(frames=7)])
        np.testing.assert_array_equal(chunks, expected)


def test_giant_sentinel_stays_missing() -> None:
    path = corpus_path("c3d.org/sample_16/giant.c3d")
    xyz, _ = _stored_xyz_w4(path)
    sentinel = (np.abs(xyz) >= 1e9).any(axis=-1)
    assert sentinel.sum() == 1806                            # C3D-FORMAT.md 5.4
    with c3dlazy.open(path, mode="lenient", invalid_points="keep") as f:
        got = np.asarray(f.points)
        assert (np.isnan(got).all(axis=-1) == sentinel).all()


@pytest.mark.parametrize("rel", SAMPLE_16)
def test_iter_chunks_to_the_end_and_the_explicit_pass_report(rel: str) -> None:
    path = corpus_path(rel)
    with c3dlazy.open(path, mode="lenient") as f:
        for _ in f.iter_chunks(frames=10):
            pass
        assert "ALL_POINTS_INVALID" in _codes(f)
    with c3dlazy.open(path, mode="lenient") as f:
        assert f.all_points_invalid() is True
        assert _codes(f).count("ALL_POINTS_INVALID") == 1
        np.asarray(f.points)
        assert _codes(f).count("ALL_POINTS_INVALID") == 1   # once


def test_other_corpus_files_make_no_claim() -> None:
    for rel in ("c3d.org/sample_07/16bitanalog.c3d",         # all flagged, coordinates 0
                "c3d.org/sample_01/Eb015pr.c3d"):             # ordinary
        with c3dlazy.open(corpus_path(rel), mode="lenient") as f:
            assert f.all_points_invalid() is False
            np.asarray(f.points)
            assert "ALL_POINTS_INVALID" not in _codes(f)


# -- generated files ------------------------------------------------------------------

def _file(xyz: np.ndarray, w4: np.ndarray) -> bytes:
    n, p = w4.shape
    rec = np.zeros((n, p, 4), "<f4")
    rec[..., :3] = xyz
    rec[..., 3] = w4
    recs = [group_record("POINT", 1), int_param("USED", 1, p), real_param("SCALE", 1, -1.0),
            real_param("RATE", 1, 100.0), int_param("FRAMES", 1, n)]
    return build_c3d(recs, data=rec.tobytes(), points=p, first=1, last=n, scale=-1.0)


def _walk(n: int = 300, p: int = 4) -> np.ndarray:
    t = np.arange(n, dtype=np.float32)[:, None, None]
    return (np.arange(p * 3, dtype=np.float32).reshape(1, p, 3) * 100 + t).astype(np.float32)


def test_generated_all_flagged_varying(tmp_path: Path) -> None:
    xyz = _walk()
    xyz[10, 1] = [2e9, 0, 0]                                  # a sentinel gap
    raw = _file(xyz, np.full(xyz.shape[:2], -1.0))
    path = tmp_path / "f.c3d"
    path.write_bytes(raw)
    expected = xyz.copy()
    expected[10, 1] = np.nan
    for src in (raw, path, io.BytesIO(raw)):
        with c3dlazy.open(src, mode="lenient", invalid_points="keep") as f:
            np.testing.assert_array_equal(np.asarray(f.points), expected)
            assert "ALL_POINTS_INVALID" in _codes(f)
        if isinstance(src, io.BytesIO):
            src.seek(0)
        with c3dlazy.open(src, mode="lenient") as f:
            assert np.isnan(np.asarray(f.points)).all()
            assert "ALL_POINTS_INVALID" in _codes(f)
        if isinstance(src, io.BytesIO):
            src.seek(0)


@pytest.mark.parametrize("case", ["one valid sample", "constant coordinates",
                                  "non-finite coordinate"])
def test_generated_no_claim(case: str) -> None:
    xyz = _walk()
    w4 = np.full(xyz.shape[:2], -1.0)
    if case == "one valid sample":
        w4[-1, -1] = 0.0                                      # the very last sample
    elif case == "constant coordinates":
        xyz[...] = 0.0
    else:
        xyz[-1, 0, 2] = np.nan
    with c3dlazy.open(_file(xyz, w4), mode="lenient") as f:
        assert f.all_points_invalid() is False
        np.asarray(f.points)
        for _ in f.iter_chunks(frames=64):
            pass
        assert "ALL_POINTS_INVALID" not in _codes(f)


def test_partial_iteration_makes_no_claim() -> None:
    xyz = _walk()
    with c3dlazy.open(_file(xyz, np.full(xyz.shape[:2], -1.0)), mode="lenient") as f:
        it = f.iter_chunks(frames=50)
        next(it)
        it.close()
        f.points[:299]
        f.points[:, :3]
        assert "ALL_POINTS_INVALID" not in _codes(f)
        assert "all_points_invalid" not in f.interpretation


def test_keep_leaves_valid_points_and_flagged_zero_points_as_stored() -> None:
    xyz = _walk()
    w4 = np.zeros(xyz.shape[:2])
    w4[5, 2] = -1.0
    with c3dlazy.open(_file(xyz, w4), mode="lenient", invalid_points="keep") as f:
        np.testing.assert_array_equal(np.asarray(f.points), xyz)
        assert np.isnan(f.residuals[5, 2])
    with c3dlazy.open(_file(xyz, w4), mode="lenient") as f:
        assert np.isnan(f.points[5, 2]).all()


def test_integer_file_keep() -> None:
    n, p = 50, 2
    rec = np.zeros((n, p, 4), "<i2")
    rec[..., 0] = np.arange(n)[:, None] + 1
    rec[..., 1] = 7
    rec[..., 3] = -1
    recs = [group_record("POINT", 1), int_param("USED", 1, p), real_param("SCALE", 1, 0.5),
            int_param("FRAMES", 1, n)]
    raw = build_c3d(recs, data=rec.tobytes(), points=p, first=1, last=n, scale=0.5)
    with c3dlazy.open(raw, mode="lenient", invalid_points="keep") as f:
        got = np.asarray(f.points)
        np.testing.assert_array_equal(got, rec[..., :3].astype(np.float32) * 0.5)
        assert "ALL_POINTS_INVALID" in _codes(f)


def test_option_is_checked() -> None:
    raw = _file(_walk(10, 1), np.zeros((10, 1)))
    with pytest.raises(ValueError):
        c3dlazy.open(raw, mode="strict", invalid_points="keep")   # strict follows the flag
    with pytest.raises(ValueError):
        c3dlazy.open(raw, mode="lenient", invalid_points="ignore")
