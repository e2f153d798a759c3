"""xarray backend: lazily indexed variables equal to the lazy arrays; Dask chunks read only
their frames; netCDF and Zarr round trips; the ``engine="c3dlazy"`` entry point."""

from __future__ import annotations

import json
import pickle
import subprocess
import sys
import tomllib
import tracemalloc
import warnings
from pathlib import Path

import numpy as np
import pytest

xr = pytest.importorskip("xarray")
pytest.importorskip("dask")

from conftest import REPO, corpus_files, corpus_id, corpus_path, requires_corpus  # noqa: E402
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
from c3dlazy.integrations.xarray_backend import C3DBackendEntrypoint  # noqa: E402
from c3dlazy.verdict import jsonable  # noqa: E402

ENGINE = C3DBackendEntrypoint
BAD_PARAMS = "c3d.org/sample_18/bad_parameter_section.c3d"   # strict refuses, lenient reads
ROUND_TRIP = ["c3d.org/sample_00/Motion Analysis Corporation/Walk1.c3d",   # repeated labels
              "c3d.org/sample_02/dec_int.c3d",                             # DEC integer
              "c3d.org/sample_16/golf.c3d",                                # no analog channels
              "c3d.org/sample_30/emgwl.c3d"]                               # no points


def _readable(p: Path) -> bool:
    try:
        with c3dlazy.open(p, mode="lenient"):
            return True
    except c3dlazy.C3DError:
        return False


def _open(path, **kw):
    return xr.open_dataset(path, engine=ENGINE, mode=kw.pop("mode", "lenient"), **kw)


@requires_corpus
@pytest.mark.parametrize("path", [p for p in corpus_files() if _readable(p)], ids=corpus_id)
def test_corpus_variables_equal_the_lazy_arrays(path: Path) -> None:
    with c3dlazy.open(path, mode="lenient") as f, _open(path) as ds:
        F, P, A = f.frame_count, f.point_count, f.analog_channel_count
        for name in ("points", "residuals", "camera_masks"):
            np.testing.assert_array_equal(ds[name].values, getattr(f, name)[:])
            assert ds[name].dtype == getattr(f, name).dtype
        if A:
            np.testing.assert_array_equal(ds.analogs.values, f.analogs[:])
            np.testing.assert_allclose(ds.analog_time.values,
                                       np.arange(F * f.analog_samples_per_frame) / f.analog_rate)
        else:
            assert ds.analogs.size == 0 and ds.sizes["sample"] == 0
        assert ds.points.dims == ("frame", "point", "axis")
        assert ds.analogs.dims == ("sample", "channel")
        np.testing.assert_array_equal(ds.frame.values, np.arange(F) + f.first_frame)
        if F:
            np.testing.assert_allclose(ds.time.values, np.arange(F) / f.point_rate)
        assert list(ds.point.values) == f.point_labels      # repeated labels stay repeated
        assert list(ds.channel.values) == f.analog_labels
        assert list(ds.axis.values) == ["x", "y", "z"]
        if F > 4 and P > 2:
            a, b = F // 4, F // 2
            np.testing.assert_array_equal(ds.points.isel(frame=slice(a, b)).values,
                                          f.points[a:b])
            np.testing.assert_array_equal(ds.points.isel(frame=[b, a, a + 1], point=1).values,
                                          f.points[[b, a, a + 1], 1])
            np.testing.assert_array_equal(ds.points.isel(frame=a, axis=[2, 0]).values,
                                          f.points[a][:, [2, 0]])
            np.testing.assert_array_equal(ds.residuals[a:b:3, 1:].values, f.residuals[a:b:3, 1:])


@requires_corpus
def test_attributes_are_json_safe_and_complete() -> None:
    path = corpus_path(ROUND_TRIP[0])
    with c3dlazy.open(path, mode="lenient") as f, _open(path) as ds:
        for k, v in ds.attrs.items():
            assert isinstance(v, (str, int, float)) and not isinstance(v, bool), k
        params = json.loads(ds.attrs["c3d_parameters"])
        assert list(params) == list(f.parameters)
        assert params["POINT:RATE"]["value"] == jsonable(f["POINT:RATE"])
        assert params["POINT:LABELS"]["value"] == f.parameters["POINT:LABELS"].value
        assert json.loads(ds.attrs["c3d_interpretation"]) == jsonable(dict(f.interpretation))
        assert ds.attrs["point_rate"] == f.point_rate and ds.attrs["mode"] == "lenient"
        assert json.loads(ds.analogs.attrs["channel_units"]) == f.analog_units
        assert ds.points.attrs["units"] == f.point_units == "mm"


