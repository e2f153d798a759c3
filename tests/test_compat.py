"""Files written by c3dlazy are read correctly by ezc3d and by py-c3d (``c3d``).

Install with ``pip install ezc3d c3d`` (the ``compat`` extra). ezc3d does not
support MIPS files, so MIPS is checked with py-c3d only.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from c3dlazy.writer import write

P, F, A, S = 4, 15, 3, 4
LABELS = ["LASI", "RASI", "LPSI", "RPSI"]
ALABELS = ["FX", "FY", "FZ"]


def _data(storage: str, seed: int = 0):
    rng = np.random.default_rng(seed)
    if storage == "int":
        pts = np.round(rng.uniform(-2000, 2000, (F, P, 3)), 1)
        an = rng.integers(-2000, 2000, (F * S, A)).astype(np.float64)
    else:
        pts = rng.normal(0, 500, (F, P, 3)).astype(np.float32).astype(np.float64)
        an = rng.normal(0, 3, (F * S, A)).astype(np.float32).astype(np.float64)
    pts[3, 1] = np.nan
    pts[7, 2] = np.nan
    return pts, an


def _write(tmp_path, processor: str, storage: str):
    pts, an = _data(storage)
    path = tmp_path / f"{processor}_{storage}.c3d"
    write(path, pts, analogs=an, point_labels=LABELS, analog_labels=ALABELS, point_rate=100.0,
          storage=storage, scale=0.1 if storage == "int" else None, processor=processor,
          events=[("RHS", 0.05, True)])
    return path, pts, an


def _tol(storage: str) -> float:
    return 0.05 + 1e-4 if storage == "int" else 0.0


@pytest.mark.parametrize("processor", ["intel", "dec"])
@pytest.mark.parametrize("storage", ["float", "int"])
def test_ezc3d_reads_c3dlazy_files(tmp_path, processor, storage):
    ezc3d = pytest.importorskip("ezc3d", reason="ezc3d not installed (pip install ezc3d)")
    path, pts, an = _write(tmp_path, processor, storage)
    c = ezc3d.c3d(str(path))
    params = c["parameters"]
    assert params["POINT"]["USED"]["value"][0] == P
    assert params["POINT"]["FRAMES"]["value"][0] == F
    assert list(params["POINT"]["LABELS"]["value"]) == LABELS
    assert list(params["ANALOG"]["LABELS"]["value"]) == ALABELS
    assert params["POINT"]["RATE"]["value"][0] == 100.0
    got = c["data"]["points"]                       # (4, P, F), row 3 = 1
    assert got.shape == (4, P, F)
    xyz = np.transpose(got[:3], (2, 1, 0))          # (F, P, 3)
    invalid = np.isnan(pts).any(axis=2)
    assert np.isnan(xyz[invalid]).all()
    err = np.abs(xyz[~invalid] - pts[~invalid]).max()
    assert err <= _tol(storage), err
    ana = c["data"]["analogs"]                      # (1, A, F*S)
    assert ana.shape == (1, A, F * S)
    assert np.array_equal(ana[0].T, an)
    assert c["header"]["points"]["first_frame"] == 0   # ezc3d is 0-based
    assert c["header"]["points"]["last_frame"] == F - 1


@pytest.mark.parametrize("processor", ["intel", "dec", "mips"])
@pytest.mark.parametrize("storage", ["float", "int"])
def test_py_c3d_reads_c3dlazy_files(tmp_path, processor, storage):
    c3d = pytest.importorskip("c3d", reason="py-c3d not installed (pip install c3d)")
    path, pts, an = _write(tmp_path, processor, storage)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        with open(path, "rb") as fh:
            r = c3d.Reader(fh)
            assert r.point_used == P
            assert r.analog_used == A
            assert r.frame_count == F
            assert [s.strip() for s in r.point_labels] == LABELS
            assert [s.strip() for s in r.analog_labels] == ALABELS
            assert r.point_rate == 100.0
            assert r.analog_rate == 400.0
            frames = list(r.read_frames())
    assert len(frames) == F
    xyz = np.array([fr[1] for fr in frames])        # (F, P, 5): x y z residual cameras
    ana = np.concatenate([fr[2].T for fr in frames])   # (A, S) per frame
    invalid = np.isnan(pts).any(axis=2)
    assert np.array_equal(xyz[:, :, 3] < 0, invalid)
    err = np.abs(xyz[:, :, :3][~invalid] - pts[~invalid]).max()
    assert err <= _tol(storage), err
    assert np.array_equal(ana, an)
