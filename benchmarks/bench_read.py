"""pytest-benchmark suite: c3dlazy reads next to the plain-numpy baseline on the same file.

    python -m pytest benchmarks/bench_read.py --benchmark-group-by=param:kind

Compare the ``numpy_baseline`` row of each group with the c3dlazy rows (ratios, not absolute
times: machines here are shared). ``benchmarks/compare.py`` prints the ratios directly.
"""

from __future__ import annotations

import os

import numpy as np
import pytest
from compare import baseline, make_file

import c3dlazy

pytest.importorskip("pytest_benchmark")

KINDS = ["intel-float", "intel-int", "mips-float", "dec-float", "dec-int"]
#: CI runs the suite in a quick mode (small files, one round) so that it cannot rot
MB = 2 if os.environ.get("C3DLAZY_BENCH_QUICK") else 64


@pytest.fixture(scope="module", params=KINDS)
def capture(request, tmp_path_factory):
    path = tmp_path_factory.mktemp("bench") / f"{request.param}.c3d"
    make_file(path, request.param, mb=MB)
    f = c3dlazy.open(path)
    yield request.param, path, f
    f.close()


def test_numpy_baseline(benchmark, capture):
    kind, path, f = capture
    benchmark.extra_info["kind"] = kind
    benchmark(baseline, path, f)


def test_read_points(benchmark, capture):
    kind, _path, f = capture
    benchmark.extra_info["kind"] = kind
    benchmark(np.asarray, f.points)


def test_read_analogs(benchmark, capture):
    kind, _path, f = capture
    benchmark.extra_info["kind"] = kind
    benchmark(np.asarray, f.analogs)


def test_iter_chunks(benchmark, capture):
    kind, _path, f = capture
    benchmark.extra_info["kind"] = kind
    benchmark(lambda: [None for _ in f.iter_chunks(frames=8192)])


def test_middle_slice(benchmark, capture):
    _kind, _path, f = capture
    mid = f.frame_count // 2
    benchmark(lambda: f.points[mid:mid + 1000])


def test_open(benchmark, capture):
    _kind, path, _f = capture
    benchmark(lambda: c3dlazy.open(path).close())
