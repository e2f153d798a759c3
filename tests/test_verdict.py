"""Verdict records: valid / warnings / invalid, and the batch exit status."""

from __future__ import annotations

from c3dlazy import verdict
from c3dlazy.sample import SAMPLE_PATH

KEYS = {"file", "verdict", "mode", "frames", "frames_read", "points", "analog_channels",
        "diagnostics", "error", "seconds"}


def test_sample_is_valid() -> None:
    rec = verdict.validate(SAMPLE_PATH, mode="strict")
    assert set(rec) == KEYS
    assert rec["verdict"] == "valid" and rec["error"] is None
    assert rec["frames"] == rec["frames_read"] == 200 and rec["points"] == 6


def test_truncated_file_gives_warnings_in_lenient_and_invalid_in_strict() -> None:
    data = SAMPLE_PATH.read_bytes()
    cut = data[: len(data) // 2]
    rec = verdict.validate(cut, mode="lenient")
    assert rec["verdict"] == "warnings"
    assert 0 < rec["frames_read"] < 200
    assert any(d["code"] == "TRUNCATED" and d["severity"] == "error" for d in rec["diagnostics"])
    strict = verdict.validate(cut, mode="strict")
    assert strict["verdict"] == "invalid" and strict["error"]["code"] == "TRUNCATED"


def test_unreadable_inputs_are_invalid_not_exceptions(tmp_path) -> None:
    assert verdict.validate(tmp_path / "missing.c3d")["error"]["code"] == "NOT_FOUND"
    assert verdict.validate(b"\x02\x51" + bytes(510))["error"]["code"] == "NOT_C3D"


def test_exit_status_is_the_worst_verdict() -> None:
    assert verdict.exit_status([]) == 0
    assert verdict.exit_status(["valid", "valid"]) == 0
    assert verdict.exit_status(["valid", "warnings"]) == 1
    assert verdict.exit_status(["warnings", "invalid", "valid"]) == 2


def test_summary_counts_valid_samples_per_point() -> None:
    rec = verdict.summarise(SAMPLE_PATH)
    counts = {d["label"]: d["valid"] for d in rec["valid_samples"]}
    assert counts["RANK"] == 200 - 8          # the sample occludes RANK for 8 frames
    assert counts["HEAD"] == 200
    assert rec["frames_read"] == 200 and rec["verdict"] == "valid"


def test_info_record_lists_events_and_plates() -> None:
    import json

    from conftest import corpus_path

    import c3dlazy
    from c3dlazy.verdict import info_record
    with c3dlazy.open(corpus_path("c3d.org/sample_03/gait-pig-nz.c3d")) as f:
        rec = json.loads(json.dumps(info_record(f), allow_nan=False))
    assert [e["frame"] for e in rec["events"]][:2] == [77, 158]    # round(t*120)+1-300
    assert [(p["type"], p["channels"][:2], p["usable"]) for p in rec["force_platforms"]] == [
        (2, [1, 2], True), (2, [7, 8], True), (2, [13, 14], True)]
    with c3dlazy.open(corpus_path("c3d.org/sample_11/evart.c3d"), mode="strict") as f:
        rec = info_record(f)
    assert rec["force_platforms"]["error"]["code"] == "FP_PARAM_MISSING"
