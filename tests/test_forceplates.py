"""f.force_platforms (C3D-FORMAT.md 8.6), issue 13.

The reference computation below is written out from the standard formulae (AMTI for types
2 and 4, Kistler for type 3, type 1 as stored), scalar by scalar, with its own plate axes
and the FORCE_PLATFORM parameters from the corpus expected/*.json (ezc3d + py-c3d); only the
calibrated analog samples come from c3dlazy (checked against the corpus elsewhere).
ezc3d's extract_forceplat_data is compared where it is right (see EZC3D_DIFFERS).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import corpus_files, corpus_id, corpus_path, expected_for, requires_corpus
from test_pointtypes import RecordingFile

import c3dlazy
from c3dlazy import ParamSpec
from c3dlazy.forceplates import COP_MIN_FZ, force_platforms

# --------------------------------------------------------------------------- reference


def _fp_params(exp: dict) -> dict | None:
    for g in exp["parameters"]["groups"]:
        if g["name"] == "FORCE_PLATFORM":
            return {p["name"]: p for p in g["parameters"] if "value" in p}
    return None


def _vals(p: dict) -> list[float]:
    return [float(str(v).replace("Infinity", "inf")) for v in p["value"]]


def _axes(c: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Lab-from-plate rotation from the corners (+X+Y, -X+Y, -X-Y, +X-Y) and the centre:
    x along the edge from corner 2 to corner 1, y along the edge from corner 4 to corner 1
    made orthogonal to x (Gram-Schmidt), z = x cross y (the convention ezc3d uses too)."""
    ex = (c[0] - c[1]) / np.linalg.norm(c[0] - c[1])
    ey = c[0] - c[3]
    ey = ey - np.dot(ey, ex) * ex
    ey = ey / np.linalg.norm(ey)
    return np.column_stack([ex, ey, np.cross(ex, ey)]), c.mean(axis=0)


def _reference(kind: int, ch: np.ndarray, origin: list[float], cal: np.ndarray | None):
    """Per sample, in plate coordinates: F, M about the surface centre, COP (from the centre),
    free moment Tz."""
    n = len(ch)
    F, M, P, T = (np.full((n, 3), np.nan) for _ in range(4))
    for i in range(n):
        c = ch[i]
        if kind == 3:
            a, b, az0 = origin
            az0 = -abs(az0)                       # the sensor plane lies below the surface
            fx12, fx34, fy14, fy23, fz1, fz2, fz3, fz4 = c[:8]
            Fx, Fy, Fz = fx12 + fx34, fy14 + fy23, fz1 + fz2 + fz3 + fz4
            Mx = b * (fz1 + fz2 - fz3 - fz4)
            My = a * (-fz1 + fz2 + fz3 - fz4)
            Mz = b * (-fx12 + fx34) + a * (fy14 - fy23)
            Mxc, Myc, Mzc = Mx + Fy * az0, My - Fx * az0, Mz
            px, py = (-Myc / Fz, Mxc / Fz) if abs(Fz) >= COP_MIN_FZ else (math.nan, math.nan)
            tz = Mz - Fy * px + Fx * py
        elif kind in (2, 4):
            v = cal @ c[:6] if kind == 4 else c[:6]
            Fx, Fy, Fz, Mx, My, Mz = v
            xo, yo, zo = origin if origin[2] <= 0 else [-o for o in origin]
            # AMTI: COP relative to the transducer origin, surface at z = zo
            if abs(Fz) >= COP_MIN_FZ:
                x, y = (zo * Fx - My) / Fz, (zo * Fy + Mx) / Fz
                px, py = x - xo, y - yo
                tz = Mz - x * Fy + y * Fx
            else:
                px = py = tz = math.nan
            Mxc = Mx - (yo * Fz - zo * Fy)
            Myc = My - (zo * Fx - xo * Fz)
            Mzc = Mz - (xo * Fy - yo * Fx)
        else:
            Fx, Fy, Fz, px, py, tz = c[:6]
            Mxc, Myc, Mzc = py * Fz, -px * Fz, px * Fy - py * Fx + tz
            if abs(Fz) < COP_MIN_FZ:
                px = py = tz = math.nan
        F[i], M[i] = (Fx, Fy, Fz), (Mxc, Myc, Mzc)
        if not math.isnan(px):                    # unloaded: the whole row stays NaN
            P[i], T[i] = (px, py, 0.0), (0.0, 0.0, tz)
    return F, M, P, T


