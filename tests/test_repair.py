"""repair(): a lenient read written back so that strict mode reads the same data, cleanly,
with each fix reported (issues 15 and 10 item 4)."""

from __future__ import annotations

import io

import numpy as np
import pytest
from conftest import CORPUS, corpus_files, corpus_id
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import c3dlazy
from c3dlazy.repair import Fix, RepairReport, repair
from c3dlazy.sample import SAMPLE_PATH
from fuzz import copy_regressions

CORPUS_FILES = corpus_files()
REQUIRES_CORPUS = pytest.mark.skipif(not CORPUS_FILES, reason=f"corpus folder {CORPUS} is absent")
SOURCE = CORPUS / copy_regressions.SOURCE

# Files whose lenient reading holds something the format cannot state in a strict-clean
# file: valid points whose fourth word is not a residual/camera word (W4_NONSTANDARD, a
# warning in both modes), read with an unknown (NaN) residual. repair writes residual 0
# and reports RESIDUAL_UNKNOWN; every other value must be equal.
UNKNOWN_RESIDUALS = {"c3d.org/sample_30/admarche2.c3d", "c3d.org/sample_30/marche281.c3d"}


def _bad(f) -> list:
    return [d for d in f.diagnostics if d.severity != c3dlazy.Severity.INFO]


def _events(f) -> list:
    return [(e.label, e.time, e.display) for e in f.header.events]


def assert_same_data(src, dst, unknown_residuals: bool = False) -> None:
    for attr in ("frame_count", "point_count", "analog_channel_count",
                 "analog_samples_per_frame", "point_rate", "analog_rate", "first_frame",
                 "point_labels", "analog_labels"):
        assert getattr(src, attr) == getattr(dst, attr), attr
    assert _events(src) == _events(dst)
    for attr in ("points", "camera_masks", "analogs", "residuals"):
        a, b = np.asarray(getattr(src, attr)[:]), np.asarray(getattr(dst, attr)[:])
        assert a.shape == b.shape and a.dtype == b.dtype, attr
        if attr == "residuals" and unknown_residuals:
            valid = ~np.isnan(np.asarray(src.points[:])).any(axis=2)
            unknown = np.isnan(a) & valid
            assert unknown.any()
            assert np.all(b[unknown] == 0)
            a, b = a[~unknown], b[~unknown]
        assert np.array_equal(a, b, equal_nan=a.dtype.kind == "f"), attr


def _repair_bytes(src, **kw) -> tuple[RepairReport, bytes]:
    out = io.BytesIO()
    report = repair(src, out, **kw)
    return report, out.getvalue()


@REQUIRES_CORPUS
@pytest.mark.parametrize("path", CORPUS_FILES, ids=corpus_id)
def test_every_corpus_file_repairs_strict_clean_with_equal_data(path):
    report, data = _repair_bytes(path)
    rel = corpus_id(path)
    with c3dlazy.open(data, mode="strict") as dst, c3dlazy.open(path, mode="lenient") as src:
        assert_same_data(src, dst, unknown_residuals=rel in UNKNOWN_RESIDUALS)
        assert not _bad(dst), _bad(dst)
        # every warn/error the lenient reading reported is among the fixes
        fixed = {(x.code, x.where) for x in report}
        assert {(d.code, d.where) for d in _bad(src)} <= fixed
    if rel in UNKNOWN_RESIDUALS:
        assert "RESIDUAL_UNKNOWN" in report.codes


@REQUIRES_CORPUS
@pytest.mark.parametrize("rel, codes", [
    ("c3d.org/sample_13/Dance.c3d", {"DATA_START_CONFLICT", "FRAMES_EXCEEDS_FILE"}),
    ("misc/short-copy.c3d", {"DATA_START_CONFLICT", "DESC_LENGTH_MISSING"}),
    ("c3d.org/sample_10/TYPE-2.C3D", {"ORPHAN_PARAM"}),
    ("c3d.org/sample_33/bigparlove.c3d", {"DUPLICATE_GROUP"}),
    ("c3d.org/sample_06/MACsample.c3d", {"SCALE_CONFLICT", "PARAM_BLOCK_COUNT_OVERLAPS_DATA"}),
])
def test_files_that_need_it_report_their_fixes(rel, codes):
    path = CORPUS / rel
    with c3dlazy.open(path, mode="lenient") as f:
        assert codes <= {d.code for d in _bad(f)}          # the input really needs them
    try:                                                   # strict mode is not clean on it
        with c3dlazy.open(path, mode="strict") as f:
            np.asarray(f.points[:])
            assert _bad(f)
    except c3dlazy.C3DError:
        pass
    report, data = _repair_bytes(path)
    assert codes <= set(report.codes)
    with c3dlazy.open(data, mode="strict") as g:
        assert not _bad(g)
        np.asarray(g.points[:])


