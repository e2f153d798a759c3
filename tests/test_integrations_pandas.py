"""pandas: f.to_dataframe(...) equals the lazy arrays, reads only the frames asked for."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

pd = pytest.importorskip("pandas")

from conftest import corpus_files, corpus_id, corpus_path, requires_corpus  # noqa: E402
from integ_capture import (  # noqa: E402
    RATE,
    S,
    data_reads,
    expected_analogs,
    expected_points,
    record_sources,
    write_capture,
)

import c3dlazy  # noqa: E402

WALK = "c3d.org/sample_00/Motion Analysis Corporation/Walk1.c3d"   # 11 repeated point labels


def _readable(p: Path) -> bool:
    try:
        with c3dlazy.open(p, mode="lenient"):
            return True
    except c3dlazy.C3DError:
        return False


@requires_corpus
@pytest.mark.parametrize("path", [p for p in corpus_files() if _readable(p)], ids=corpus_id)
def test_corpus_frames_equal_the_lazy_arrays(path: Path) -> None:
    with c3dlazy.open(path, mode="lenient") as f:
        F, P, A, S_ = f.frame_count, f.point_count, f.analog_channel_count, \
            f.analog_samples_per_frame
        pts = f.to_dataframe("points")
        assert pts.shape == (F, 3 * P)
        # NaN positions included: assert_array_equal treats NaN == NaN position by position
        np.testing.assert_array_equal(pts.to_numpy().reshape(F, P, 3), f.points[:])
        np.testing.assert_array_equal(f.to_dataframe("residuals").to_numpy(), f.residuals[:])
        # the index: seconds i / rate and the capture frame number first_frame + i
        i = np.arange(F)
        np.testing.assert_allclose(pts.index.get_level_values("time"), i / f.point_rate)
        np.testing.assert_array_equal(pts.index.get_level_values("frame"), i + f.first_frame)
        assert list(pts.columns.get_level_values("label")[::3]) == f.point_labels
        if A:
            ana = f.to_dataframe("analogs")
            np.testing.assert_array_equal(ana.to_numpy(), f.analogs[:])
            n = np.arange(F * S_)
            np.testing.assert_allclose(ana.index.get_level_values("time"), n / f.analog_rate)
            np.testing.assert_array_equal(ana.index.get_level_values("frame"),
                                          n // S_ + f.first_frame)
            assert list(ana.columns) == f.analog_labels
            assert ana.attrs["units"] == f.analog_units
        if F > 3 and P > 1:       # a slice of frames and labels
            a, b = F // 3, F // 3 + max(1, F // 4)
            labels = [f.point_labels[P - 1], f.point_labels[0]]
            sub = f.to_dataframe("points", frames=slice(a, b), labels=[P - 1, 0])
            np.testing.assert_array_equal(sub.to_numpy().reshape(b - a, 2, 3),
                                          f.points[a:b][:, [P - 1, 0]])
            assert list(sub.columns.get_level_values("label")[::3]) == labels


@requires_corpus
def test_repeated_labels_are_kept_apart() -> None:
    with c3dlazy.open(corpus_path(WALK), mode="lenient") as f:
        labels = f.point_labels
        dup = sorted({x for x in labels if labels.count(x) > 1})
        assert dup, "the corpus file repeats labels"
        df = f.to_dataframe("points")
        assert df.shape[1] == 3 * f.point_count          # nothing merged
        assert df.attrs["duplicate_labels"] == dup
        where = [i for i, x in enumerate(labels) if x == dup[0]]
        sel = f.to_dataframe("points", labels=[dup[0]])   # every point of that name
        np.testing.assert_array_equal(sel.to_numpy().reshape(f.frame_count, len(where), 3),
                                      f.points[:][:, where])


def test_repeated_labels_generated(tmp_path: Path) -> None:
    path = write_capture(tmp_path / "dup.c3d", 50, 3, labels=["A", "B", "A"])
    with c3dlazy.open(path) as f:
        df = f.to_dataframe("points")
        assert list(df.columns.get_level_values("label")) == ["A"] * 3 + ["B"] * 3 + ["A"] * 3
        # the two "A" points are points 0 and 2: y holds the point index
        got = f.to_dataframe("points", labels=["A"])
        np.testing.assert_array_equal(got.xs("y", axis=1, level="axis").to_numpy()[1],
                                      [0.0, 2.0])
        assert df.attrs["duplicate_labels"] == ["A"]
        with pytest.raises(KeyError, match="'C'"):
            f.to_dataframe("points", labels=["C"])


def test_generated_values_index_and_laziness(tmp_path: Path, monkeypatch) -> None:
    P, F = 8, 30000
    path = write_capture(tmp_path / "gen.c3d", F, P)
    made = record_sources(monkeypatch)
    with c3dlazy.open(path) as f:
        D, FB = f.layout.data_offset, f.layout.frame_bytes
        f.calibration  # noqa: B018 - the analog calibration samples the first frames once
        src = made[-1]
        src.reads.clear()
        a, b = 12000, 13000
        df = f.to_dataframe("points", frames=slice(a, b), labels=["P003", "P005"])
        expect = expected_points(a, b, P)[:, [2, 4]]
        np.testing.assert_array_equal(df.to_numpy().reshape(b - a, 2, 3), expect)
        np.testing.assert_allclose(df.index.get_level_values("time"), np.arange(a, b) / RATE)
        np.testing.assert_array_equal(df.index.get_level_values("frame"), np.arange(a, b) + 1)
        reads = data_reads(src.reads, D)
        assert reads and all(D + a * FB <= o and o + n <= D + b * FB for o, n in reads)
        assert sum(n for _, n in reads) == (b - a) * FB
        src.reads.clear()
        ana = f.to_dataframe("analogs", frames=[b, a], labels=["A002"])
        rows = np.r_[b * S:(b + 1) * S, a * S:(a + 1) * S]
        np.testing.assert_array_equal(ana.to_numpy()[:, 0], expected_analogs(0, F * S)[rows, 1])
        np.testing.assert_array_equal(ana.index.get_level_values("frame"),
                                      np.repeat([b + 1, a + 1], S))
        reads = data_reads(src.reads, D)
        assert sum(n for _, n in reads) == 2 * FB


def test_bad_arguments(tmp_path: Path) -> None:
    path = write_capture(tmp_path / "s.c3d", 10, 2)
    with c3dlazy.open(path) as f:
        with pytest.raises(ValueError):
            f.to_dataframe("forces")
        with pytest.raises(IndexError):
            f.to_dataframe(frames=[10])
        with pytest.raises(TypeError):
            f.to_dataframe(frames=[0.5])
        assert f.to_dataframe(frames=slice(8, 2)).shape == (0, 6)
        assert f.to_dataframe(frames=-1).index.get_level_values("frame").tolist() == [10]