def _check_plate(f, fp, prm: dict, p: int, rows: slice) -> None:
    kind = int(prm["TYPE"]["value"][p])
    nch = 8 if kind == 3 else 6
    chan = [int(v) % 65536 for v in prm["CHANNEL"]["value"]]
    rows_per = prm["CHANNEL"]["dimensions"][0]
    channels = chan[p * rows_per:p * rows_per + nch]
    assert list(fp.channels) == [c - 1 for c in channels]
    corners = np.array(_vals(prm["CORNERS"])[12 * p:12 * p + 12]).reshape(4, 3)
    origin = _vals(prm["ORIGIN"])[3 * p:3 * p + 3]
    cal = None
    if kind == 4:
        cal = np.array(_vals(prm["CAL_MATRIX"])[36 * p:36 * p + 36]).reshape(6, 6, order="F")
    R, centre = _axes(corners)
    ch = np.asarray(f.analogs[rows], dtype=np.float64)[:, [c - 1 for c in channels]]
    F, M, P, T = _reference(kind, ch, origin, cal)
    size = float(np.abs(corners - centre).max())
    ftol = 1e-4 * max(1.0, float(np.abs(F).max()))
    np.testing.assert_allclose(fp.forces[rows], F @ R.T, rtol=1e-5, atol=ftol)
    mtol = 1e-4 * max(1.0, float(np.abs(M).max()))
    np.testing.assert_allclose(fp.moments[rows], M @ R.T, rtol=1e-5, atol=mtol)
    cop = centre + P @ R.T
    got = fp.center_of_pressure[rows]
    assert np.array_equal(np.isnan(got), np.isnan(cop))
    np.testing.assert_allclose(got, cop, rtol=1e-5, atol=1e-4 * size)
    # Tz = Mz - px Fy + py Fx cancels: the 6-digit JSON parameters leave ~1e-3 of |M|
    np.testing.assert_allclose(fp.free_moment[rows], T @ R.T, rtol=1e-4, atol=10 * mtol)


def _plate_files() -> list:
    out = []
    for path in corpus_files():
        exp = expected_for(path)
        prm = _fp_params(exp) if exp else None
        if prm and "USED" in prm and int(prm["USED"]["value"][0]) > 0:
            out.append(path)
    return out


PLATE_FILES = _plate_files()


@requires_corpus
def test_corpus_plate_types_covered() -> None:
    types = set()
    for path in PLATE_FILES:
        prm = _fp_params(expected_for(path))
        types.update(int(v) for v in prm.get("TYPE", {"value": []})["value"])
    assert {1, 2, 3, 4} <= types


