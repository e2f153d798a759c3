"""``c3dlazy export``: CSV, Parquet and NPZ round trips (NaN where invalid) through the
installed entry point, selections, metadata, and bounded peak memory on a large file."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from clitools import one_line_error, run
from conftest import corpus_path

import c3dlazy
from c3dlazy.sample import SAMPLE_PATH

pd = pytest.importorskip("pandas")
pq = pytest.importorskip("pyarrow.parquet")


def reference(path: Path) -> dict:
    """The arrays the reader gives (lenient), to compare the exports with."""
    with c3dlazy.open(path, mode="lenient") as f:
        return {"points": np.asarray(f.points), "analogs": np.asarray(f.analogs),
                "labels": [s.strip() for s in f.point_labels],
                "channels": [s.strip() for s in f.analog_labels],
                "first": f.first_frame, "rate": f.point_rate, "arate": f.analog_rate,
                "S": f.analog_samples_per_frame, "units": f.analog_units}


def point_columns(df, labels: list[str]) -> np.ndarray:
    """(frames, points, 3) from LABEL_x/_y/_z columns."""
    cols = [f"{lab}_{a}" for lab in labels for a in "xyz"]
    return df[cols].to_numpy(np.float32).reshape(len(df), len(labels), 3)


def check_points(df, ref: dict, lo: int = 0, hi: int | None = None) -> None:
    hi = len(ref["points"]) if hi is None else hi
    want = ref["points"][lo:hi]
    got = point_columns(df, ref["labels"])
    assert got.shape == want.shape
    np.testing.assert_array_equal(np.isnan(got), np.isnan(want))
    np.testing.assert_array_equal(got[~np.isnan(got)], want[~np.isnan(want)])
    i = np.arange(lo, hi)
    np.testing.assert_array_equal(df["frame"].to_numpy(), i + ref["first"])
    np.testing.assert_allclose(df["time"].to_numpy(), i / ref["rate"], rtol=1e-12)


def check_analogs(df, ref: dict) -> None:
    got = df[ref["channels"]].to_numpy(np.float32)
    np.testing.assert_array_equal(got, ref["analogs"])
    s = np.arange(len(ref["analogs"]))
    np.testing.assert_array_equal(df["sample"].to_numpy(), s)
    np.testing.assert_array_equal(df["frame"].to_numpy(), s // ref["S"] + ref["first"])
    np.testing.assert_allclose(df["time"].to_numpy(), s / ref["arate"], rtol=1e-12)


def test_sample_has_invalid_points_to_round_trip() -> None:
    assert np.isnan(reference(SAMPLE_PATH)["points"]).any()


@pytest.mark.parametrize("source", ["sample", "c3d.org/sample_01/Eb015pr.c3d"])
def test_csv_round_trip(tmp_path, source) -> None:
    path = SAMPLE_PATH if source == "sample" else corpus_path(source)
    ref = reference(path)
    out = tmp_path / "t.csv"
    proc = run("export", path, "--to", "csv", "-o", out)
    assert proc.returncode == 0, proc.err
    assert proc.out.split() == [str(out), str(tmp_path / "t.analogs.csv"),
                                str(tmp_path / "t.meta.json")]
    check_points(pd.read_csv(out), ref)
    check_analogs(pd.read_csv(tmp_path / "t.analogs.csv"), ref)
    meta = json.loads((tmp_path / "t.meta.json").read_text())
    assert meta["point_rate"] == ref["rate"] and meta["analog_rate"] == ref["arate"]
    assert [a["unit"] for a in meta["analogs"]] == ref["units"]
    assert meta["parameters"]["POINT:RATE"]["value"] == [ref["rate"]] or \
        meta["parameters"]["POINT:RATE"]["value"] == ref["rate"]


@pytest.mark.parametrize("source", ["sample", "c3d.org/sample_02/dec_real.c3d"])
def test_parquet_round_trip(tmp_path, source) -> None:
    path = SAMPLE_PATH if source == "sample" else corpus_path(source)
    ref = reference(path)
    out = tmp_path / "t.parquet"
    assert run("export", path, "-o", out).returncode == 0
    table = pq.read_table(out)
    check_points(table.to_pandas(), ref)
    check_analogs(pq.read_table(tmp_path / "t.analogs.parquet").to_pandas(), ref)
    meta = json.loads(table.schema.metadata[b"c3dlazy"])
    assert [p["label"].strip() for p in meta["points"]] == ref["labels"]
    assert "POINT:LABELS" in meta["parameters"] and meta["processor"] in ("intel", "dec")


def test_npz_round_trip_and_selection(tmp_path) -> None:
    ref = reference(SAMPLE_PATH)
    out = tmp_path / "all.npz"
    assert run("export", SAMPLE_PATH, "-o", out).returncode == 0
    with np.load(out) as z:
        np.testing.assert_array_equal(z["points"], ref["points"])     # NaN == NaN here
        np.testing.assert_array_equal(z["analogs"], ref["analogs"])
        assert list(z["point_labels"]) == ref["labels"]
        assert list(z["analog_labels"]) == ref["channels"]
        np.testing.assert_array_equal(z["frame"], np.arange(200) + ref["first"])
        assert json.loads(str(z["metadata"]))["frames"] == {"start": 0, "stop": 200}
    part = tmp_path / "part.npz"
    proc = run("export", SAMPLE_PATH, "-o", part, "--frames", "10:50", "--points",
               ref["labels"][4], ref["labels"][0], "--analogs", ref["channels"][1])
    assert proc.returncode == 0, proc.err
    S = ref["S"]
    with np.load(part) as z:
        np.testing.assert_array_equal(z["points"], ref["points"][10:50][:, [4, 0]])
        np.testing.assert_array_equal(z["analogs"], ref["analogs"][10 * S:50 * S, [1]])
        np.testing.assert_array_equal(z["analog_sample"], np.arange(10 * S, 50 * S))
        assert list(z["point_labels"]) == [ref["labels"][4], ref["labels"][0]]


def test_selection_of_a_missing_label_is_one_line(tmp_path) -> None:
    proc = run("export", SAMPLE_PATH, "-o", tmp_path / "x.csv", "--points", "NOPE")
    one_line_error(proc, str(SAMPLE_PATH), "no point labelled 'NOPE'")
    assert not (tmp_path / "x.csv").exists()


def test_truncated_stream_exports_what_arrived(tmp_path) -> None:
    data = SAMPLE_PATH.read_bytes()
    cut = data[: len(data) // 2]
    out = tmp_path / "cut.npz"
    assert run("export", "-", "-o", out, input=cut).returncode == 0
    with c3dlazy.open(cut, mode="lenient") as f:
        want = np.asarray(f.points)
    with np.load(out) as z:
        assert 0 < len(z["points"]) < 200
        np.testing.assert_array_equal(z["points"], want[: len(z["points"])])
    strict = run("export", "--strict", "-", "-o", tmp_path / "s.npz", input=cut)
    one_line_error(strict, "<stdin>", "[TRUNCATED]")


# --------------------------------------------------------------------------- memory
P, A, S = 8, 8, 10


def generate(path: Path, frames: int) -> None:
    """A float capture from c3dlazy.Writer in 50k-frame pieces (bounded memory)."""
    step = 50_000
    with c3dlazy.Writer(path, n_points=P, n_analog=A, analog_samples_per_frame=S,
                        point_rate=100.0) as w:
        for lo in range(0, frames, step):
            m = min(step, frames - lo)
            t = (np.arange(lo, lo + m) / 100.0)[:, None, None]
            pts = (100 * np.sin(t + np.arange(P)[None, :, None] + np.arange(3))).astype("f4")
            pts[::97, 0] = np.nan
            an = np.sin(np.arange(lo * S, (lo + m) * S) / 1000.0)[:, None].astype("f4")
            w.write_frames(pts, analogs=np.repeat(an, A, axis=1))


CHILD = """
import sys
import pyarrow.parquet
from c3dlazy.cli import main
if sys.argv[1] != "idle":
    assert main(sys.argv[1:]) == 0
