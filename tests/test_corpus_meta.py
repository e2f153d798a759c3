"""Header and parameters of every corpus file against expected/*.json (issue 2, "Must show" 1-2).

The expected files were produced by two independent readers (ezc3d, py-c3d) plus the
generating tool's own struct decode ("raw"). Where the readers agree (``agree: true``)
their value is the oracle. Where they disagree, or only one reader (or none) read the
file, the value C3D-FORMAT.md prescribes is asserted; each such rule is commented with
the section that decides it. Nothing here compares c3dlazy with itself except the
cross-format twins (part 2), which compare files with each other.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from conftest import corpus_files, corpus_id, corpus_path, expected_for, requires_corpus

import c3dlazy

pytestmark = requires_corpus

FILES = corpus_files()
IDS = [corpus_id(p) for p in FILES]

RTOL = 1e-5   # the JSON rounds floats to 6 significant digits


# --------------------------------------------------------------------------- helpers
def _open(path: Path, mode: str = "lenient") -> c3dlazy.C3DFile:
    return c3dlazy.open(path, mode=mode)


def _clean(s: str) -> str:
    """C3D-FORMAT.md 3.9: cut at the first NUL, then drop trailing spaces (keep leading)."""
    return s.split("\0", 1)[0].rstrip(" ")


def _as_float(v):
    if isinstance(v, str):   # the JSON writes NaN / Infinity as strings
        return float(v.replace("Infinity", "inf"))
    return float(v)


def _our_flat(p: c3dlazy.Parameter) -> list:
    v = p.value
    if p.type_code == -1:
        return [v] if isinstance(v, str) else list(v)
    return np.ravel(np.asarray(v), order="F").tolist()


def _assert_value(p: c3dlazy.Parameter, expected: list, why: str) -> None:
    ours = _our_flat(p)
    if p.type_code == -1:
        assert ours == [_clean(s) for s in expected], f"{p.key} ({why})"
        return
    assert len(ours) == len(expected), \
        f"{p.key}: {len(ours)} values, expected {len(expected)} ({why})"
    if not expected:
        return
    np.testing.assert_allclose(np.asarray(ours, dtype=np.float64),
                               np.asarray([_as_float(x) for x in expected], dtype=np.float64),
                               rtol=RTOL, atol=0, equal_nan=True, err_msg=f"{p.key} ({why})")


def _assert_dims(p: c3dlazy.Parameter, dims: list, *, ezc3d_only: bool, why: str) -> None:
    if ezc3d_only and list(dims) == [1]:
        # ezc3d reports a scalar (d = 0) as dims [1] (expected notes); with ezc3d as the only
        # source a stored [1] and a stored scalar cannot be told apart. Both mean one element
        # (C3D-FORMAT.md 3.8).
        assert p.dims in ((), (1,)), f"{p.key}: dims {p.dims} ({why})"
        return
    assert list(p.dims) == list(dims), f"{p.key}: dims {p.dims}, expected {dims} ({why})"


def _exact_group(f: c3dlazy.C3DFile, name: str) -> c3dlazy.Group | None:
    """Group by its exact (upper-cased) name, without the lenient six-character fallback."""
    key = name.upper().rstrip(" ")
    return f.groups[key] if key in set(f.groups) else None


def _expected_group_name(g: dict) -> str:
    # The expected files name a group that only parameters refer to "#<id>"; the reader keeps
    # such orphans in a synthetic group __GROUP_<id>__ (C3D-FORMAT.md 3.11).
    if g["name"].startswith("#"):
        return f"__GROUP_{g['id']}__"
    return g["name"]


# Entries whose spec-correct value differs from every source in the JSON, with the reason.
# key: (file, "GROUP:PARAM") -> what must hold instead.
ABSENT_BY_SPEC = {
    # The raw dump keeps EVENT:LABELS although its 192 value bytes run into the data section
    # at block 12 (both copies of the data start say 12). C3D-FORMAT.md 3.5 / 3.12 (d): stop at
    # the data start and discard the partial record.
    ("c3d.org/sample_18/bad_parameter_section.c3d", "EVENT:LABELS"),
}


# (file, "GROUP:PARAM") -> spec-correct description where the raw dump read a foreign byte.
DESCRIPTION_BY_SPEC = {
    # POINT:LABELS has no description-length byte: its offset (462) ends exactly at the value
    # end, so the raw dump takes the next record's name-length byte (1) as a length and reads
    # "\x01DESCRIPTION". C3D-FORMAT.md 3.5: follow the offset; the description is the bytes
    # between data end and offset target, here none.
    ("c3d.org/sample_29/Facial-Sing.c3d", "POINT:LABELS"): "",
}


# ----------------------------------------------------------------------- 1a. lenient vs expected
@pytest.mark.parametrize("path", FILES, ids=IDS)
def test_lenient_header_matches_expected(path: Path) -> None:
    exp = expected_for(path)
    assert exp is not None, "every corpus file has an expected JSON"
    with _open(path) as f:
        h = f.header
        ours = {
            "processor": f.processor,
            "points_per_frame": h.point_count,
            "analog_values_per_frame_total": h.analog_per_frame,
            "analog_samples_per_channel_per_frame": h.analog_samples_per_frame,
            "first_frame": h.first_frame,
            "last_frame": h.last_frame,
            "scale_factor": h.scale,
            "data_start_block": h.data_start,
            "point_rate": h.frame_rate,
            # the expected value is "header word 10 x point rate"
            "analog_rate": h.analog_samples_per_frame * h.frame_rate,
            "parameter_block": h.parameter_block,
        }
        assert h.processor == f.processor
        checked = 0
        for field, e in exp["header"].items():
            if e.get("agree") is True:
                want, why = e["value"], "both readers agree"
            elif e.get("agree") is False:
                # ezc3d replaces header words with values derived from the parameters; the
                # Header object holds the words *as stored* (C3D-FORMAT.md 2.4: keep both), which
                # is what the reader matching the raw bytes reports.
                assert e.get("matches_raw") in ("py_c3d", "ezc3d"), (field, e)
                want, why = e[e["matches_raw"]], f"stored word ({e['matches_raw']} = raw)"
            elif "value" in e:
                want, why = e["value"], f"only {e.get('source')} read it"
            elif "raw" in e:
                # neither reader opened the file: the generator's own struct decode of the
                # stored header word (independent of c3dlazy) is the stated value.
                want, why = e["raw"], "raw decode (no reader)"
            else:
                # misc/simple.c3d: processor byte 0, no oracle. C3D-FORMAT.md 3.1: lenient mode
                # guesses and reports the guess.
                assert field == "processor"
                assert "PROC_GUESSED" in [d.code for d in f.diagnostics]
                continue
            got = ours[field]
            if isinstance(want, float) or isinstance(got, float):
                assert math.isclose(got, _as_float(want), rel_tol=RTOL, abs_tol=1e-30), \
                    (field, got, want, why)
            else:
                assert got == want, (field, got, want, why)
            checked += 1
        assert checked >= 10
        # header events: min(word 151, 18) entries (C3D-FORMAT.md 2.2)
        raw = exp.get("raw", {}).get("header", {})
        if "n_events" in raw:
            assert h.event_count == raw["n_events"]
            assert len(h.events) == min(raw["n_events"], 18)


def _expected_param(p: dict) -> tuple[dict, str]:
    """Pick the spec-correct fields of one expected parameter entry -> (fields, why)."""
    out: dict = {"type": p["type"], "dimensions": p["dimensions"],
                 "description": p.get("description")}
    src = tuple(p.get("read_by", ()))
    out["ezc3d_only"] = src == ("ezc3d",)
    if p["agree"] is True:
        out["value"] = p["value"]
        return out, "both readers agree"
    if "differs" not in p:
        # Only one reader returned it (the other stopped early: py-c3d trusts the block count,
        # ezc3d stops at BKIN's 163-byte description), or neither did ("source": "raw", the
        # generator's own walk). The records exist in the file, so a walk that follows
        # C3D-FORMAT.md 3.12 (block count only a hint, unsigned description lengths) reads them.
        out["value"] = p["value"]
        return out, f"single source {p.get('source') or p.get('only_in') or src}"
    # Both readers read it and disagree.
    matches = p.get("matches_raw")
    if matches is None:
        # BKINtechnologies EXPERIMENT:SESSION: ezc3d's description carries the next record's
        # bytes ("\n\x07ACTIVE_ARM%"), i.e. it reads past the 163-byte length (3.4: unsigned);
        # py-c3d reads exactly 163 bytes. Only the description differs.
        assert p["differs"] == ["description"], p
        out["description"] = p["py_c3d"]["description"]
        return out, "description length is unsigned (3.4)"
    if "value" in p["differs"]:
        if p.get("value_nul_stripped") is not None:
            # ezc3d drops NULs, py-c3d keeps them: 3.9 says cut at the first NUL.
            out["value"] = p["value_nul_stripped"]
        else:
            # DEC 0.0 turned into -1.7e38 by py-c3d (4.2: e == 0, s == 0 is zero), ezc3d
            # rewriting counts (POINT:FRAMES, ANALOG:USED) or dropping BKIN's arrays: the reader
            # that matches the stored bytes is right.
            out["value"] = p["raw_value"]
    reader = matches[0] if len(matches) == 1 else None
    for fld in ("dimensions", "description"):
        if fld in p["differs"]:
            assert reader is not None, p
            out[fld] = p[reader][fld] if fld in p[reader] else out[fld]
    return out, f"disagreement resolved by the stored bytes ({matches})"


@pytest.mark.parametrize("path", FILES, ids=IDS)
def test_lenient_parameters_match_expected(path: Path) -> None:
    exp = expected_for(path)
    fid = corpus_id(path)
    with _open(path) as f:
        seen: set[str] = set()
        for g in exp["parameters"]["groups"]:
            gname = _expected_group_name(g)
            grp = _exact_group(f, gname)
            if not g.get("in_file", True):
                # ezc3d adds mandatory groups/parameters that are not in the file (placeholders
                # for unused ids, POINT/ANALOG/FORCE_PLATFORM defaults): a reader of the file
                # must not invent them, so they are skipped and, if the group is entirely
                # invented, asserted absent.
                if grp is None:
                    continue
            else:
                assert grp is not None, f"group {gname} missing"
                if "id" in g and not g["name"].startswith("#"):
                    assert g["id"] in grp.ids, (gname, g["id"], grp.ids)
                if g["name"].startswith("#"):
                    assert grp.synthetic
                both = set(g.get("read_by", ())) == {"ezc3d", "py_c3d"}
                if both and g.get("description") is not None:
                    assert grp.description == _clean(g["description"]), gname
            for p in g["parameters"]:
                key = f"{gname.upper()}:{p['name'].upper().rstrip(' ')}"
                pname = p["name"].upper().rstrip(" ")
                present = grp is not None and pname in grp.parameters
                if not p["in_file"]:
                    # ezc3d-added parameter (see above): must not appear unless the file
                    # really has one of that name (then the entry would be in_file: true).
                    assert not present, f"{key} is not in the file but was reported"
                    continue
                if (fid, key) in ABSENT_BY_SPEC:
                    assert not present, f"{key} must be dropped (see ABSENT_BY_SPEC)"
                    continue
                assert present, f"{key} missing"
                ours = grp.parameters[pname]
                want, why = _expected_param(p)
                assert ours.type_code == want["type"], (key, ours.type_code, want["type"])
                _assert_dims(ours, want["dimensions"], ezc3d_only=want["ezc3d_only"], why=why)
                if "value" in want:
                    _assert_value(ours, want["value"], why)
                if (fid, key) in DESCRIPTION_BY_SPEC:
                    want["description"] = DESCRIPTION_BY_SPEC[(fid, key)]
                if want["description"] is not None:
                    assert ours.description == _clean(want["description"]), (key, why)
                if "raw_occurrences" in p:
                    # bigparlove.c3d: a name repeated in one group. C3D-FORMAT.md 3.11: last one
                    # wins, all earlier ones kept in .duplicates, reported.
                    dups = [d for d in f.parameter_index.duplicates if d.key == ours.key]
                    assert len(dups) == p["raw_occurrences"] - 1, key
                    allvals = p["raw_values_all_occurrences"]
                    _assert_value(ours, allvals[-1], "last occurrence wins")
                    earlier = sorted(dups, key=lambda q: q.offset)
                    for d, v in zip(earlier, allvals[:-1], strict=False):
                        _assert_value(d, v, "earlier occurrence")
                seen.add(key)
        # Reverse direction: every parameter the reader reports is one the oracle knows
        # (nothing invented, nothing read from padding or data).
        known = {f"{_expected_group_name(g).upper()}:{p['name'].upper().rstrip(' ')}"
                 for g in exp["parameters"]["groups"] for p in g["parameters"] if p["in_file"]}
        ours_keys = set(f.parameters)
        assert ours_keys <= known, sorted(ours_keys - known)[:10]
        assert seen == known - {k for (fi, k) in ABSENT_BY_SPEC if fi == fid}


# --------------------------------------------------------------------------- 1b. strict mode
@pytest.mark.parametrize("path", FILES, ids=IDS)
def test_strict_opens_or_raises_c3derror(path: Path) -> None:
    try:
        with _open(path, "strict") as f:
            assert f.mode == "strict"
            _ = [p.value for p in f.parameters.values()]
    except c3dlazy.C3DError as exc:
        # a C3DError subclass with a real diagnostic code; "INTERNAL" would be a reader bug
        # surfaced as C3DError by open()
        assert exc.code and exc.code != "INTERNAL", exc


# Files that strict mode must refuse, with the error class and code C3D-FORMAT.md prescribes.
STRICT_REFUSES = {
    # 3.6 rule 3 / 9.2 #14: the last record (EVENT:LABELS) is cut by the data start.
    "c3d.org/sample_18/bad_parameter_section.c3d": (c3dlazy.InvalidParameterError,
                                                    "PARAM_DATA_TRUNCATED"),
    # 3.1 / 9.2 #4: processor byte 0.
    "misc/simple.c3d": (c3dlazy.InvalidHeaderError, "PROC_UNKNOWN"),
}


@pytest.mark.parametrize("rel", sorted(STRICT_REFUSES))
def test_strict_refuses_damaged_files(rel: str) -> None:
    cls, code = STRICT_REFUSES[rel]
    with pytest.raises(cls) as info:
        _open(corpus_path(rel), "strict")
    assert info.value.code == code
    # ... while lenient mode opens them and records the same code
    with _open(corpus_path(rel)) as f:
        assert code in [d.code for d in f.diagnostics]


# --------------------------------------------------------------------------- 2. format twins
def _params(path: Path) -> tuple[dict, c3dlazy.Header]:
    with _open(path, "strict") as f:
        out = {}
        for k, p in f.parameters.items():
            v = p.value
            out[k] = (p.type_code, p.dims, v if p.type_code == -1 else np.array(v, copy=True))
        return out, f.header


def _assert_same_parameters(a: Path, b: Path, *, allow: dict | None = None) -> None:
    """Equal keys, types, dims and values (reals within float32 rounding).

    ``allow`` maps a key to a callable (value_a, value_b) -> bool for parameters that differ
    for a documented reason.
    """
    allow = allow or {}
    pa, _ = _params(a)
    pb, _ = _params(b)
    assert set(pa) == set(pb), set(pa) ^ set(pb)
    for k in pa:
        (ta, da, va), (tb, db, vb) = pa[k], pb[k]
        assert (ta, da) == (tb, db), (k, ta, da, tb, db)
        if k in allow:
            assert allow[k](va, vb), (k, va, vb)
        elif ta == -1:
            assert va == vb, k
        elif ta == 4:
            # float32 rounding: one ulp of a float32
            np.testing.assert_allclose(va, vb, rtol=2.0 ** -23, atol=0, err_msg=k)
        else:
            np.testing.assert_array_equal(va, vb, err_msg=k)


def _opposite_scale(va, vb) -> bool:
    # Integer and float files store the same magnitude; the sign selects the storage
    # (C3D-FORMAT.md 5.2), so POINT:SCALE is the one parameter that must differ.
    return float(va) > 0 > float(vb) and math.isclose(float(va), -float(vb), rel_tol=2.0 ** -23)


SAMPLE01 = ["c3d.org/sample_01/Eb015" + s for s in
            ("pi.c3d", "si.c3d", "vi.c3d", "pr.c3d", "sr.c3d", "vr.c3d")]
SAMPLE02 = ["c3d.org/sample_02/" + s for s in
            ("pc_int.c3d", "sgi_int.c3d", "dec_int.c3d", "pc_real.c3d", "sgi_real.c3d",
             "dec_real.c3d")]


@pytest.mark.parametrize("other", SAMPLE01[1:])
def test_sample01_formats_give_equal_parameters(other: str) -> None:
    ref = corpus_path(SAMPLE01[0])
    allow = {"POINT:SCALE": _opposite_scale} if other.endswith("r.c3d") else {}
    _assert_same_parameters(ref, corpus_path(other), allow=allow)
    with _open(corpus_path(other)) as f:
        assert f.processor == {"p": "intel", "s": "mips", "v": "dec"}[Path(other).name[5]]


@pytest.mark.parametrize("other", SAMPLE02[1:])
def test_sample02_formats_give_equal_parameters(other: str) -> None:
    ref = corpus_path(SAMPLE02[0])
    allow = {"POINT:SCALE": _opposite_scale} if "_real" in other else {}
    _assert_same_parameters(ref, corpus_path(other), allow=allow)


def test_sample02_real_files_are_exact_twins() -> None:
    a = corpus_path("c3d.org/sample_02/pc_real.c3d")
    for other in ("sgi_real.c3d", "dec_real.c3d"):
        _assert_same_parameters(a, corpus_path("c3d.org/sample_02/" + other))


def test_sample02_dec_int_header_differs_as_documented() -> None:
    # C3D-FORMAT.md 4.1: dec_int.c3d is not an exact twin; its header holds 8 events instead
    # of 9 and word 148 is 0 instead of 1000. Everything else in the header agrees.
    _, hp = _params(corpus_path("c3d.org/sample_02/pc_int.c3d"))
    _, hd = _params(corpus_path("c3d.org/sample_02/dec_int.c3d"))
    assert len(hp.events) == 9 and len(hd.events) == 8
    assert hp.label_range_key == 1000 and hd.label_range_key == 0
    for fld in ("point_count", "analog_per_frame", "first_frame", "last_frame", "data_start",
                "analog_samples_per_frame"):
        assert getattr(hp, fld) == getattr(hd, fld), fld
    assert math.isclose(hp.scale, hd.scale, rel_tol=2.0 ** -23)
    assert math.isclose(hp.frame_rate, hd.frame_rate, rel_tol=2.0 ** -23)


SAMPLE08 = ["c3d.org/sample_08/" + s for s in
            ("EB015PI.c3d", "TESTAPI.c3d", "TESTBPI.c3d", "TESTCPI.c3d", "TESTDPI.c3d")]


@pytest.mark.parametrize("other", SAMPLE08[1:])
def test_sample08_files_give_equal_parameters(other: str) -> None:
    # The five files place the parameter section at blocks 2/2/11/2/7 and the data at
    # 11/11/20/20/20 (C3D-FORMAT.md 10.2): POINT:DATA_START must follow the data, so it is
    # compared with each file's own header word 9; every other parameter is identical.
    _, h_other = _params(corpus_path(other))
    allow = {"POINT:DATA_START": lambda va, vb: int(vb) == h_other.data_start}
    _assert_same_parameters(corpus_path(SAMPLE08[0]), corpus_path(other), allow=allow)
    with _open(corpus_path(other)) as f:
        blocks = {"EB015PI": (2, 11), "TESTAPI": (2, 11), "TESTBPI": (11, 20),
                  "TESTCPI": (2, 20), "TESTDPI": (7, 20)}[Path(other).stem]
        assert (f.header.parameter_block, f.header.data_start) == blocks
