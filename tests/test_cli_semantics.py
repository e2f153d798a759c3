"""``c3dlazy info`` lists events and plates; ``c3dlazy export --force-platforms`` adds the
plate outputs to the analog rows (issue 13). In-process through ``c3dlazy.cli.main``."""

from __future__ import annotations

import json

import numpy as np
import pytest
from conftest import corpus_path

import c3dlazy
from c3dlazy.cli import main


def test_info_lists_events_and_plates(capsys) -> None:
    path = str(corpus_path("c3d.org/sample_03/gait-pig-nz.c3d"))
    assert main(["info", path]) == 0
    out = capsys.readouterr().out
    assert "events      7" in out and "Right Foot Strike" in out and "frame 77" in out
    assert "plates      3" in out and "channels [13, 14, 15, 16, 17, 18]  usable" in out
    assert main(["info", "--json", path]) == 0
    rec = json.loads(capsys.readouterr().out)
    assert len(rec["events"]) == 7 and len(rec["force_platforms"]) == 3


def test_info_lists_unusable_plates_in_both_modes(capsys) -> None:
    # CHANNEL (6, 4) for two type-3 plates: C3D-FORMAT.md 9.2 row 33, strict warns too
    path = str(corpus_path("c3d.org/sample_11/evart.c3d"))
    for mode in (["--strict"], []):
        assert main(["info", *mode, path]) == 0
        out = capsys.readouterr().out
        assert "plates      4" in out
        assert "1  type 3  channels []  unusable: CHANNEL declared [6, 4]" in out
        assert "2  type 3  channels []  unusable: CHANNEL declared [6, 4]" in out
        assert "3  type 4  channels [13, 14, 15, 16, 17, 18]  usable" in out
        assert "WARN  FP_PARAM_MISSING" in out


def test_info_shows_a_strict_refusal_of_a_view(tmp_path, capsys) -> None:
    from test_verdict import reserved_operand_views_file
    path = tmp_path / "reserved.c3d"
    path.write_bytes(reserved_operand_views_file())
    assert main(["info", "--strict", str(path)]) == 0
    out = capsys.readouterr().out
    assert "events      [DEC_RESERVED_OPERAND]" in out
    assert "plates      [DEC_RESERVED_OPERAND]" in out
    assert main(["info", str(path)]) == 0                   # lenient: NaN, reported
    out = capsys.readouterr().out
    assert "events      1" in out and "frame -" in out
    assert "plates      1" in out and "unusable" in out


@pytest.mark.parametrize("to", ["csv", "npz", "parquet"])
def test_export_force_platforms(tmp_path, capsys, to: str) -> None:
    if to == "parquet":
        pytest.importorskip("pyarrow")
    pd = pytest.importorskip("pandas")
    path = corpus_path("c3d.org/sample_10/TYPE-3.c3d")
    out = tmp_path / f"t.{to}"
    assert main(["export", str(path), "-o", str(out), "--force-platforms",
                 "--analogs", "FZ1"]) == 0
    with c3dlazy.open(path) as f:
        plates = f.force_platforms
        want = np.concatenate([np.concatenate(
            [np.asarray(getattr(fp, k)) for k in ("forces", "moments", "center_of_pressure",
                                                  "free_moment")], axis=1) for fp in plates],
            axis=1).astype(np.float32)
        names = [f"FP{i}_{q}" for i in range(1, 5) for q in
                 ("Fx", "Fy", "Fz", "Mx", "My", "Mz", "COPx", "COPy", "COPz", "Tx", "Ty", "Tz")]
        fz1 = np.asarray(f.analogs[:, f.analog_labels.index("FZ1")])
    if to == "npz":
        z = np.load(out)
        assert list(z["force_platform_columns"]) == names
        got = z["force_platforms"]
        np.testing.assert_array_equal(z["analogs"][:, 0], fz1)
    else:
        table = tmp_path / f"t.analogs.{to}"
        df = pd.read_csv(table) if to == "csv" else pd.read_parquet(table)
        assert list(df.columns) == ["sample", "frame", "time", "FZ1", *names]
        got = df[names].to_numpy(np.float32)
        np.testing.assert_array_equal(df["FZ1"].to_numpy(np.float32), fz1)
        meta = json.loads((tmp_path / "t.meta.json").read_text()) if to == "csv" else None
        if meta is not None:
            assert [p["type"] for p in meta["force_platforms"]] == [3, 3, 2, 2]
    assert got.shape == want.shape
    np.testing.assert_array_equal(np.isnan(got), np.isnan(want))
    np.testing.assert_array_equal(got[~np.isnan(got)], want[~np.isnan(want)])
