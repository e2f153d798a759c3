"""Lazy array slicing is numpy slicing (issue 3, "Must show" 3).

For every key hypothesis draws (ints, negative ints, slices with any step incl. negative,
integer arrays, boolean masks, tuples over the point / channel / axis dimensions,
Ellipsis, newaxis), ``lazy[key]`` must equal ``np.asarray(lazy)[key]`` exactly (values,
NaN positions, shape and dtype), and an out-of-range key must raise IndexError as numpy
does. The oracle is numpy applied to the fully read array, so this checks the index
translation of :class:`c3dlazy.arrays.LazyArray`, not the decode (tests/test_corpus_data.py
checks that).
"""

from __future__ import annotations

import os

import numpy as np
import pytest
from conftest import corpus_path, requires_corpus
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import c3dlazy

pytestmark = requires_corpus

# small files of each number format and storage (Intel int, DEC int, DEC real, MIPS real,
# an analog-only file, a points-only file)
FILES = [
    "c3d.org/sample_02/pc_int.c3d",
    "c3d.org/sample_01/Eb015vi.c3d",
    "c3d.org/sample_02/dec_real.c3d",
    "c3d.org/sample_02/sgi_real.c3d",
    "c3d.org/sample_30/emgwl.c3d",
    "c3d.org/sample_16/basketball.c3d",
]
ARRAYS = ["points", "residuals", "camera_masks", "analogs", "raw_analogs"]

_cache: dict[str, tuple[c3dlazy.C3DFile, dict[str, np.ndarray]]] = {}


def _file(rel: str):
    if rel not in _cache:
        f = c3dlazy.open(corpus_path(rel), mode="lenient")
        _cache[rel] = (f, {name: np.asarray(getattr(f, name)) for name in ARRAYS})
    return _cache[rel]


@pytest.fixture(scope="module", autouse=True)
def _close_all():
    yield
    for f, _ in _cache.values():
        f.close()
    _cache.clear()


# --------------------------------------------------------------------------- key strategies
def _slices(n: int):
    bound = st.one_of(st.none(), st.integers(-n - 3, n + 3))
    step = st.one_of(st.none(), st.integers(-7, 7).filter(bool))
    return st.builds(slice, bound, bound, step)


def _int_arrays(n: int, ndim_max: int = 2):
    if n == 0:
        return st.just(np.zeros(0, dtype=np.int64))
    return st.one_of(
        st.lists(st.integers(-n, n - 1), max_size=8).map(lambda v: np.array(v, dtype=np.int64)),
        st.lists(st.integers(-n, n - 1), min_size=1, max_size=6).map(list),   # plain list
        st.lists(st.integers(0, n - 1), min_size=4, max_size=4).map(
            lambda v: np.array(v, dtype=np.int32).reshape(2, 2)) if ndim_max > 1 else st.nothing(),
    )


def _bool_masks(n: int):
    """Boolean masks of length n (drawn via a seed and a density, so any n works)."""
    return st.builds(lambda seed, p: np.random.default_rng(seed).random(n) < p,
                     st.integers(0, 2 ** 32 - 1), st.sampled_from([0.0, 0.05, 0.5, 1.0]))


def _axis_key(n: int, *, arrays: bool = True):
    parts = [st.integers(-n, n - 1) if n else st.nothing(), _slices(n)]
    if arrays:
        parts += [_int_arrays(n),
                  _bool_masks(n)]
    return st.one_of(*parts)


@st.composite
def keys(draw, shape: tuple[int, ...]):
    """A valid numpy key for ``shape`` (the first axis always gets a component)."""
    k0 = draw(_axis_key(shape[0]))
    rest = []
    n_inner = draw(st.integers(0, len(shape) - 1))
    for ax in range(1, 1 + n_inner):
        rest.append(draw(_axis_key(shape[ax])))
    key = [k0, *rest]
    if draw(st.booleans()) and len(key) < len(shape):
        # Ellipsis somewhere (covering the unindexed axes)
        pos = draw(st.integers(1, len(key)))
        key.insert(pos, Ellipsis)
    if draw(st.integers(0, 5)) == 0:
        key.insert(draw(st.integers(0, len(key))), None)    # newaxis
    if len(key) == 1 and draw(st.booleans()):
        return key[0]
    return tuple(key)


@st.composite
def leading_ellipsis_keys(draw, shape):
    """Keys that start with Ellipsis / index the last axes only (axis 0 comes from '...')."""
    tail = [draw(_axis_key(shape[-1], arrays=True))]
    return (Ellipsis, *tail)


