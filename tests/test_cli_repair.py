"""``c3dlazy repair IN OUT``: OUT opens strict, without warn/error diagnostics, with the data
of IN read leniently; each fix printed; failures are one line and leave no OUT behind."""

from __future__ import annotations

import numpy as np
import pytest
from clitools import one_line_error, run
from conftest import corpus_path

import c3dlazy
from c3dlazy.sample import SAMPLE_PATH

NEEDS_REPAIR = ["c3d.org/sample_13/Dance.c3d", "misc/short-copy.c3d"]



def arrays(path, mode: str) -> dict:
    with c3dlazy.open(path, mode=mode) as f:
        return {"points": np.asarray(f.points), "residuals": np.asarray(f.residuals),
                "analogs": np.asarray(f.analogs), "labels": f.point_labels,
                "rate": f.point_rate, "serious": [d.code for d in f.diagnostics
                                                  if d.severity.value in ("warn", "error")]}


def assert_same_data(got: dict, want: dict) -> None:
    for key in ("points", "residuals", "analogs"):
        a, b = got[key], want[key]
        assert a.shape == b.shape, key
        np.testing.assert_array_equal(np.isnan(a), np.isnan(b), err_msg=key)
        np.testing.assert_allclose(a[~np.isnan(a)], b[~np.isnan(b)], rtol=1e-6, atol=1e-6,
                                   err_msg=key)
    assert got["labels"] == want["labels"] and got["rate"] == want["rate"]


@pytest.mark.parametrize("rel", NEEDS_REPAIR)
def test_repair_gives_a_strict_clean_file_with_equal_data(tmp_path, rel) -> None:
    src = corpus_path(rel)
    before = arrays(src, "lenient")
    assert before["serious"], "the corpus file should need repair"
    out = tmp_path / "fixed.c3d"
    proc = run("repair", src, out)
    assert proc.returncode == 0, proc.err
    lines = proc.out.splitlines()
    fixes = [line.split()[1] for line in lines if line.startswith("fixed ")]
    assert set(before["serious"]) <= set(fixes), proc.out     # each problem reported fixed
    assert lines[-1].startswith(f"{src} -> {out}: ") and f"{len(fixes)} fix" in lines[-1]
    after = arrays(out, "strict")                   # opens strict: raises on any error
    assert after["serious"] == []
    assert_same_data(after, before)
    check = run("validate", "--strict", out)
    assert check.returncode == 0, check.out


def test_repair_to_another_processor_and_from_standard_input(tmp_path) -> None:
    src = corpus_path(NEEDS_REPAIR[0])
    out = tmp_path / "dec.c3d"
    assert run("repair", src, out, "--processor", "dec").returncode == 0
    with c3dlazy.open(out, mode="strict") as f:
        assert f.processor == "dec"
    assert_same_data(arrays(out, "strict"), arrays(src, "lenient"))
    piped = tmp_path / "piped.c3d"
    proc = run("repair", "-", piped, input=SAMPLE_PATH.read_bytes())
    assert proc.returncode == 0, proc.err
    assert_same_data(arrays(piped, "strict"), arrays(SAMPLE_PATH, "lenient"))


def test_repair_failures_are_one_line_and_leave_nothing(tmp_path) -> None:
    bad = tmp_path / "bad.c3d"
    bad.write_bytes(b"\x02\x51" + bytes(510))
    out = tmp_path / "out.c3d"
    one_line_error(run("repair", bad, out), str(bad), "[NOT_C3D]")
    one_line_error(run("repair", tmp_path / "missing.c3d", out), str(tmp_path / "missing.c3d"),
                   "no such file")
    one_line_error(run("repair", SAMPLE_PATH, tmp_path / "no" / "dir" / "x.c3d"),
                   str(tmp_path / "no" / "dir" / "x.c3d"), "cannot write there")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.c3d"]    # no OUT, no temp
