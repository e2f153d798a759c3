"""The shipped sample file and the command line in-process (info, params, validate);
the installed entry point is tested in test_cli_entry.py and test_cli_batch.py."""

from __future__ import annotations

import json

import numpy as np

import c3dlazy
from c3dlazy.cli import main, sample_path
from c3dlazy.sample import SAMPLE_PATH, make_sample, sample_arrays


def test_shipped_sample_is_current(tmp_path) -> None:
    fresh = make_sample(tmp_path / "s.c3d")
    assert SAMPLE_PATH.read_bytes() == fresh.read_bytes(), \
        "c3dlazy/data/sample.c3d is stale: run python -m c3dlazy.sample"
    assert sample_path() == SAMPLE_PATH


def test_sample_decodes_to_the_written_arrays() -> None:
    pts, analogs = sample_arrays()
    with c3dlazy.open(SAMPLE_PATH, mode="strict") as f:
        got = np.asarray(f.points)
        assert got.shape == pts.shape
        np.testing.assert_array_equal(np.isnan(got), np.isnan(pts))
        ok = ~np.isnan(pts)
        assert np.max(np.abs(got[ok] - pts[ok])) <= 0.05 + 1e-6      # integer scale 0.1 / 2
        np.testing.assert_allclose(np.asarray(f.analogs), analogs, rtol=1e-6, atol=1e-6)
        assert [e.label for e in f.header.events] == ["RHS", "LHS"]
        assert f.point_labels == ["HEAD", "RSHO", "LSHO", "PELV", "RANK", "LANK"]


def test_info_text_and_json(capsys) -> None:
    assert main(["info", "--sample"]) == 0
    out = capsys.readouterr().out
    assert "frames      200" in out and "intel / int" in out
    assert main(["info", "--sample", "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["frames"] == 200 and info["points"] == 6 and info["analog_channels"] == 2
    assert info["interpretation"]["frame_count"] == 200


def test_params_json(capsys) -> None:
    assert main(["params", "--sample", "--json"]) == 0
    rows = {r["key"]: r for r in json.loads(capsys.readouterr().out)}
    assert rows["POINT:RATE"]["value"] == 100.0
    assert rows["POINT:LABELS"]["value"][:2] == ["HEAD", "RSHO"]


def test_validate_ok_and_failure(capsys, tmp_path) -> None:
    # issue 10 semantics: verdict valid/warnings/invalid, exit 0/1/2, one JSON line per input
    assert main(["validate", "--sample", "--json"]) == 0
    res = json.loads(capsys.readouterr().out)
    assert res["verdict"] == "valid" and res["frames_read"] == 200 and res["error"] is None
    bad = tmp_path / "bad.c3d"
    bad.write_bytes(b"\x02\x51" + bytes(510))
    assert main(["validate", str(bad), "--json"]) == 2
    res = json.loads(capsys.readouterr().out)
    assert res["verdict"] == "invalid" and res["error"]["code"] == "NOT_C3D"
    assert main(["info", str(bad)]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"c3dlazy: {bad}: [NOT_C3D]") and err.count("\n") == 1