print(next(int(l.split()[1]) // 1024 for l in open("/proc/self/status")
           if l.startswith("VmHWM:")))
"""


def peak_mb(*argv: str) -> int:
    """Peak RSS (VmHWM, MiB) of a fresh interpreter running ``c3dlazy ARGV``."""
    out = subprocess.run([sys.executable, "-c", CHILD, *argv], check=True, capture_output=True,
                         text=True, timeout=600).stdout
    return int(out.split()[-1])


def test_export_peak_memory_is_bounded(tmp_path) -> None:
    small, large = tmp_path / "small.c3d", tmp_path / "large.c3d"
    generate(small, 100_000)                     # 45 MB
    generate(large, 400_000)                     # 180 MB: 4x the data
    frame_bytes = (4 * P + A * S) * 4
    # what the tables hold: per frame frame+time+xyz, per analog sample sample+frame+time+A
    table_mb = 400_000 * ((16 + 12 * P) + S * (24 + 4 * A)) / 2**20
    idle = peak_mb("idle")
    figures = {}
    for to in ("parquet", "npz"):
        p_small = peak_mb("export", str(small), "-o", str(tmp_path / f"s.{to}"))
        p_large = peak_mb("export", str(large), "-o", str(tmp_path / f"l.{to}"))
        figures[to] = (p_small, p_large)
        assert p_large - p_small < 24, (to, p_small, p_large)     # does not grow with size
        assert p_large - idle < 160, (to, idle, p_large)
        assert p_large - idle < table_mb / 2
        for f in tmp_path.glob(f"[sl].*{to}"):
            f.unlink()
    print(f"\nexport peak RSS MiB (idle {idle}; file {large.stat().st_size / 2**20:.0f} MiB, "
          f"{frame_bytes} B/frame, {table_mb:.0f} MiB of table values): {figures}")