@requires_corpus
@pytest.mark.parametrize("path", PLATE_FILES, ids=[corpus_id(p) for p in PLATE_FILES])
def test_corpus_plates_match_the_standard_formulae(path) -> None:
    prm = _fp_params(expected_for(path))
    with c3dlazy.open(path, mode="lenient") as f:
        plates = f.force_platforms
        assert len(plates) == int(prm["USED"]["value"][0])
        n = f.analogs.shape[0]
        rows = slice(0, n, max(1, n // 400))          # ~400 samples spread over the trial
        for p, fp in enumerate(plates):
            kind = int(prm["TYPE"]["value"][p])
            assert fp.type == kind
            nch = 8 if kind == 3 else 6
            rows_per = prm["CHANNEL"]["dimensions"][0] if "CHANNEL" in prm else 0
            usable = (kind in (1, 2, 3, 4) and rows_per >= nch and "CORNERS" in prm
                      and "ORIGIN" in prm and (kind != 4 or "CAL_MATRIX" in prm))
            assert fp.usable == usable, (p, fp.diagnostic)
            if usable:
                _check_plate(f, fp, prm, p, rows)
            else:
                assert fp.diagnostic and any(d.code.startswith("FP_") for d in f.diagnostics)
                with pytest.raises(c3dlazy.C3DError):
                    fp.forces[:1]


def test_cop_is_nan_where_fz_is_small_never_huge() -> None:
    with c3dlazy.open(corpus_path("c3d.org/sample_10/TYPE-2.C3D")) as f:
        fp = f.force_platforms[0]
        fz = np.asarray(fp.forces)[:, 2]
        cop = np.asarray(fp.center_of_pressure)
    small = np.abs(fz) < COP_MIN_FZ
    assert small.any() and (~small).any()
    assert np.isnan(cop[small]).all() and np.isfinite(cop[~small]).all()
    assert np.abs(cop[~small] - fp.centre).max() < 1000      # on or near a 464 x 508 mm plate


def test_slicing_reads_only_those_samples() -> None:
    data = corpus_path("c3d.org/sample_10/TYPE-4.C3D").read_bytes()
    rec = RecordingFile(data)
    with c3dlazy.open(rec) as f:
        fp = f.force_platforms[0]
        full = np.asarray(fp.forces)
        S, fb, d0 = f.analog_samples_per_frame, f.layout.frame_bytes, f.layout.data_offset
        assert fp.forces.shape == (f.frame_count * S, 3)
        rec.reads.clear()
        part = fp.forces[1000:2000]
        np.testing.assert_array_equal(part, full[1000:2000])
        lo, hi = d0 + (1000 // S) * fb, d0 + -(-2000 // S) * fb
        reads = [(o, n) for o, n in rec.reads if n]
        assert reads and all(lo <= o and o + n <= hi for o, n in reads), (reads, lo, hi)
        np.testing.assert_array_equal(fp.moments[1500], np.asarray(fp.moments)[1500])
        np.testing.assert_array_equal(fp.center_of_pressure[[5, 3000], 1],
                                      np.asarray(fp.center_of_pressure)[[5, 3000], 1])


# --------------------------------------------------------------------------- ezc3d

#: files on which ezc3d's extract_forceplat_data gives the right numbers
EZC3D_AGREES = ["c3d.org/sample_10/TYPE-2.C3D", "c3d.org/sample_10/TYPE-2a.c3d",
                "c3d.org/sample_10/TYPE-4.C3D", "c3d.org/sample_10/TYPE-4a.c3d",
                "c3d.org/sample_10/TYPE-3.c3d", "c3d.org/sample_25/analogfpscale03.c3d",
                "c3d.org/sample_25/analogfpscale04.c3d", "c3d.org/sample_25/analogfpscale04i.c3d"]


@pytest.mark.parametrize("rel", EZC3D_AGREES)
def test_agrees_with_ezc3d(rel: str) -> None:
    ezc3d = pytest.importorskip("ezc3d")
    path = corpus_path(rel)
    ez = ezc3d.c3d(str(path), extract_forceplat_data=True)["data"]["platform"]
    with c3dlazy.open(path) as f:
        for fp, e in zip(f.force_platforms, ez, strict=True):
            cop = np.asarray(fp.center_of_pressure)
            ok = np.isfinite(cop).all(axis=1)        # ezc3d divides by any Fz (1e18 values)
            for ours, theirs in ((fp.forces, "force"), (fp.moments, "moment"),
                                 (fp.center_of_pressure, "center_of_pressure"),
                                 (fp.free_moment, "Tz")):
                a, b = np.asarray(ours)[ok], e[theirs].T[ok]
                # float32 analog samples here, float64 in ezc3d
                np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-6 * np.abs(b).max() + 1e-3)


def test_ezc3d_differs_on_unsigned_offsets_and_positive_az0() -> None:
    """128analogchannels.c3d (ANALOG:FORMAT UNSIGNED, Kistler ORIGIN z = +75): ezc3d reads the
    offset -32750 of channel 3 as 32750 instead of the unsigned 32786 (5.5, 7.2), and negates
    a and b with az0, which mirrors every Kistler moment; our forces match its forces where
    the offsets agree, and our moments match the standard formulae (previous test)."""
    ezc3d = pytest.importorskip("ezc3d")
    path = corpus_path("c3d.org/sample_17/128analogchannels.c3d")
    ez = ezc3d.c3d(str(path), extract_forceplat_data=True)
    with c3dlazy.open(path) as f:
        raw = np.asarray(f.raw_analogs[:50, 2], dtype=np.float64)
        scale = float(f["ANALOG:SCALE"][2]) * float(f["ANALOG:GEN_SCALE"])
        np.testing.assert_allclose(ez["data"]["analogs"][0, 2, :50], (raw - 32750) * scale,
                                   rtol=1e-6)
        np.testing.assert_allclose(f.analogs[:50, 2], (raw - 32786) * scale, rtol=1e-5)
        fp = f.force_platforms[4]                   # plate 5: channels 33-40, offsets agree
        e = ez["data"]["platform"][4]
        np.testing.assert_allclose(np.asarray(fp.forces), e["force"].T, rtol=1e-5, atol=1e-3)
        m_ours, m_ez = np.asarray(fp.moments), e["moment"].T
        big = np.abs(m_ez).max()
        assert np.abs(m_ours - m_ez).max() > 0.1 * big


def test_ezc3d_type1_moments_have_the_opposite_sign(tmp_path) -> None:
    """ezc3d computes type-1 moments as F x CoP - Tz, the negative of the moment of the load
    about the surface centre (CoP x F + Tz) that it reports for types 2-4; forces, COP and
    free moment agree."""
    ezc3d = pytest.importorskip("ezc3d")
    path = _plate_file(tmp_path, kind=1, origin=(0.0, 0.0, -10.0), zero=(0, 0), with_point=True)
    e = ezc3d.c3d(path, extract_forceplat_data=True)["data"]["platform"][0]
    with c3dlazy.open(path) as f:
        fp = f.force_platforms[0]
        ok = np.isfinite(np.asarray(fp.center_of_pressure)).all(axis=1)
        for ours, theirs in ((fp.forces, "force"), (fp.center_of_pressure, "center_of_pressure"),
                             (fp.free_moment, "Tz")):
            np.testing.assert_allclose(np.asarray(ours)[ok], e[theirs].T[ok], atol=1e-6)
        np.testing.assert_allclose(np.asarray(fp.moments), -e["moment"].T, atol=1e-6)
        ch = np.asarray(f.analogs, dtype=np.float64)
        _, M, *_ = _reference(1, ch, [0.0, 0.0, -10.0], None)
        np.testing.assert_allclose(np.asarray(fp.moments), M, rtol=1e-9, atol=1e-9)


def test_ezc3d_type3_positive_az0_negates_the_sensor_spacing(tmp_path) -> None:
    """With ORIGIN z > 0 ezc3d negates all of (a, b, az0); a and b are half sensor spacings,
    so its type-3 moments are those of a plate with the sensors mirrored."""
    ezc3d = pytest.importorskip("ezc3d")
    pos = _plate_file(tmp_path, kind=3, channel=range(1, 9), origin=(120.0, 200.0, 50.0),
                      n_analog=8, zero=(0, 0), with_point=True)
    e = ezc3d.c3d(pos, extract_forceplat_data=True)["data"]["platform"][0]
    with c3dlazy.open(pos) as f:
        ours = np.asarray(f.force_platforms[0].moments)
        ch = np.asarray(f.analogs, dtype=np.float64)
    _, M, *_ = _reference(3, ch, [120.0, 200.0, 50.0], None)
    np.testing.assert_allclose(ours, M, rtol=1e-9, atol=1e-6)
    _, mirrored, *_ = _reference(3, ch, [-120.0, -200.0, -50.0], None)
    np.testing.assert_allclose(e["moment"].T, mirrored, rtol=1e-6, atol=1e-3)
    assert np.abs(ours - e["moment"].T).max() > 0.5 * np.abs(ours).max()


# --------------------------------------------------------------------------- malformed


def _plate_file(tmp_path, *, group: str = "FORCE_PLATFORM", kind: int = 2,
                channel=(1, 2, 3, 4, 5, 6), corners=None, origin=(0.0, 0.0, -40.0),
                cal=None, used: int = 1, zero=(1, 10), n_analog: int = 6,
                with_point: bool = False) -> str:
    rng = np.random.default_rng(kind)
    frames, S = 40, 4
    an = rng.normal(0, 20, (frames * S, n_analog)).astype(np.float32)
    an[:, 2] += np.linspace(-50, 800, frames * S).astype(np.float32)   # Fz crosses 10 N
    if corners is None:
        corners = [232, 254, 0, -232, 254, 0, -232, -254, 0, 232, -254, 0]
    params = {group: {
        "USED": ParamSpec(used, "int"), "TYPE": ParamSpec([kind] * max(used, 1), "int"),
        "ZERO": ParamSpec(list(zero), "int"),
        "CHANNEL": ParamSpec(list(channel), "int", dims=(len(channel), 1)),
        "CORNERS": ParamSpec([float(c) for c in corners], "float",
                             dims=(3, len(corners) // 3, 1) if len(corners) % 3 == 0
                             else (len(corners),)),
        "ORIGIN": ParamSpec([float(o) for o in origin], "float",
                            dims=(3, 1) if len(origin) == 3 else (len(origin),)),
    }}
    if cal is not None:
        params[group]["CAL_MATRIX"] = ParamSpec(list(np.ravel(cal, order="F")), "float",
                                                dims=(6, 6, 1))
    out = str(tmp_path / f"fp-{kind}-{group}.c3d")
    if kind == 3:                                      # load the four Fz sensors
        an[:, 4:8] += np.linspace(20, 200, frames * S)[:, None].astype(np.float32)
    pts = np.zeros((frames, 1, 3)) if with_point else None   # ezc3d wants a point
    c3dlazy.write(out, pts, analogs=an, point_rate=100.0, analog_rate=400.0, parameters=params,
                  point_labels=["M"] if with_point else [], analog_samples_per_frame=S)
    return out


def _unusable(f, fp, code: str) -> None:
    """C3D-FORMAT.md 9.2 row 33: the plate is marked unusable with a WARN ``code`` (strict
    warns, lenient marks it unusable: both do both); it gives no numbers, only C3DError."""
    assert fp.usable is False and fp.diagnostic
    found = [d for d in f.diagnostics if d.code == code]
    assert [(d.severity, d.message) for d in found] == [(c3dlazy.Severity.WARN, fp.diagnostic)]
    for name in ("forces", "moments", "center_of_pressure", "free_moment"):
        with pytest.raises(c3dlazy.C3DError, match="FP_UNUSABLE"):
            getattr(fp, name)[:3]
    with pytest.raises(c3dlazy.C3DError, match="FP_UNUSABLE"):
        fp.from_channels(np.zeros((3, len(fp.channels))))


def _both_modes(path: str, code: str, check=None) -> None:
    """Open ``path`` in each mode: its one plate is unusable alike; ``check(f, fp)`` more."""
    for mode in ("strict", "lenient"):
        with c3dlazy.open(path, mode=mode) as f:
            (fp,) = f.force_platforms
            _unusable(f, fp, code)
            np.testing.assert_array_equal(f.parameters["FORCE_PLATFORM:USED"].value, 1)
            if check is not None:
                check(f, fp)


def test_well_formed_written_plate(tmp_path) -> None:
    path = _plate_file(tmp_path)
    for mode in ("strict", "lenient"):
        with c3dlazy.open(path, mode=mode) as f:
            (fp,) = f.force_platforms
            assert fp.usable and fp.type == 2 and fp.channels == (0, 1, 2, 3, 4, 5)
            ch = np.asarray(f.analogs, dtype=np.float64)
            F, M, P, T = _reference(2, ch, [0.0, 0.0, -40.0], None)
            np.testing.assert_allclose(fp.forces[:], F, rtol=1e-9)     # plate axes = lab axes
            np.testing.assert_allclose(fp.moments[:], M, rtol=1e-9, atol=1e-9)
            np.testing.assert_allclose(fp.center_of_pressure[:], P, rtol=1e-9, atol=1e-9)
            np.testing.assert_allclose(fp.free_moment[:], T, rtol=1e-9, atol=1e-6)
            np.testing.assert_array_equal(fp.corners[0], [232, 254, 0])


def test_zero_baseline(tmp_path) -> None:
    path = _plate_file(tmp_path, zero=(0, 10))              # 0, 10 means frames 1..10
    with c3dlazy.open(path) as f:
        (stored,) = f.force_platforms
        (zeroed,) = force_platforms(f, baseline=True)
        ch = np.asarray(f.analogs, dtype=np.float64)
        mean = ch[:40].mean(axis=0)                          # frames 1..10 x 4 samples
        np.testing.assert_allclose(zeroed.baseline, mean)
        assert stored.baseline is None
        np.testing.assert_allclose(zeroed.raw[:], ch - mean)
        F, *_ = _reference(2, ch - mean, [0.0, 0.0, -40.0], None)
        np.testing.assert_allclose(zeroed.forces[:], F, rtol=1e-9, atol=1e-9)
    for zero in ((0, 0), (1, 0)):                             # none / an empty range (Vicon)
        with c3dlazy.open(_plate_file(tmp_path, zero=zero)) as f:
            assert force_platforms(f, baseline=True)[0].baseline is None


def test_type4_applies_cal_matrix(tmp_path) -> None:
    cal = np.arange(36, dtype=float).reshape(6, 6) / 10 + np.eye(6) * 5
    cal[0, 5] = -3.0                                  # not symmetric: the order matters
    cal = cal.astype(np.float32).astype(np.float64)   # as the file stores it
    path = _plate_file(tmp_path, kind=4, cal=cal)
    with c3dlazy.open(path) as f:
        (fp,) = f.force_platforms
        ch = np.asarray(f.analogs, dtype=np.float64)
        F, M, *_ = _reference(4, ch, [0.0, 0.0, -40.0], cal)
        np.testing.assert_allclose(fp.forces[:], F, rtol=1e-9)
        np.testing.assert_allclose(fp.moments[:], M, rtol=1e-9, atol=1e-9)


def test_channel_zero_or_beyond_a(tmp_path) -> None:
    _both_modes(_plate_file(tmp_path, channel=(1, 2, 0, 4, 5, 6)), "FP_CHANNEL_INVALID")
    _both_modes(_plate_file(tmp_path, channel=(1, 2, 3, 4, 5, 7)), "FP_CHANNEL_INVALID")


def test_negative_channel_reads_unsigned_then_range_checked(tmp_path) -> None:
    def check(f, fp) -> None:
        assert "65534" in fp.diagnostic
        assert any(e.field.startswith("FORCE_PLATFORM:CHANNEL") for e in f.unsigned.evidence)

    _both_modes(_plate_file(tmp_path, channel=(1, 2, 3, 4, 5, -2)), "FP_CHANNEL_INVALID", check)


def test_short_channel_array(tmp_path) -> None:
    _both_modes(_plate_file(tmp_path, kind=3, channel=(1, 2, 3, 4, 5, 6)), "FP_PARAM_MISSING")


def test_short_or_non_finite_corners(tmp_path) -> None:
    _both_modes(_plate_file(tmp_path, corners=[1.0] * 9), "FP_CORNERS_INVALID")
    bad = [232, 254, 0, -232, 254, 0, -232, -254, math.nan, 232, -254, 0]
    _both_modes(_plate_file(tmp_path, corners=bad), "FP_CORNERS_INVALID")
    _both_modes(_plate_file(tmp_path, corners=[0.0] * 12), "FP_CORNERS_INVALID")


def test_short_or_non_finite_origin(tmp_path) -> None:
    _both_modes(_plate_file(tmp_path, origin=(0.0, -40.0)), "FP_ORIGIN_INVALID")
    _both_modes(_plate_file(tmp_path, origin=(0.0, math.inf, -40.0)), "FP_ORIGIN_INVALID")


def test_type4_without_cal_matrix(tmp_path) -> None:
    _both_modes(_plate_file(tmp_path, kind=4), "FP_CAL_MATRIX_INVALID")
    cal = np.eye(6)
    cal[2, 3] = math.nan
    _both_modes(_plate_file(tmp_path, kind=4, cal=cal), "FP_CAL_MATRIX_INVALID")


def test_used_beyond_type_entries(tmp_path) -> None:
    path = _plate_file(tmp_path, used=1)
    # USED patched to 3 plates with one TYPE entry: plates 2 and 3 are unusable
    with open(path, "rb") as fh:
        raw = bytearray(fh.read())
    with c3dlazy.open(bytes(raw)) as f:
        at = f.parameters["FORCE_PLATFORM:USED"].data_offset
    raw[at:at + 2] = (3).to_bytes(2, "little")
    for mode in ("strict", "lenient"):
        with c3dlazy.open(bytes(raw), mode=mode) as f:
            plates = f.force_platforms
            assert [fp.usable for fp in plates] == [True, False, False]
            ch = np.asarray(f.analogs, dtype=np.float64)
            F, *_ = _reference(2, ch, [0.0, 0.0, -40.0], None)
            np.testing.assert_allclose(plates[0].forces[:], F, rtol=1e-9)
            found = [d for d in f.diagnostics if d.code == "FP_PARAM_MISSING"]
            assert [d.severity for d in found] == [c3dlazy.Severity.WARN] * 2
            for fp in plates[1:]:
                assert fp.diagnostic in [d.message for d in found]
                with pytest.raises(c3dlazy.C3DError, match="FP_UNUSABLE"):
                    fp.forces[:3]


def test_hostile_used_builds_at_most_max_plates(tmp_path) -> None:
    # USED -1 reads 65535 (7.2): more plates than any CHANNEL column can describe (dims are
    # bytes, 9.2 row 33 "USED <= columns"); both modes build MAX_PLATES and warn
    from c3dlazy.forceplates import MAX_PLATES
    path = _plate_file(tmp_path, used=1)
    with open(path, "rb") as fh:
        raw = bytearray(fh.read())
    with c3dlazy.open(bytes(raw)) as f:
        at = f.parameters["FORCE_PLATFORM:USED"].data_offset
    raw[at:at + 2] = b"\xff\xff"
    for mode in ("strict", "lenient"):
        with c3dlazy.open(bytes(raw), mode=mode) as f:
            plates = f.force_platforms
            assert len(plates) == MAX_PLATES < 65535
            assert plates[0].usable and not any(fp.usable for fp in plates[1:])
            (d,) = [d for d in f.diagnostics if d.code == "FP_TOO_MANY"]
            assert (d.severity, d.raw, d.chosen) == (c3dlazy.Severity.WARN, 65535, MAX_PLATES)


def test_vendor_type_is_raw_only(tmp_path) -> None:
    path = _plate_file(tmp_path, kind=7)
    for mode in ("strict", "lenient"):
        with c3dlazy.open(path, mode=mode) as f:
            (fp,) = f.force_platforms
            assert not fp.usable and "vendor" in fp.diagnostic
            np.testing.assert_array_equal(fp.raw[5:9], np.asarray(f.analogs[5:9], np.float64))
            with pytest.raises(c3dlazy.C3DError, match="FP_UNUSABLE"):
                fp.forces[0]
            assert "FP_TYPE_UNSUPPORTED" in [d.code for d in f.diagnostics]


@pytest.mark.parametrize("group", ["FORCE_PLATEFORM", "FORCE_PLATFORMS"])
def test_misspelled_group_is_a_lenient_alias(tmp_path, group: str) -> None:
    path = _plate_file(tmp_path, group=group)
    with c3dlazy.open(path, mode="strict") as f:
        assert f.force_platforms == ()
        assert "NAME_ALIAS" in [d.code for d in f.diagnostics]
    with c3dlazy.open(path, mode="lenient") as f:
        (fp,) = f.force_platforms
        assert fp.usable
        assert "NAME_ALIAS" in [d.code for d in f.diagnostics]
        ch = np.asarray(f.analogs, dtype=np.float64)
        F, *_ = _reference(2, ch, [0.0, 0.0, -40.0], None)
        np.testing.assert_allclose(fp.forces[:], F, rtol=1e-9)


def test_positive_origin_z_is_negated_and_reported(tmp_path) -> None:
    path = _plate_file(tmp_path, origin=(1.0, -2.0, 40.0))
    with c3dlazy.open(path, mode="strict") as f:
        (fp,) = f.force_platforms
        np.testing.assert_array_equal(fp.origin, [-1.0, 2.0, -40.0])
        assert "FP_ORIGIN_SIGN" in [d.code for d in f.diagnostics]
        ch = np.asarray(f.analogs, dtype=np.float64)
        _, M, *_ = _reference(2, ch, [1.0, -2.0, 40.0], None)
        np.testing.assert_allclose(fp.moments[:], M, rtol=1e-9, atol=1e-9)


@pytest.mark.parametrize("rel", ["c3d.org/sample_26/Walking_Hybrid_1_1.c3d",
                                 "c3d.org/sample_26/Walking_Hybrid_2.c3d"])
def test_positive_az0_cop_lies_under_the_foot(rel: str) -> None:
    """Kistler plates with ORIGIN z = +48: negating az0 only (ours) puts the centre of
    pressure next to the foot markers during stance; ezc3d's negated a, b mirror it away."""
    ezc3d = pytest.importorskip("ezc3d")
    path = corpus_path(rel)
    ez = ezc3d.c3d(str(path), extract_forceplat_data=True)["data"]["platform"]
    with c3dlazy.open(path) as f:
        S = f.analog_samples_per_frame
        markers = np.asarray(f.markers)
        for fp, e in zip(f.force_platforms, ez, strict=True):
            assert fp.type == 3 and fp.origin[2] < 0
            cop = np.asarray(fp.center_of_pressure)
            stance = np.nonzero(np.abs(np.asarray(fp.forces)[:, 2]) > 200)[0][::5]
            assert stance.size > 10

            def nearest(c, stance=stance):
                d = []
                for s in stance:
                    xy = markers[s // S][:, :2]
                    ok = np.isfinite(xy).all(axis=1)
                    d.append(np.min(np.linalg.norm(xy[ok] - c[s, :2], axis=1)))
                return float(np.median(d))

            ours, theirs = nearest(cop), nearest(e["center_of_pressure"].T)
            assert ours < 50 and ours < 0.5 * theirs, (ours, theirs)


def test_from_channels_of_a_streamed_chunk() -> None:
    data = corpus_path("c3d.org/sample_10/TYPE-3.c3d").read_bytes()
    with c3dlazy.open(data) as f:
        want = {k: np.asarray(getattr(f.force_platforms[0], k)) for k in
                ("forces", "moments", "center_of_pressure", "free_moment")}
    import io

    class Pipe(io.RawIOBase):
        def __init__(self, b: bytes) -> None:
            self._b, self._i = b, 0

        def readable(self) -> bool:
            return True

        def readinto(self, buf) -> int:
            n = min(len(buf), len(self._b) - self._i)
            buf[:n] = self._b[self._i:self._i + n]
            self._i += n
            return n

    with c3dlazy.open(Pipe(data)) as f:
        fp = f.force_platforms[0]
        S = f.analog_samples_per_frame
        for chunk in f.iter_chunks(frames=100):
            got = fp.from_channels(chunk.analogs[:, list(fp.channels)])
            rows = slice(chunk.start * S, chunk.stop * S)
            for k, v in got.items():
                np.testing.assert_array_equal(v, want[k][rows])
        with pytest.raises(ValueError):
            fp.from_channels(np.zeros((3, 2)))


def test_no_analog_channel_no_plate_sample():
    """A file without analog channels whose header says 256 samples a frame (found by the
    full fuzz target, fuzz/regressions/plate-samples-without-channels.bin): its plates have
    no sample, not frames x 256 of (n, 3) float64 backed by no byte."""
    from pathlib import Path
    data = (Path(__file__).resolve().parent.parent / "fuzz" / "regressions" /
            "plate-samples-without-channels.bin").read_bytes()
    with c3dlazy.open(data, mode="lenient") as f:
        assert f.analog_channel_count == 0 and f.analog_samples_per_frame == 256
        assert f.analogs.shape == (f.frame_count * 256, 0)
        plates = f.force_platforms
        assert len(plates) == 2
        for fp in plates:
            assert not fp.usable and fp.samples == 0
            assert fp.forces.shape == (0, 3) and fp.raw.shape == (0, 0)
