"""Files written by c3dlazy are read correctly by ezc3d and by py-c3d (``c3d``).

Install with ``pip install ezc3d c3d`` (the ``compat`` extra). ezc3d does not
support MIPS files, so MIPS is checked with py-c3d only.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from c3dlazy.writer import write

P, F, A, S = 4, 15, 6, 4
LABELS = ["LASI", "RASI", "LPSI", "RPSI"]
ALABELS = ["EMG", "FZ", "VBAT", "NEG", "ZERO", "CONST"]


def _data(storage: str, seed: int = 0):
    rng = np.random.default_rng(seed)
    if storage == "int":
        pts = np.round(rng.uniform(-2000, 2000, (F, P, 3)), 1)
    else:
        pts = rng.normal(0, 500, (F, P, 3)).astype(np.float32).astype(np.float64)
    # physical values: volts around 0, a positive force, a positive level, a negative
    # channel, an all-zero and a constant channel
    an = np.stack([rng.normal(0, 1, F * S), rng.uniform(0, 800, F * S),
                   4.5 + rng.normal(0, 0.2, F * S), -rng.uniform(1, 3, F * S),
                   np.zeros(F * S), np.full(F * S, -7.25)], axis=1)
    an = an.astype(np.float32).astype(np.float64)
    pts[3, 1] = np.nan
    pts[7, 2] = np.nan
    return pts, an


def _write(tmp_path, processor: str, storage: str, **kw):
    pts, an = _data(storage)
    path = tmp_path / f"{processor}_{storage}.c3d"
    write(path, pts, analogs=an, point_labels=LABELS, analog_labels=ALABELS, point_rate=100.0,
          storage=storage, scale=0.1 if storage == "int" else None, processor=processor,
          events=[("RHS", 0.05, True)], **kw)
    return path, pts, an


def _tol(storage: str) -> float:
    return 0.05 + 1e-4 if storage == "int" else 0.0


def _analog_tol(storage: str, an: np.ndarray) -> np.ndarray:
    """Float storage: exact. Integer storage: one step of each channel's range (extended to
    include zero) over the 65535 codes, plus float32 rounding of the readers' result."""
    if storage == "float":
        return np.zeros(an.shape[1])
    span = np.maximum(an.max(axis=0), 0) - np.minimum(an.min(axis=0), 0)
    return span / 65535 + np.abs(an).max(axis=0) * 2.0 ** -21


def _check_analogs(got: np.ndarray, an: np.ndarray, storage: str) -> None:
    assert got.shape == an.shape
    err = np.abs(got - an).max(axis=0)
    tol = _analog_tol(storage, an)
    assert np.all(err <= tol), (err, tol)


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
    ana = c["data"]["analogs"]                      # (1, A, F*S), calibrated
    assert ana.shape == (1, A, F * S)
    _check_analogs(ana[0].T, an, storage)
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
    _check_analogs(ana, an, storage)


def _signal_error_before_the_fix(an: np.ndarray) -> float:
    """What rounding the volts to whole units (SCALE 1, OFFSET 0) would lose: the tests above
    must be sharper than that to show anything."""
    return float(np.abs(np.round(an[:, 0]) - an[:, 0]).max())


@pytest.mark.parametrize("processor", ["intel", "dec"])
def test_ezc3d_reads_calibrated_int_analogs_with_overrides(tmp_path, processor):
    """gen_scale and explicit per-channel scales/offsets: ezc3d applies them the same way."""
    ezc3d = pytest.importorskip("ezc3d", reason="ezc3d not installed (pip install ezc3d)")
    _pts, an = _data("int")
    assert _signal_error_before_the_fix(an) > 0.3
    path, pts, an = _write(tmp_path, processor, "int", gen_scale=0.5)
    c = ezc3d.c3d(str(path))
    assert c["parameters"]["ANALOG"]["GEN_SCALE"]["value"][0] == 0.5
    _check_analogs(c["data"]["analogs"][0].T, an, "int")
    scale = np.array([1e-4, 0.05, 2e-4, 1e-4, 1.0, 1e-3], np.float32)
    offset = np.array([0, 100, 0, 5, 0, 10])
    path2 = tmp_path / "explicit.c3d"
    write(path2, pts, analogs=an, point_rate=100.0, storage="int", scale=0.1,
          processor=processor, analog_scale=scale, analog_offset=offset)
    got = ezc3d.c3d(str(path2))["data"]["analogs"][0].T
    # the codes a reader sees, computed from the C3D rule value = (raw - OFFSET) * SCALE
    codes = np.round(an / scale.astype(np.float64) + offset)
    want = (codes - offset) * scale.astype(np.float64)
    np.testing.assert_allclose(got, want, rtol=1e-6, atol=1e-9)


def test_py_c3d_reads_unsigned_int_analogs(tmp_path):
    c3d = pytest.importorskip("c3d", reason="py-c3d not installed (pip install c3d)")
    path, _pts, an = _write(tmp_path, "intel", "int",
                            parameters={"ANALOG": {"FORMAT": "UNSIGNED"}})
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        with open(path, "rb") as fh:
            r = c3d.Reader(fh)
            assert r.analog_format_unsigned
            ana = np.concatenate([fr[2].T for fr in r.read_frames()])
    _check_analogs(ana, an, "int")