@REQUIRES_CORPUS
def test_dance_header_and_parameters_agree_after_repair():
    _report, data = _repair_bytes(CORPUS / "c3d.org/sample_13/Dance.c3d")
    with c3dlazy.open(data, mode="strict") as g:
        assert g.frame_count == 499                         # C3D-FORMAT.md 6.3 table
        assert int(g["POINT:FRAMES"]) == 499
        assert g.header.last_frame - g.header.first_frame + 1 == 499
        assert int(g["POINT:DATA_START"]) == g.header.data_start


@REQUIRES_CORPUS
def test_orphans_keep_their_values_in_a_named_group():
    path = CORPUS / "c3d.org/sample_10/TYPE-2.C3D"
    with c3dlazy.open(path, mode="lenient") as f:
        orphans = {k: v for k, v in f.parameters.items() if k.startswith("__GROUP_")}
        assert orphans
        want = {k.split(":", 1)[1]: v.raw for k, v in orphans.items()}
        gid = next(iter(orphans.values())).record.group_id
    _report, data = _repair_bytes(path)
    with c3dlazy.open(data, mode="strict") as g:
        group = g.groups[f"ORPHAN{gid}"]
        assert {k: p.raw for k, p in group.parameters.items()} == want


@REQUIRES_CORPUS
@pytest.mark.parametrize("processor", ["intel", "dec", "mips"])
def test_repair_to_another_processor(processor):
    path = CORPUS / "c3d.org/sample_13/Dance.c3d"
    report, data = _repair_bytes(path, processor=processor)
    assert report.processor == processor
    with c3dlazy.open(data, mode="strict") as g, c3dlazy.open(path, mode="lenient") as f:
        assert g.processor == processor and not _bad(g)
        assert_same_data(f, g)


@REQUIRES_CORPUS
def test_dims_over_7_are_merged():
    # FORCE_PLATFORM:USED (group 3, not written by the writer itself) with 8 dimensions
    data = copy_regressions.dims_over_7(SOURCE.read_bytes(), gid=3, name="USED", typ=2,
                                        value=b"\x02\x00\x00\x00", dims=(2, 1, 1, 1, 1, 1, 1, 1))
    with c3dlazy.open(data, mode="lenient") as f:
        assert "PARAM_DIMS_OVER_7" in {d.code for d in f.diagnostics}
        want = np.asarray(f["FORCE_PLATFORM:USED"]).ravel(order="F")
    report, out = _repair_bytes(data)
    assert "PARAM_DIMS_OVER_7" in report.codes
    with c3dlazy.open(out, mode="strict") as g:
        p = g.parameters["FORCE_PLATFORM:USED"]
        assert len(p.dims) == 7 and np.prod(p.dims) == 2
        assert np.array_equal(np.asarray(p.value).ravel(order="F"), want)
        assert not _bad(g)


@REQUIRES_CORPUS
def test_oversized_record_is_split_into_continuations():
    # POINT:DESCRIPTIONS widened to 255 x 255 characters (65032 bytes, offset read unsigned)
    data = copy_regressions.long_char_record(SOURCE.read_bytes(), name="DESCRIPTIONS",
                                             prefix="D")
    with c3dlazy.open(data, mode="lenient") as f:
        want = f.parameter_index.strings("POINT:DESCRIPTIONS")
        assert len(want) == 255 and want[0] == "D00"
    with pytest.raises(c3dlazy.UnrepresentableError, match="POINT:DESCRIPTIONS"):
        c3dlazy.copy(data, io.BytesIO())
    report, out = _repair_bytes(data)
    assert "RECORD_TOO_LONG" in report.codes
    with c3dlazy.open(out, mode="strict") as g:
        assert "POINT:DESCRIPTIONS2" in g.parameters
        assert g.parameter_index.strings("POINT:DESCRIPTIONS") == want
        assert not _bad(g)


