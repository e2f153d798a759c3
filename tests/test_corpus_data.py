"""Frame data of every corpus file against expected/*.json (issue 3, "Must show" 1-2).

Oracle: the two reference readers (ezc3d 1.7.2, py-c3d 0.6.0) where they agree. Where they
disagree (or only one read the file, or neither), the value C3D-FORMAT.md prescribes is
asserted, and each such rule says why in a comment. For the few places where no reader
gives the spec-correct value, an independent reference decode written here from the
format document (``_RefDecoder``: struct/numpy on the raw bytes, never c3dlazy's kernels)
supplies it. Data are read in lenient mode; the JSON rounds to 6 significant digits.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from conftest import corpus_files, corpus_id, corpus_path, expected_for, requires_corpus

import c3dlazy

pytestmark = requires_corpus

FILES = corpus_files()
IDS = [corpus_id(p) for p in FILES]

RTOL = 1e-5      # 6 significant digits in the JSON
SUM_RTOL = 1e-5  # sums: the generator's own tolerance (1e-5 x sum|x|)


# --------------------------------------------------------------------------- helpers
def _f(v) -> float:
    if v is None:
        return np.nan
    if isinstance(v, str):
        return float(v.replace("Infinity", "inf"))
    return float(v)


def _arr(v) -> np.ndarray:
    """Nested JSON lists (null = invalid/NaN) -> float64 array."""
    if v is None:
        return np.array(np.nan)
    if isinstance(v, np.ndarray):
        return v.astype(np.float64)
    if isinstance(v, list):
        parts = [_arr(x) for x in v]
        if parts and any(p.ndim for p in parts):
            width = max(p.shape for p in parts if p.ndim)
            parts = [np.full(width, np.nan) if p.ndim == 0 else p for p in parts]
        return np.array(parts, dtype=np.float64)
    return np.array(_f(v))


def _xyz(v, n_points: int) -> np.ndarray:
    out = np.full((n_points, 3), np.nan)
    for i, p in enumerate(v):
        if p is not None:
            out[i] = [_f(x) for x in p]
    return out


def _close(actual, expected, what: str, *, atol: float = 0.0, rtol: float = RTOL) -> None:
    np.testing.assert_allclose(np.asarray(actual, dtype=np.float64),
                               np.asarray(expected, dtype=np.float64),
                               rtol=rtol, atol=atol, equal_nan=True, err_msg=what)


# Which reader is right where ezc3d and py-c3d disagree (or only one read the file and is
# known to be wrong). Keys: file id -> quantity -> reader / rule. Every entry cites the
# section of C3D-FORMAT.md (or the JSON's own analysis judgement) that decides it.
RESIDUAL_FROM_LOW_BYTE = "py_c3d"   # 5.4: residual = low byte x |scale|; ezc3d takes the
#                                     camera (high) byte. py-c3d follows the spec.
CHOICE: dict[str, dict[str, str]] = {
    # 5.5 / 7.2: no ANALOG:FORMAT; channels 32-38 store OFFSET -32768 while their raw samples
    # lie near +32768 -> lenient mode reads these offsets unsigned (32768). ezc3d's |OFFSET|
    # equals that reading; py-c3d's signed -32768 is 65536 off. The other 33 channels agree.
    "c3d.org/sample_07/16bitanalog.c3d": {"analog": "ezc3d"},
    # 5.5: ANALOG:FORMAT = UNSIGNED -> offsets (e.g. stored -32750) are read as uint16 (32786);
    # py-c3d does that, ezc3d subtracts |OFFSET| = 32750.
    "c3d.org/sample_17/128analogchannels.c3d": {"analog": "py_c3d"},
    # 3.12: ANALOG:SCALE/OFFSET/GEN_SCALE lie beyond the declared parameter blocks; py-c3d
    # trusts the block count and falls back to defaults, ezc3d follows the record chain
    # (the JSON's judgement: "ezc3d right").
    "c3d.org/sample_13/Dance1.c3d": {"analog": "ezc3d"},
    "c3d.org/sample_13/golfswing1.c3d": {"analog": "ezc3d"},
    # 6.5: no ANALOG:RATE although ANALOG:USED = 6 and the header layout holds the 6
    # channels; ezc3d drops them and misaligns the points (raw check favours py-c3d).
    "c3d.org/sample_28/dynamic.C3D": {"xyz": "py_c3d", "analog": "py_c3d", "counts": "py_c3d"},
    "c3d.org/sample_28/standing.C3D": {"xyz": "py_c3d", "analog": "py_c3d",
                                     "counts": "py_c3d"},
    "c3d.org/sample_28/type1.C3D": {"xyz": "py_c3d", "analog": "py_c3d", "counts": "py_c3d"},
    # 10.2: ezc3d loses the 20 analog channels of BKINtechnologies.c3d and returns misaligned
    # points (raw check favours py-c3d).
    "c3d.org/sample_22/BKINtechnologies.c3d": {"xyz": "py_c3d", "analog": "py_c3d",
                                               "counts": "py_c3d"},
    # 1.3 / 10.2: empty parameter section, everything comes from the header (40 points, 701
    # frames); ezc3d returns 0 points and 0 frames, py-c3d reads the header layout.
    "c3d.org/sample_20/phasespace_sample.c3d": {"xyz": "py_c3d", "counts": "py_c3d"},
    # 5.4: the fourth word of valid points is the non-standard pattern 00 7F 00 7F: validity
    # from the coordinates, residual unknown (NaN). py-c3d marks every such point invalid;
    # ezc3d's validity matches the raw decode. Residual: neither (we assert NaN, see below).
    "c3d.org/sample_30/admarche2.c3d": {"xyz": "ezc3d", "residual": "w4_unknown"},
    "c3d.org/sample_30/marche281.c3d": {"xyz": "ezc3d", "residual": "w4_unknown"},
}

# ezc3d as the only reader, where its residual is the camera byte (5.4): residual values are
# not usable, only validity. For integer files its residual equals cameras x |scale|
# (high byte), which cross-checks our camera masks.
# ezc3d-only file whose data are wrong: evart.c3d (ezc3d uses 16 instead of the 17 samples per
# frame of the header and the data, 5.5 / 6.5) -> the independent reference decode is used.
REF_DECODE = {"c3d.org/sample_11/evart.c3d"}
# py-c3d as the only reader, with its analog calibration wrong: Dance.c3d / golfswing.c3d keep
# ANALOG:SCALE/OFFSET/GEN_SCALE beyond the declared parameter blocks (3.12, 10.2); py-c3d
# trusts the block count and uses defaults (as in their twins Dance1 / golfswing1, whose JSON
# judges "ezc3d right"). The analog values are checked with the reference decode instead.
REF_ANALOG = {"c3d.org/sample_13/Dance.c3d", "c3d.org/sample_13/golfswing.c3d"}


def _pick(entry: dict, rel: str, quantity: str):
    """The reference value of one expected entry (see CHOICE); None = no usable reference."""
    if entry is None:
        return None
    agree = entry.get("agree")
    if agree is True or (agree is None and "value" in entry):
        return entry.get("value")
    if agree is None:
        return None
    rule = CHOICE.get(rel, {}).get(quantity)
    if rule is None and quantity == "residual":
        rule = RESIDUAL_FROM_LOW_BYTE
    if rule in ("ezc3d", "py_c3d"):
        return entry[rule]
    if rule is not None:
        return rule
    pytest.fail(f"{rel}: readers disagree on {quantity} and no spec rule is recorded")


def _source(entry: dict) -> str | None:
    return entry.get("source") if entry and entry.get("agree") is None else None


# --------------------------------------------------------------------------- reference decode
class _RefDecoder:
    """Spec-only decode (C3D-FORMAT.md 4, 5.1, 5.3, 5.4), independent of c3dlazy's kernels:
    numpy on the raw bytes of a layout given explicitly (taken from the expected JSON)."""

    def __init__(self, data: bytes, *, proc: str, data_start_byte: int, points: int,
                 analog_per_frame: int, storage: str, scale: float, frames: int) -> None:
        self.data, self.proc, self.D = data, proc, data_start_byte
        self.P, self.AS, self.storage, self.scale = points, analog_per_frame, storage, scale
        self.w = 4 if storage == "float" else 2
        self.FB = (4 * points + analog_per_frame) * self.w
        self.F = min(frames, (len(data) - data_start_byte) // self.FB) if self.FB else 0

    def _values(self, lo: int, hi: int) -> np.ndarray:
        """Frames [lo, hi) as float64 values, (n, 4P + AS)."""
        raw = self.data[self.D + lo * self.FB:self.D + hi * self.FB]
        n = hi - lo
        end = ">" if self.proc == "mips" else "<"
        if self.storage == "int":
            v = np.frombuffer(raw, dtype=end + "i2").astype(np.float64)
        elif self.proc != "dec":
            v = np.frombuffer(raw, dtype=end + "f4").astype(np.float64)
        else:   # 4.2: VAX F, word0 = sign/exponent/high fraction, word1 = low fraction
            w = np.frombuffer(raw, dtype="<u2").reshape(-1, 2).astype(np.uint64)
            u = (w[:, 0] << np.uint64(16)) | w[:, 1]
            sgn = np.where((u >> np.uint64(31)) & np.uint64(1), -1.0, 1.0)
            e = ((u >> np.uint64(23)) & np.uint64(0xFF)).astype(np.int64)
            fr = (u & np.uint64(0x7FFFFF)).astype(np.float64)
            assert not np.any((e == 0) & (sgn < 0)), "reserved operand in reference data"
            v = np.where(e == 0, 0.0, sgn * (1 + fr / 2 ** 23) * np.exp2(e - 129.0))
        return v.reshape(n, -1)

    def points(self, lo: int, hi: int):
        """(xyz (n,P,3) NaN invalid, residual (n,P) NaN invalid, stored W4 (n,P))."""
        pts = self._values(lo, hi)[:, :4 * self.P].reshape(hi - lo, self.P, 4)
        xyz = pts[..., :3].copy()
        w4 = pts[..., 3]
        if self.storage == "int":
            word = w4.astype(np.int64) & 0xFFFF
            invalid = w4 < 0
            xyz *= self.scale
        else:
            word = np.trunc(np.nan_to_num(w4)).astype(np.int64) & 0xFFFF
            invalid = (w4 < 0) | (word >= 0x8000)
        invalid |= ~np.isfinite(xyz).all(axis=-1)
        res = (word & 0xFF) * abs(self.scale)
        xyz[invalid] = np.nan
        return xyz, np.where(invalid, np.nan, res), w4

    def analog(self, lo: int, hi: int) -> np.ndarray:
        return self._values(lo, hi)[:, 4 * self.P:]

    def unsigned_w4(self, lo: int, hi: int) -> np.ndarray:
        """Float files: W4 stored as the uint16 pattern 32768.0..65535.0 (5.4) -> invalid."""
        if self.storage != "float" or not self.P:
            return np.zeros((hi - lo, self.P), dtype=bool)
        w4 = self._values(lo, hi)[:, :4 * self.P].reshape(hi - lo, self.P, 4)[..., 3]
        return (w4 >= 32768.0) & (w4 < 65536.0)


def _ref_for(path: Path, exp: dict) -> _RefDecoder | None:
    D = exp.get("data") or {}
    raw = exp.get("raw") or {}
    lay = (D.get("analysis") or {}).get("raw_layout_check", {}).get("layout")
    h = raw.get("header")
    if not raw.get("processor") or not h:
        return None
    scale = h["scale_factor"]
    if lay is None:
        lay = {"points": h["points"], "analog_values_per_frame": h["analog_values_per_frame_total"],
               "format": "float" if scale < 0 else "int",
               "data_start_byte": (h["data_start_block"] - 1) * 512}
    nf = D.get("n_frames") or {}
    frames = nf.get("value", nf.get("py_c3d", nf.get("ezc3d")))
    if frames is None:
        frames = h["last_frame"] - h["first_frame"] + 1
    return _RefDecoder(path.read_bytes(), proc=raw["processor"],
                       data_start_byte=lay["data_start_byte"], points=lay["points"],
                       analog_per_frame=lay["analog_values_per_frame"], storage=lay["format"],
                       scale=scale, frames=int(frames))


def _spec_analog(f: c3dlazy.C3DFile, raw: np.ndarray, S: int) -> np.ndarray:
    """5.5 conversion from the file's ANALOG parameters. ``raw`` is one frame's S*A values
    (-> values[channel][sample]) or (n, S*A) frames (-> (n*S, A) samples)."""
    A = f.analog_channel_count
    scale = np.ones(A)
    sc = np.ravel(np.asarray(f["ANALOG:SCALE"], dtype=np.float64))[:A]
    scale[:sc.size] = sc                            # missing entries: 1.0 (ANALOG_ARRAY_SHORT)
    off = np.zeros(A)
    o = np.ravel(np.asarray(f["ANALOG:OFFSET"], dtype=np.float64))[:A]
    off[:o.size] = o
    gen = float(np.ravel(f["ANALOG:GEN_SCALE"])[0]) if "ANALOG:GEN_SCALE" in f else 1.0
    if raw.ndim == 1:
        return ((raw.reshape(S, A) - off) * scale * gen).T
    return (raw.reshape(-1, A) - off) * scale * gen


# --------------------------------------------------------------------------- the tests
def _open(path: Path) -> c3dlazy.C3DFile:
    return c3dlazy.open(path, mode="lenient")


def _data(exp: dict | None) -> dict | None:
    if not exp or not exp.get("data") or not exp["data"].get("sources"):
        return None
    return exp["data"]


@pytest.mark.parametrize("path", FILES, ids=IDS)
def test_sample_frames_match_expected(path: Path) -> None:
    rel = corpus_id(path)
    exp = expected_for(path)
    D = _data(exp)
    if D is None:
        pytest.skip("no reference reader decoded this file's data (see dedicated tests)")
    ref = _ref_for(path, exp)
    with _open(path) as f:
        P, S = f.point_count, f.analog_samples_per_frame
        scale = abs(f.layout.scale) or 1.0
        for key, ours in (("n_frames", f.frame_count), ("n_points", P),
                          ("n_analog_channels", f.analog_channel_count),
                          ("analog_samples_per_frame", S)):
            want = _pick(D.get(key), rel, "counts")
            if rel == "c3d.org/sample_11/evart.c3d" and key == "analog_samples_per_frame":
                # 5.5 / 6.5: the layout uses S = header word 10 = 17 (and the data hold 17);
                # ezc3d, the only reader, derives 16 from ANALOG:RATE / POINT:RATE.
                assert want == 16 and ours == 17 == exp["raw"]["header"][
                    "analog_samples_per_channel_per_frame"]
                continue
            if want is not None:
                assert ours == want, f"{rel} {key}"
        for s in D["samples"].get("points", []):
            i = s["index"]
            what = f"{rel} frame {i} ({s['which']})"
            xyz = np.asarray(f.points[i], dtype=np.float64)
            res = np.asarray(f.residuals[i], dtype=np.float64)
            cam = np.asarray(f.camera_masks[i])
            assert xyz.shape == (P, 3) and res.shape == (P,) and cam.shape == (P,)
            # one decode path: an invalid point has NaN residual and no cameras (a valid one
            # may still have an unknown, NaN residual: 5.4 non-standard W4)
            inval = np.isnan(xyz).any(axis=1)
            assert np.isnan(res[inval]).all() and (cam[inval] == 0).all(), what
            fr = _pick(s.get("frame"), rel, "frame")
            if fr is not None:
                assert f.first_frame + i == fr, what
            if rel in REF_DECODE:
                rx, rr, _ = ref.points(i, i + 1)
                _close(xyz, rx[0], what + " xyz (reference decode)", atol=1e-4)
                _close(res, rr[0], what + " residual (reference decode)", atol=1e-4)
                continue
            # 5.4: a float W4 of 32768.0..65535.0 is the uint16 pattern of a negative word
            # (65535.0 = -1) -> invalid. Both readers treat the real as a non-negative word
            # and report these points valid at (0, 0, 0); the spec rule is asserted.
            upat = ref.unsigned_w4(i, i + 1)[0] if ref is not None else np.zeros(P, bool)
            ex = _pick(s.get("xyz"), rel, "xyz")
            if ex is not None:
                exyz = _xyz(ex, P)
                exyz[upat] = np.nan
                _close(xyz, exyz, what + " xyz", atol=1e-4)
            er = _pick(s.get("residual"), rel, "residual")
            if er is None:
                continue
            valid = ~np.isnan(xyz).any(axis=1)
            if er == "w4_unknown":
                # 5.4 non-standard fourth word (00 7F 00 7F): valid points have an unknown
                # residual (NaN) and no cameras; invalid points are NaN too.
                assert np.isnan(res).all(), what
                assert (cam == 0).all(), what
                continue
            er = np.array([_f(x) for x in er])
            er[upat] = -1.0
            # ours: NaN for invalid; JSON: -1 for invalid
            assert np.array_equal(np.isnan(res), er == -1), what + " residual validity"
            if _source(s.get("residual")) == "ezc3d":
                # only ezc3d read the file: its residual is the camera byte (5.4). Validity
                # only; for integer files its value is the high byte x |scale| = our cameras.
                if f.storage == "int":
                    _close(cam[valid] * scale, er[valid], what + " ezc3d camera byte",
                           atol=1e-4)
                continue
            _close(res[valid], er[valid], what + " residual", atol=1e-4)
        for s in D["samples"].get("analog", []):
            i = s["index"]
            what = f"{rel} analog of frame {i} ({s['which']})"
            got = np.asarray(f.analogs[i * S:(i + 1) * S], dtype=np.float64).T  # [ch][sample]
            if rel in REF_DECODE or rel in REF_ANALOG:
                want = _spec_analog(f, ref.analog(i, i + 1)[0], S)
                _close(got, want, what + " (reference decode)", atol=1e-5)
                continue
            ev = _pick(s.get("values"), rel, "analog")
            if ev is None:
                continue
            e = _arr(ev)
            if e.size == 0:
                assert got.size == 0, what
                continue
            assert got.shape == e.shape, what
            # atol: float32 rounding of the largest value of the frame (a channel near 0
            # after offset removal keeps the absolute error of its raw term)
            _close(got, e, what, atol=1e-6 * (1.0 + float(np.nanmax(np.abs(e)))))


def _point_sums(f: c3dlazy.C3DFile):
    P = f.point_count
    s = np.zeros((P, 3))
    sq = np.zeros((P, 3))
    sa = np.zeros((P, 3))
    inv = np.zeros(P, dtype=np.int64)
    for ch in f.iter_chunks(frames=512):
        x = ch.points.astype(np.float64)
        ok = ~np.isnan(x).any(axis=2)
        x0 = np.where(ok[..., None], x, 0.0)
        s += x0.sum(axis=0)
        sq += (x0 ** 2).sum(axis=0)
        sa += np.abs(x0).sum(axis=0)
        inv += (~ok).sum(axis=0)
    return s, sq, sa, inv


def _analog_sums(f: c3dlazy.C3DFile):
    a = np.asarray(f.analogs, dtype=np.float64)
    return a.sum(axis=0), (a ** 2).sum(axis=0), np.abs(a).sum(axis=0)


def _sum_close(got, exp_val, exp_abs, what: str) -> None:
    e = _arr(exp_val)
    tol = SUM_RTOL * np.maximum(np.abs(_arr(exp_abs)), 1.0) + 1e-6
    assert got.shape == e.shape, f"{what}: shape {got.shape} vs {e.shape}"
    bad = np.abs(got - e) > tol
    assert not bad.any(), f"{what}: {int(bad.sum())} differ, e.g. {got[bad][:4]} vs {e[bad][:4]}"


@pytest.mark.parametrize("path", FILES, ids=IDS)
def test_checksums_match_expected(path: Path) -> None:
    rel = corpus_id(path)
    exp = expected_for(path)
    D = _data(exp)
    if D is None:
        pytest.skip("no reference reader decoded this file's data")
    cs = D["checksums"]
    ref = _ref_for(path, exp)
    with _open(path) as f:
        F = f.frame_count
        s, sq, sa, inv = _point_sums(f)
        ps = None if rel in REF_DECODE else _pick(cs.get("point_sum_xyz"), rel, "xyz")
        if rel in REF_DECODE:
            # the only reader is wrong: sums from the reference decode of every frame
            rx, _, _ = ref.points(0, F)
            ok = ~np.isnan(rx).any(axis=2)
            r0 = np.where(ok[..., None], rx, 0.0)
            _sum_close(s, r0.sum(0), np.abs(r0).sum(0), f"{rel} point sums (reference)")
            _sum_close(sq, (r0 ** 2).sum(0), (r0 ** 2).sum(0), f"{rel} point sumsq (ref)")
            assert inv.tolist() == (~ok).sum(0).tolist(), f"{rel} invalid count (reference)"
        if ps is not None and not f.point_count:
            assert len(ps) == 0, f"{rel}: expected point sums but no points"
        elif ps is not None:
            # 5.4 (see test_sample_frames): float W4 32768.0..65535.0 = invalid; the readers
            # count these samples as valid points at (0, 0, 0), which adds 0 to every sum.
            upat = ref.unsigned_w4(0, F) if ref is not None else np.zeros((F, f.point_count), bool)
            if upat.any():
                raw_xyz = ref._values(0, F)[:, :4 * ref.P].reshape(F, ref.P, 4)[..., :3]
                assert (raw_xyz[upat] == 0).all(), "unsigned-pattern W4 with non-zero xyz"
            pabs = _pick(cs["point_sumabs_xyz"], rel, "xyz")
            _sum_close(s, ps, pabs, f"{rel} point_sum_xyz")
            _sum_close(sa, pabs, pabs, f"{rel} point_sumabs_xyz")
            psq = _arr(_pick(cs["point_sumsq_xyz"], rel, "xyz"))
            _sum_close(sq, psq, psq, f"{rel} point_sumsq_xyz")
            pinv = np.array([int(x) for x in _pick(cs["point_invalid_count"], rel, "xyz")])
            assert inv.tolist() == (pinv + upat.sum(axis=0)).tolist(), f"{rel} invalid count"
        if not f.analog_channel_count:
            return
        a, a2, aa = _analog_sums(f)
        if rel in REF_DECODE or rel in REF_ANALOG:
            r = _spec_analog(f, ref.analog(0, F), f.analog_samples_per_frame)
            _sum_close(a, r.sum(0), np.abs(r).sum(0), f"{rel} analog_sum (reference)")
            _sum_close(a2, (r ** 2).sum(0), (r ** 2).sum(0), f"{rel} analog_sumsq (reference)")
            return
        asum = _pick(cs.get("analog_sum"), rel, "analog")
        if asum is not None:
            aabs = _pick(cs["analog_sumabs"], rel, "analog")
            _sum_close(a, asum, aabs, f"{rel} analog_sum")
            _sum_close(aa, aabs, aabs, f"{rel} analog_sumabs")
            asq = _arr(_pick(cs["analog_sumsq"], rel, "analog"))
            _sum_close(a2, asq, asq, f"{rel} analog_sumsq")


# --------------------------------------------------------------------------- no reader
def test_short_copy_is_walk1_with_32767_invalid() -> None:
    """misc/short-copy.c3d (neither reader opens it) holds the capture of Walk1.c3d: identical
    coordinates and analog samples; its W4 = 32767.0 at (0, 0, 0) marks the samples Walk1
    stores as -1.0, which lenient mode reads as invalid (5.4)."""
    walk = corpus_path("c3d.org/sample_00/Motion Analysis Corporation/Walk1.c3d")
    short = corpus_path("misc/short-copy.c3d")
    exp = expected_for(walk)
    with _open(short) as f:
        assert (f.frame_count, f.point_count, f.analog_channel_count) == (151, 49, 18)
        S = f.analog_samples_per_frame
        for s in exp["data"]["samples"]["points"]:
            i = s["index"]
            _close(f.points[i], _xyz(s["xyz"]["value"], 49), f"frame {i}", atol=1e-4)
            er = np.array([_f(x) for x in s["residual"]["value"]])
            assert np.array_equal(np.isnan(f.residuals[i]), er == -1)
            ok = er != -1
            _close(np.asarray(f.residuals[i])[ok], er[ok], f"residual {i}", atol=1e-4)
        for s in exp["data"]["samples"]["analog"]:
            i = s["index"]
            e = _arr(s["values"]["value"])
            _close(np.asarray(f.analogs[i * S:(i + 1) * S]).T, e, f"analog {i}",
                   atol=1e-6 * (1 + float(np.abs(e).max())))
        assert "W4_32767_INVALID" in [d.code for d in f.diagnostics]
        with _open(walk) as w:
            np.testing.assert_array_equal(np.asarray(f.points), np.asarray(w.points))
            np.testing.assert_array_equal(np.asarray(f.analogs), np.asarray(w.analogs))


@pytest.mark.parametrize("rel", ["c3d.org/sample_29/Facial-Sing.c3d",
                                 "c3d.org/sample_18/bad_parameter_section.c3d"])
def test_no_reader_files_match_reference_decode(rel: str) -> None:
    """Neither reader opens these (damaged parameter sections, 10.2); the header layout is
    intact, so the points (and raw analog samples) follow from the raw bytes."""
    path = corpus_path(rel)
    exp = expected_for(path)
    h = exp["raw"]["header"]
    ref = _ref_for(path, exp)
    with _open(path) as f:
        F = f.frame_count
        assert F == h["last_frame"] - h["first_frame"] + 1 == ref.F
        assert f.point_count == h["points"]
        assert f.analog_channel_count * f.analog_samples_per_frame == \
            h["analog_values_per_frame_total"]
        rx, rr, _ = ref.points(0, F)
        _close(np.asarray(f.points), rx, rel + " points", atol=1e-4)
        _close(np.asarray(f.residuals), rr, rel + " residuals", atol=1e-4)
        if f.analog_channel_count:
            np.testing.assert_array_equal(np.asarray(f.raw_analogs, dtype=np.float64),
                                          ref.analog(0, F).reshape(-1, f.analog_channel_count))


def test_simple_c3d_has_no_frames() -> None:
    """misc/simple.c3d: header and an empty parameter section, data start 0: no data (10.2)."""
    with _open(corpus_path("misc/simple.c3d")) as f:
        assert f.frame_count == 0
        assert np.asarray(f.points).shape == (0, 0, 3)
        assert np.asarray(f.analogs).shape[0] == 0
        assert list(f.iter_chunks(frames=10)) == []


# --------------------------------------------------------------------------- format twins
def _decoded(rel: str) -> tuple[dict[str, np.ndarray], float]:
    with _open(corpus_path(rel)) as f:
        d = {k: np.asarray(getattr(f, k)) for k in
             ("points", "residuals", "camera_masks", "analogs")}
        return d, abs(f.layout.scale)


def _assert_identical(a: dict, b: dict, what: str, keys=None) -> None:
    for k in keys or a:
        np.testing.assert_array_equal(a[k], b[k], err_msg=f"{what}: {k}")


def _assert_within(a: np.ndarray, b: np.ndarray, tol: float, what: str) -> None:
    assert np.array_equal(np.isnan(a), np.isnan(b)), f"{what}: validity differs"
    ok = ~np.isnan(a)
    d = np.abs(a[ok].astype(np.float64) - b[ok].astype(np.float64))
    assert d.max(initial=0) <= tol, f"{what}: max difference {d.max()} > {tol}"


SAMPLE01 = [f"c3d.org/sample_01/Eb015{p}{k}.c3d" for k in "ir" for p in "psv"]


def test_sample01_six_encodings_decode_alike() -> None:
    """4.1: the same trial as Intel / MIPS / DEC, integer and real: identical within a storage
    kind; integer vs real within one scale unit (real = int16 x scale rounded to float32)."""
    pi, scale = _decoded(SAMPLE01[0])
    for rel in SAMPLE01[1:3]:
        _assert_identical(pi, _decoded(rel)[0], rel)
    pr, _ = _decoded(SAMPLE01[3])
    for rel in SAMPLE01[4:]:
        _assert_identical(pr, _decoded(rel)[0], rel)
    _assert_within(pi["points"], pr["points"], scale, "Eb015pi vs Eb015pr points")
    _assert_within(pi["residuals"], pr["residuals"], scale, "residuals")
    np.testing.assert_array_equal(pi["camera_masks"], pr["camera_masks"])
    np.testing.assert_allclose(pi["analogs"], pr["analogs"], rtol=1e-6, atol=1e-6)


def test_sample02_six_encodings_decode_alike() -> None:
    """4.1: pc_int == sgi_int and the three *_real files exactly; dec_int is not an exact
    twin: its coordinates differ from pc_int by up to one scale unit and 96 fourth words by
    one camera bit (ignore cameras), while its analog samples are identical; the integer
    files match the real ones within one scale unit (dec_int to 0.0002 mm)."""
    pc_int, scale = _decoded("c3d.org/sample_02/pc_int.c3d")
    _assert_identical(pc_int, _decoded("c3d.org/sample_02/sgi_int.c3d")[0], "sgi_int")
    pc_real, _ = _decoded("c3d.org/sample_02/pc_real.c3d")
    for rel in ("c3d.org/sample_02/sgi_real.c3d", "c3d.org/sample_02/dec_real.c3d"):
        _assert_identical(pc_real, _decoded(rel)[0], rel)
    dec_int, _ = _decoded("c3d.org/sample_02/dec_int.c3d")
    _assert_within(dec_int["points"], pc_int["points"], scale * 1.0001, "dec_int vs pc_int")
    _assert_within(dec_int["residuals"], pc_int["residuals"], scale * 1.0001, "residuals")
    np.testing.assert_array_equal(dec_int["analogs"], pc_int["analogs"])
    _assert_within(pc_int["points"], pc_real["points"], scale * 1.0001, "pc_int vs pc_real")
    # "times the scale they match the *_real files to 0.0002 mm" (+ float32 rounding)
    _assert_within(dec_int["points"], pc_real["points"], 2e-4 + 1e-4, "dec_int vs pc_real")
    np.testing.assert_array_equal(pc_int["camera_masks"], pc_real["camera_masks"])
    np.testing.assert_allclose(pc_int["analogs"], pc_real["analogs"], rtol=1e-6, atol=1e-6)


def test_sample08_five_files_give_identical_data() -> None:
    """10.2: EB015PI, TESTAPI..TESTDPI differ only in where the parameter section and the data
    start (blocks 2/11/2/7, data at 11/20): identical frame data."""
    names = ["EB015PI", "TESTAPI", "TESTBPI", "TESTCPI", "TESTDPI"]
    base, _ = _decoded(f"c3d.org/sample_08/{names[0]}.c3d")
    assert base["points"].shape[0] == 450
    for n in names[1:]:
        _assert_identical(base, _decoded(f"c3d.org/sample_08/{n}.c3d")[0], n)