@requires_corpus
def test_mode_passes_through() -> None:
    path = corpus_path(BAD_PARAMS)
    with pytest.raises(c3dlazy.C3DError) as err:
        _open(path, mode="strict")
    assert err.value.code == "PARAM_DATA_TRUNCATED"
    with _open(path, mode="lenient") as ds, c3dlazy.open(path, mode="lenient") as f:
        assert ds.attrs["mode"] == "lenient"
        _ = (f.point_labels, f.analog_labels, f.point_descriptions, f.analog_descriptions,
             f.analog_units)          # what the dataset reads at open, reporting as it goes
        assert sorted(d["code"] for d in json.loads(ds.attrs["c3d_diagnostics"])) == \
            sorted(d.code for d in f.diagnostics)
        assert json.loads(ds.attrs["c3d_diagnostics"])
        np.testing.assert_array_equal(ds.points.values, f.points[:])


@requires_corpus
@pytest.mark.parametrize("rel", ROUND_TRIP)
def test_zarr_and_netcdf_round_trips(rel: str, tmp_path: Path) -> None:
    path = corpus_path(rel)
    with _open(path) as ds, _open(path, chunks={"frame": 50}) as dsc, \
            c3dlazy.open(path, mode="lenient") as f:
        if f.frame_count > 50:
            assert dsc.points.chunks[0][0] == 50 and dsc.residuals.chunks[0][0] == 50
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", message="Consolidated metadata")
            dsc.to_zarr(tmp_path / "c.zarr")
        dsc.to_netcdf(tmp_path / "c.nc")
        ref = ds.load()
        with xr.open_zarr(tmp_path / "c.zarr") as z:
            xr.testing.assert_identical(z.load(), ref)
            np.testing.assert_array_equal(z.points.values, f.points[:])   # NaN positions too
        with xr.open_dataset(tmp_path / "c.nc") as n:
            xr.testing.assert_identical(n.load(), ref)
            assert json.loads(n.attrs["c3d_parameters"]) == json.loads(ds.attrs["c3d_parameters"])


@pytest.fixture(scope="module")
def large_capture(tmp_path_factory) -> tuple[Path, int, int]:
    F, P = 200_000, 32                      # 200k frames x 536 bytes = 107 MB
    path = write_capture(tmp_path_factory.mktemp("xr") / "large.c3d", F, P)
    return path, F, P


def _layout(path: Path) -> tuple[int, int]:
    with c3dlazy.open(path) as f:
        return f.layout.data_offset, f.layout.frame_bytes


def _assert_only_frames(reads, D: int, FB: int, a: int, b: int) -> None:
    got = data_reads(reads, D)
    assert got, "no frame was read"
    for o, n in got:
        assert D + a * FB <= o and o + n <= D + b * FB, f"read {o}..{o + n} outside the slice"
    assert sum(n for _, n in got) == (b - a) * FB


def test_indexing_reads_only_those_frames(large_capture, monkeypatch) -> None:
    path, F, P = large_capture
    D, FB = _layout(path)
    made = record_sources(monkeypatch)
    a, b = 123_000, 124_000
    with xr.open_dataset(path, engine=ENGINE) as ds:
        assert ds.points.shape == (F, P, 3)
        tracemalloc.start()
        made[-1].reads.clear()
        got = ds.points[a:b].values
        peak = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
        np.testing.assert_array_equal(got, expected_points(a, b, P))
        _assert_only_frames(made[-1].reads, D, FB, a, b)
        # the variable is 77 MB; the slice 384 kB: memory stays near the slice
        assert peak < 8 * got.nbytes, f"peak {peak} bytes for a {got.nbytes}-byte slice"
        made[-1].reads.clear()
        np.testing.assert_array_equal(ds.time[a:b].values, np.arange(a, b) / RATE)
        np.testing.assert_array_equal(ds.residuals.isel(frame=slice(a, b), point=3).values,
                                      np.where(np.isnan(expected_points(a, b, P)[:, 3, 0]),
                                               np.nan, 0.0).astype(np.float32))
        _assert_only_frames(made[-1].reads, D, FB, a, b)