def test_report_repr_and_iteration():
    r = RepairReport("in.c3d", "out.c3d", 10, 2, 0, "intel", "float",
                     [Fix("DATA_START_CONFLICT", "header word 9", "x"),
                      Fix("ORPHAN_PARAM", "group id 7", "y")])
    text = repr(r)
    assert "'in.c3d' -> 'out.c3d'" in text and "2 fixes" in text
    assert "DATA_START_CONFLICT, ORPHAN_PARAM" in text and "intel/float" in text
    assert [f.code for f in r] == r.codes and len(r) == 2
    assert str(r.fixes[0]) == "DATA_START_CONFLICT header word 9: x"


def test_bad_arguments():
    with pytest.raises(ValueError, match="processor"):
        repair(SAMPLE_PATH, io.BytesIO(), processor="vax")
    with pytest.raises(TypeError):
        repair(SAMPLE_PATH, 42)


def test_repair_is_exported():
    assert c3dlazy.repair is repair
    assert c3dlazy.Fix is Fix and c3dlazy.RepairReport is RepairReport


# -- property: repair over corpus mutants ------------------------------------------------
SMALL = [p for p in CORPUS_FILES if p.stat().st_size <= 300_000]


def _mutant(seed: int) -> bytes:
    import random

    from fuzz import mutate
    rng = random.Random(seed)
    data = rng.choice(SMALL).read_bytes()
    for _ in range(rng.randint(1, 3)):
        data, _ = mutate.mutate(data, rng)
    return data


def _check_repair(data: bytes) -> str:
    """'rejected' (lenient open refuses), 'refused:CODE' (a C3DError) or 'clean'."""
    try:
        src = c3dlazy.open(data, mode="lenient")
    except c3dlazy.C3DError:
        return "rejected"
    with src:
        out = io.BytesIO()
        try:
            report = repair(data, out)
        except c3dlazy.C3DError as exc:
            assert exc.code != "INTERNAL", exc
            return f"refused:{exc.code}"
        rates_fixed = any(x.code == "RATE_INVALID" for x in report)
        with c3dlazy.open(out.getvalue(), mode="strict") as dst:
            np.asarray(dst.points[:]), np.asarray(dst.analogs[:])
            bad = [d for d in _bad(dst) if not (rates_fixed and d.code.startswith("RATE_"))]
            assert not bad, (bad, report)
            for attr in ("frame_count", "point_count", "analog_channel_count", "first_frame",
                         "point_labels", "analog_labels") + \
                    (() if rates_fixed else ("point_rate",)):
                assert getattr(src, attr) == getattr(dst, attr), attr
            if not rates_fixed:      # a derived analog rate is written as a float32 (module doc)
                assert np.float32(src.analog_rate) == np.float32(dst.analog_rate)
            assert _events(src) == _events(dst)
            for attr in ("points", "camera_masks", "analogs", "residuals"):
                try:
                    a = np.asarray(getattr(src, attr)[:])
                except c3dlazy.C3DError:
                    continue                   # unreadable source data: nothing to compare
                b = np.asarray(getattr(dst, attr)[:])
                if attr == "residuals" and "RESIDUAL_UNKNOWN" in report.codes:
                    keep = ~np.isnan(a)
                    a, b = a[keep], b[keep]
                assert a.dtype == b.dtype and a.shape == b.shape, attr
                assert np.array_equal(a, b, equal_nan=a.dtype.kind == "f"), attr
    return "clean"


REPAIR_COUNTS: dict[str, int] = {}


@pytest.mark.skipif(not SMALL, reason=f"corpus folder {CORPUS} is absent")
@settings(max_examples=150, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.too_slow])
@given(st.integers(0, 2 ** 32 - 1))
def test_repair_property_over_corpus_mutants(seed):
    import warnings
    warnings.simplefilter("ignore")
    outcome = _check_repair(_mutant(seed))
    key = outcome.split(":")[0]
    REPAIR_COUNTS[key] = REPAIR_COUNTS.get(key, 0) + 1
    REPAIR_COUNTS["inputs"] = REPAIR_COUNTS.get("inputs", 0) + 1


@pytest.mark.skipif(not SMALL, reason=f"corpus folder {CORPUS} is absent")
def test_repair_property_counts():
    if not REPAIR_COUNTS:
        pytest.fail("the property test did not run before this one")
    print(f"\nrepair property test outcomes: {REPAIR_COUNTS}")
    accepted = REPAIR_COUNTS.get("clean", 0) + REPAIR_COUNTS.get("refused", 0)
    assert REPAIR_COUNTS.get("clean", 0) >= 0.9 * accepted, REPAIR_COUNTS
