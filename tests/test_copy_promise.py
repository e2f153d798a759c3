"""The writer's promise on every file the reader opens (issue 15): copy() writes an identical
file or raises a named C3DError, never a ValueError; the two ValueError kinds found on corpus
mutants are regression inputs; a property test over mutants counts the outcomes."""

from __future__ import annotations

import collections
import io
import json
import random
import warnings
from pathlib import Path

import numpy as np
import pytest
from conftest import CORPUS, corpus_files
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import c3dlazy
from fuzz import copy_promise, mutate
from fuzz.promise import PromiseBroken

REPO = Path(__file__).resolve().parent.parent
REGRESSIONS = sorted((REPO / "fuzz" / "regressions").glob("copy-*.bin"))
SMALL = [p for p in corpus_files() if p.stat().st_size <= 300_000]
REQUIRES_CORPUS = pytest.mark.skipif(not SMALL, reason=f"corpus folder {CORPUS} is absent")
COUNTS: collections.Counter = collections.Counter()


def test_copy_regressions_are_present():
    assert {p.name for p in REGRESSIONS} >= {"copy-dims-over-7.bin",
                                              "copy-labels-record-65032.bin",
                                              "copy-zero-frames-points-conflict.bin"}


@pytest.mark.parametrize("path", REGRESSIONS, ids=[p.stem for p in REGRESSIONS])
def test_copy_regression_copies_losslessly_or_raises_the_named_error(path):
    data = path.read_bytes()
    with c3dlazy.open(data, mode="lenient"):               # the reader accepts the input
        pass
    outcome = copy_promise.check_copy(data)                 # identical copy, or a C3DError
    assert outcome in ("copied", "refused:UNREPRESENTABLE")
    if path.stem == "copy-dims-over-7":
        assert outcome == "copied"                          # lossless: written as it is
        out = io.BytesIO()
        c3dlazy.copy(data, out)
        with c3dlazy.open(out.getvalue(), mode="lenient") as g:
            assert g.parameters["POINT:RATE"].dims == (1,) * 8
            assert float(np.ravel(g.parameters["POINT:RATE"].value)[0]) == 25.0
    if path.stem == "copy-labels-record-65032":
        with pytest.raises(c3dlazy.UnrepresentableError) as info:
            c3dlazy.copy(data, io.BytesIO())
        assert info.value.where == "POINT:LABELS"
        assert "65032 bytes" in str(info.value) and "32767" in str(info.value)
        assert not isinstance(info.value, ValueError)


def test_zero_frame_copy_keeps_the_point_count_the_reader_decided():
    """A corpus mutant without frames whose POINT:USED and header word 2 disagree; the reader
    settles it from the file size (21 points), which the copy, holding no frame bytes, cannot
    repeat: the copy states the decision (header word 2 and POINT:USED). The copy before
    issue 15 re-opened with 0 points."""
    data = (REPO / "fuzz" / "regressions" / "copy-zero-frames-points-conflict.bin").read_bytes()
    with c3dlazy.open(data, mode="lenient") as f:
        assert f.frame_count == 0
        assert "POINTS_CONFLICT" in {d.code for d in f.diagnostics}
        assert int(f["POINT:USED"]) != f.header.point_count
        decided = f.point_count
    assert decided == 21
    out = io.BytesIO()
    c3dlazy.copy(data, out)
    with c3dlazy.open(out.getvalue(), mode="lenient") as g:
        assert g.point_count == decided
        assert g.header.point_count == decided and int(g["POINT:USED"]) == decided
        assert np.asarray(g.points[:]).shape == (0, decided, 3)
    assert copy_promise.check_copy(data) == "copied"


def test_value_error_stays_for_bad_arguments():
    data = (REPO / "c3dlazy" / "data" / "sample.c3d").read_bytes()
    with pytest.raises(ValueError, match="processor"):
        c3dlazy.copy(data, io.BytesIO(), processor="vax")
    with pytest.raises(TypeError):
        c3dlazy.copy(data, 42)


def _mutant(seed: int) -> bytes:
    rng = random.Random(seed)
    data = rng.choice(SMALL).read_bytes()
    for _ in range(rng.randint(1, 3)):
        data, _ = mutate.mutate(data, rng)
    return data


@pytest.fixture(scope="module", autouse=True)
def _record_counts():
    yield
    if COUNTS:
        text = json.dumps(dict(COUNTS), sort_keys=True)
        print(f"\ncopy property test outcomes: {text}")
        work = REPO / "fuzz" / "work"
        work.mkdir(parents=True, exist_ok=True)
        (work / "copy-property-counts.json").write_text(text + "\n")


@REQUIRES_CORPUS
@settings(max_examples=300, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.too_slow])
@given(st.integers(0, 2 ** 32 - 1))
def test_copy_promise_over_corpus_mutants(seed):
    warnings.simplefilter("ignore")
    data = _mutant(seed)
    COUNTS["inputs"] += 1
    try:
        outcome = copy_promise.check_copy(data)
    except PromiseBroken:
        COUNTS["broken"] += 1
        raise
    COUNTS[outcome.split(":")[0]] += 1
    if outcome.startswith("refused"):
        COUNTS[outcome] += 1


@REQUIRES_CORPUS
def test_property_counts_show_copies_and_refusals():
    """Runs after the property test (file order): most lenient-accepted mutants copy."""
    if not COUNTS["inputs"]:
        pytest.fail("the property test did not run before this one")
    accepted = COUNTS["copied"] + COUNTS["refused"]
    assert COUNTS["inputs"] == accepted + COUNTS["rejected"]
    assert COUNTS["copied"] >= 0.9 * accepted, dict(COUNTS)