def _check(lazy, full: np.ndarray, key) -> None:
    try:
        want = full[key]
    except IndexError:
        with pytest.raises(IndexError):
            lazy[key]
        return
    got = lazy[key]
    got = np.asarray(got)
    assert got.shape == want.shape, f"key {key!r}: shape {got.shape} vs {want.shape}"
    assert got.dtype == want.dtype, f"key {key!r}"
    np.testing.assert_array_equal(got, want, err_msg=f"key {key!r}")


# modest by default (the whole run stays fast); C3DLAZY_HYPOTHESIS_EXAMPLES=500 for a deep run
_N = int(os.environ.get("C3DLAZY_HYPOTHESIS_EXAMPLES", "40"))
SETTINGS = settings(max_examples=_N, deadline=None, derandomize=_N <= 40,
                    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])


@pytest.mark.parametrize("name", ARRAYS)
@pytest.mark.parametrize("rel", FILES)
@SETTINGS
@given(data=st.data())
def test_random_keys_match_numpy(rel: str, name: str, data) -> None:
    f, full = _file(rel)
    lazy = getattr(f, name)
    key = data.draw(st.one_of(keys(lazy.shape), leading_ellipsis_keys(lazy.shape)), label="key")
    _check(lazy, full[name], key)


@pytest.mark.parametrize("rel", FILES)
def test_shape_dtype_len(rel: str) -> None:
    f, full = _file(rel)
    F, P, A, S = f.frame_count, f.point_count, f.analog_channel_count, f.analog_samples_per_frame
    expect = {"points": ((F, P, 3), np.float32), "residuals": ((F, P), np.float32),
              "camera_masks": ((F, P), np.uint8), "analogs": ((F * S, A), np.float32)}
    for name, (shape, dtype) in expect.items():
        lazy = getattr(f, name)
        assert lazy.shape == shape and full[name].shape == shape, name
        assert lazy.dtype == dtype == full[name].dtype, name
        assert len(lazy) == shape[0] and lazy.ndim == len(shape), name
        assert lazy.size == int(np.prod(shape)) and lazy.nbytes == lazy.size * lazy.dtype.itemsize
    raw = f.raw_analogs
    assert raw.shape == (F * S, A)
    assert raw.dtype == (np.float32 if f.storage == "float" else np.int16)


@pytest.mark.parametrize("name", ARRAYS)
def test_out_of_range_raises_indexerror_like_numpy(name: str) -> None:
    f, arrays = _file("c3d.org/sample_02/pc_int.c3d")
    lazy, full = getattr(f, name), arrays[name]
    n = lazy.shape[0]
    bad = [n, -n - 1, 10 ** 9, [0, n], np.array([-n - 1]), (0, lazy.shape[1]),
           (slice(None), -lazy.shape[1] - 1), np.ones(n + 1, dtype=bool),
           (0, 0, 0, 0), (Ellipsis, Ellipsis), 1.5, "x"]
    for key in bad:
        with pytest.raises(IndexError):
            full[key]
        with pytest.raises(IndexError):
            lazy[key]


def test_examples_from_the_issue() -> None:
    f, full = _file("c3d.org/sample_02/pc_int.c3d")
    P = f.point_count
    for key in [5, -1, slice(10, 20), slice(None, None, -1), slice(80, 3, -9),
                (slice(None), 0), (slice(None), 0, 2), (-1, -1, -1), (Ellipsis, 1),
                ([3, 1, 3], slice(2, 5)), ([0, 1], [2, 3]), (slice(0, 4), [1, 0], 2),
                (np.arange(89) % 3 == 0, Ellipsis), ([[0, 1], [2, 3]], 0),
                (slice(None), np.arange(P) % 2 == 1), (None, 3), (3, None, 1)]:
        _check(f.points, full["points"], key)
    for key in [(slice(None), 3), (slice(0, 40, 4), [0, 15]), (-5, Ellipsis)]:
        _check(f.analogs, full["analogs"], key)
        _check(f.raw_analogs, full["raw_analogs"], key)


def test_iteration_and_asarray() -> None:
    f, full = _file("c3d.org/sample_02/dec_real.c3d")
    rows = list(f.residuals)
    assert len(rows) == f.frame_count
    np.testing.assert_array_equal(np.stack(rows), full["residuals"])
    np.testing.assert_array_equal(np.asarray(f.points, dtype=np.float64),
                                  full["points"].astype(np.float64))
    np.testing.assert_array_equal(f.points.read(), full["points"])