def test_dask_chunks_read_only_their_frames(large_capture, monkeypatch) -> None:
    path, F, P = large_capture
    D, FB = _layout(path)
    made = record_sources(monkeypatch)
    N = 1000
    with warnings.catch_warnings():
        warnings.simplefilter("error")      # the analog chunks align with the frame chunks
        ds = xr.open_dataset(path, engine=ENGINE, chunks={"frame": N}, analog_chunk_frames=N)
    with ds:
        assert ds.points.chunks[0] == (N,) * (F // N)
        assert ds.analogs.chunks[0] == (N * S,) * (F // N)
        k = 57
        tracemalloc.start()
        for src in made:
            src.reads.clear()
        got = ds.points.data.blocks[k].compute(scheduler="sync")
        peak = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
        np.testing.assert_array_equal(got, expected_points(k * N, (k + 1) * N, P))
        _assert_only_frames([r for src in made for r in src.reads], D, FB, k * N, (k + 1) * N)
        assert peak < 8 * got.nbytes + (4 << 20), f"peak {peak} for a {got.nbytes}-byte chunk"
        # analogs: the calibration samples the first frames once, then only the chunk's frames
        ds.analogs.data.blocks[0].compute(scheduler="sync")
        for src in made:
            src.reads.clear()
        got = ds.analogs.data.blocks[k].compute(scheduler="sync")
        np.testing.assert_array_equal(got, expected_analogs(k * N * S, (k + 1) * N * S))
        _assert_only_frames([r for src in made for r in src.reads], D, FB, k * N, (k + 1) * N)


def test_variables_pickle_as_a_path_and_reopen(large_capture) -> None:
    path, _, P = large_capture
    with xr.open_dataset(path, engine=ENGINE) as ds:
        blob = pickle.dumps(ds.points.variable)
        assert len(blob) < 4096 and str(path).encode() in blob    # no file bytes
    var = pickle.loads(blob)                                          # reopens by path
    np.testing.assert_array_equal(var[5:9].values, expected_points(5, 9, P))


def test_closed_dataset_refuses_reads(tmp_path: Path) -> None:
    path = write_capture(tmp_path / "s.c3d", 20, 2)
    ds = xr.open_dataset(path, engine=ENGINE)
    ds.close()
    with pytest.raises(c3dlazy.C3DError, match="closed"):
        ds.points.values  # noqa: B018
    with pytest.raises(TypeError):
        C3DBackendEntrypoint().open_dataset(path.read_bytes())
    assert C3DBackendEntrypoint().guess_can_open("x/TRIAL.C3D")
    assert not C3DBackendEntrypoint().guess_can_open("x/trial.nc")


def test_engine_name_resolves_through_the_declared_entry_point(tmp_path: Path) -> None:
    # the xarray.backends entry point as pyproject.toml declares it, registered through a
    # dist-info directory (what pip install writes), then used by name in a fresh process
    meta = tomllib.loads((REPO / "pyproject.toml").read_text())
    eps = meta["project"]["entry-points"]["xarray.backends"]
    info = tmp_path / "site" / "c3dlazy_ep-0.dist-info"
    info.mkdir(parents=True)
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: c3dlazy-ep\nVersion: 0\n")
    (info / "entry_points.txt").write_text(
        "[xarray.backends]\n" + "".join(f"{k} = {v}\n" for k, v in eps.items()))
    capture = write_capture(tmp_path / "ep.c3d", 30, 2)
    code = ("import sys; sys.path[:0] = [sys.argv[1], sys.argv[2]]\n"
            "import xarray as xr\n"
            "ds = xr.open_dataset(sys.argv[3], engine='c3dlazy', chunks={'frame': 10})\n"
            "print(ds.points.shape, ds.points.chunks[0], float(ds.points[7, 1, 0]))\n")
    out = subprocess.run([sys.executable, "-c", code, str(tmp_path / "site"), str(REPO),
                          str(capture)], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "(30, 2, 3) (10, 10, 10) 7.0"
