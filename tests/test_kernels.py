"""The compiled kernels (``c3dlazy._kernels``) decode exactly what the numpy path decodes.

The numpy path is the reference. Both are run on every corpus file, every saved fuzz
regression, mutants of the fuzz seeds, and blocks of random bit patterns in every number
format (every VAX exponent, every class of fourth word, odd strides and point counts):
values bit for bit (NaN payloads included), residuals, camera masks, diagnostics in order,
flag statistics and errors.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from conftest import CORPUS, corpus_files, corpus_id
from decodecheck import assert_same, everything

from c3dlazy import _accel, decode
from c3dlazy.errors import Diagnostics
from c3dlazy.numbers import ieee_to_vax, vax_to_ieee

REGRESSIONS = sorted((Path(__file__).resolve().parent.parent / "fuzz" / "regressions").glob("*"))

needs_kernels = pytest.mark.skipif(not _accel.available() and not os.environ.get("CI"),
                                   reason="c3dlazy._kernels is not built in this install")


@pytest.fixture
def paths():
    """``run(kernels: bool)`` switches the decode path for one test."""
    before = _accel.kernels() is not None

    def run(kernels: bool) -> None:
        _accel.use_kernels(kernels)

    yield run
    _accel.use_kernels(before)


def both(paths, fn):
    paths(False)
    reference = fn()
    paths(True)
    return reference, fn()


def test_ci_builds_the_kernels():
    """CI must test the kernels, not only the fallback: the build must have worked there."""
    if not os.environ.get("CI"):
        pytest.skip("only CI requires the build (a local install may lack a C compiler)")
    assert _accel.available(), "c3dlazy._kernels was not built: is a C compiler installed?"


def test_the_numpy_path_can_be_chosen_by_environment():
    code = "from c3dlazy import _accel; print(_accel.kernels() is None)"
    env = {**os.environ, "C3DLAZY_KERNELS": "numpy"}
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True,
                         text=True, check=True, cwd=Path(__file__).resolve().parent.parent)
    assert out.stdout.strip() == "True"


@needs_kernels
@pytest.mark.skipif(not CORPUS.is_dir(), reason=f"corpus not found at {CORPUS}")
@pytest.mark.parametrize("path", corpus_files(), ids=corpus_id)
def test_corpus_files_decode_the_same(path, paths):
    assert_same(*both(paths, lambda: everything(path, "lenient")))


@needs_kernels
@pytest.mark.parametrize("path", REGRESSIONS, ids=lambda p: p.name)
@pytest.mark.parametrize("mode", ["strict", "lenient"])
def test_hostile_inputs_decode_the_same(path, mode, paths):
    data = path.read_bytes()
    assert_same(*both(paths, lambda: everything(data, mode)))


@needs_kernels
def test_mutants_decode_the_same(paths):
    """200 mutation chains of the fuzz seeds, both modes (``fuzz.kernel_mutants``)."""
    from fuzz import kernel_mutants
    with_points = kernel_mutants.compare(200, seed=15)
    assert with_points >= 60, with_points        # most mutants still decode frames


#: fourth words of every class (C3D-FORMAT.md 5.4): standard, -0.0, 32767 (saturated),
#: 32767.5, 32768..65535.9 (invalid), 65536 and up (unknown), negatives, NaN, infinities
SPECIAL_W4 = np.array([0.0, 1.0, 255.5, 32766.9, -0.0, 32767.0, 32767.5, 32768.0, 40000.0,
                       65535.9, 65536.0, 1e9, -1.0, -0.5, -32768.0, -32768.5, -32769.0,
                       -1e30, np.nan, -np.nan, np.inf, -np.inf, 1e-40, -1e-40], np.float32)


def _ieee_records(rng, n: int, p: int) -> np.ndarray:
    """float32 (n, p, 4) records: mostly ordinary points, with special coordinates (NaN,
    inf, 0, sentinel, subnormal) and fourth words of every class mixed in."""
    rec = rng.normal(0, 300, (n, p, 4)).astype(np.float32)
    rec[..., 3] = rng.integers(0, 32767, (n, p)).astype(np.float32)
    k = rng.random((n, p)) < 0.2
    rec[..., 3][k] = rng.choice(SPECIAL_W4, int(k.sum()))
    odd = rng.random((n, p, 3)) < 0.02
    rec[..., :3][odd] = rng.choice(np.array([np.nan, np.inf, -np.inf, 0.0, 1e9, 1e-42],
                                            np.float32), int(odd.sum()))
    rec[rng.random((n, p)) < 0.05, :3] = 0.0       # (0, 0, 0): the 32767 rule looks at it
    return rec


def _as_stored(rec: np.ndarray, processor: str, rng) -> np.ndarray:
    """The records as the processor stores them; DEC also gets random VAX bit patterns
    (every exponent, reserved operands, dirty zeros)."""
    if processor == "intel":
        return rec.astype("<f4")
    if processor == "mips":
        return rec.astype(">f4")
    finite = np.where(np.isfinite(rec) & (np.abs(rec) < 1e38), rec, 1.0).astype(np.float32)
    vax = np.frombuffer(ieee_to_vax(finite), "<u4").reshape(rec.shape).copy()
    wild = rng.random(rec.shape) < 0.05
    vax[wild] = rng.integers(0, 2**32, int(wild.sum()), dtype=np.uint64).astype(np.uint32)
    rare = rng.random(rec.shape) < 0.01           # exponents 0-2, either sign
    patterns = rng.integers(0, 2**32, int(rare.sum()), dtype=np.uint64).astype(np.uint32)
    vax[rare] = (patterns & np.uint32(0x80FFFFFF)) | (rng.integers(0, 3, patterns.size)
                                                       .astype(np.uint32) << np.uint32(7))
    return vax.view("<f4")


def _views(stored: np.ndarray) -> list[np.ndarray]:
    """The records alone, inside frame records (strided), every other frame, a slice of
    points, every other point (a 32-byte point step: the generic loop)."""
    n, p = stored.shape[:2]
    frames = np.zeros(n, [("points", stored.dtype, (p, 4)), ("analog", "<f4", (3,))])
    frames["points"] = stored
    return [stored, frames["points"], frames["points"][::2], stored[:, 1:p - 2],
            stored[:, ::2]]


def _decode_both(paths, layout, raw, mode: str, keep: bool):
    def run():
        sink = Diagnostics(mode)
        stats = decode.FlagStats()
        dec = decode.PointDecoder(layout, sink, keep_invalid=keep)
        xyz, res, cam = dec.decode(raw, stats=stats)
        only_res = dec.decode(raw, want=(False, True, False))[1]
        return (xyz.tobytes(), res.tobytes(), cam.tobytes(), only_res.tobytes(),
                [(d.code, d.message) for d in sink], vars(stats))
    return both(paths, run)


@needs_kernels
@pytest.mark.parametrize("processor", ["intel", "mips", "dec"])
@pytest.mark.parametrize("p", [1, 7, 259])      # runs of 256 points, tails of 1-3
def test_real_blocks_of_every_pattern_decode_the_same(processor, p, paths, monkeypatch):
    monkeypatch.setattr(decode.PointDecoder, "BLOCK_BYTES", 1 << 14)   # many blocks
    rng = np.random.default_rng(p)
    stored = _as_stored(_ieee_records(rng, 41, p), processor, rng)
    layout = SimpleNamespace(storage="float", processor=processor, scale=-0.1)
    for raw in _views(stored):
        for mode, keep in (("lenient", False), ("strict", False), ("lenient", True)):
            reference, fused = _decode_both(paths, layout, raw, mode, keep)
            assert reference == fused, (processor, raw.strides, mode, keep)


@needs_kernels
@pytest.mark.parametrize("byteorder", ["<", ">"])
@pytest.mark.parametrize("p", [1, 5, 300])
def test_integer_blocks_decode_the_same(byteorder, p, paths):
    rng = np.random.default_rng(p)
    words = rng.integers(-32768, 32768, (37, p, 4)).astype(f"{byteorder}i2")
    words[..., 3][rng.random((37, p)) < 0.7] &= 0x7FFF       # most points valid
    layout = SimpleNamespace(storage="int", processor="intel", scale=0.37)
    for raw in _views(words):
        for keep in (False, True):
            reference, fused = _decode_both(paths, layout, raw, "lenient", keep)
            assert reference == fused, (raw.strides, keep)


@needs_kernels
def test_vax_analog_conversion_matches_the_reference():
    """Every first word (sign, exponent, high fraction) with random second words, in a
    strided 3-D view as the analog block is."""
    from c3dlazy import _kernels
    rng = np.random.default_rng(3)
    first = np.arange(1 << 16, dtype=np.uint32)
    second = rng.integers(0, 1 << 16, first.size, dtype=np.uint32)
    patterns = (second << np.uint32(16)) | first          # bytes: w0 low, w0 high, w1 ...
    frames = np.zeros((1 << 12, 2, 10), "<u4")
    frames[:, :, 1:9] = patterns.reshape(1 << 12, 2, 8)
    src = frames[:, :, 1:9]
    expected, reserved = vax_to_ieee(np.ascontiguousarray(src))
    out = np.empty(src.shape, np.float32)
    assert _kernels.vax_3d(src, out) == reserved > 0
    assert out.tobytes() == expected.tobytes()


@needs_kernels
def test_kernels_refuse_buffers_too_small_for_the_records():
    from c3dlazy import _kernels
    raw = np.zeros((4, 3, 4), np.float32)
    small = np.empty(4 * 3 * 3 - 1, np.float32)
    idx, w4v = np.empty(12, np.int64), np.empty(12, np.float32)
    with pytest.raises(ValueError, match="xyz holds"):
        _kernels.points_real(raw, 0, 1.0, small, None, None, idx, w4v)
    with pytest.raises(ValueError, match="idx holds"):
        _kernels.points_real(raw, 0, 1.0, np.empty(36, np.float32), None, None, idx[:5], w4v)
    with pytest.raises(ValueError, match="records must be"):
        _kernels.points_real(raw[..., :3], 0, 1.0, np.empty(36, np.float32), None, None,
                             idx, w4v)
    with pytest.raises(ValueError, match="kind"):
        _kernels.points_real(raw, 7, 1.0, np.empty(36, np.float32), None, None, idx, w4v)
    with pytest.raises(ValueError, match="out holds"):
        _kernels.vax_3d(raw, np.empty(5, np.float32))
    with pytest.raises(BufferError):
        _kernels.points_real(raw, 0, 1.0, np.empty(36, np.float32).tobytes(), None, None,
                             idx, w4v)     # an output must be writable
