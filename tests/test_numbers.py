"""Number formats: VAX F <-> IEEE conversion checked value by value against C3D-FORMAT.md 4.2."""

from __future__ import annotations

import math
import struct

import numpy as np
import pytest

from c3dlazy import numbers
from c3dlazy.numbers import DEC, INTEL, MIPS, ieee_to_vax, vax_real, vax_to_ieee


def vax_reference(pattern: int) -> float:
    """The definition of 4.2, one value at a time, in Python floats (no c3dlazy code)."""
    b = struct.pack("<I", pattern)
    u = (b[0] | b[1] << 8) << 16 | (b[2] | b[3] << 8)
    s, e, f = u >> 31, (u >> 23) & 0xFF, u & 0x7FFFFF
    if e == 0:
        return math.nan if s else 0.0          # reserved operand / (dirty) zero
    v = (0.5 + f / 2 ** 24) * 2.0 ** (e - 128)
    return -v if s else v


def vax_reference_array(patterns: np.ndarray) -> np.ndarray:
    """The same definition vectorised in float64 (exact there), rounded once to float32."""
    b = np.ascontiguousarray(patterns).view(np.uint8).reshape(-1, 4).astype(np.int64)  # bytes
    u = (b[:, 0] | b[:, 1] << 8) << 16 | (b[:, 2] | b[:, 3] << 8)
    s, e, f = u >> 31, (u >> 23) & 0xFF, u & 0x7FFFFF
    v = np.ldexp(0.5 + f / 2.0 ** 24, (e - 128).astype(np.int32))
    v = np.where(e == 0, np.where(s == 1, np.nan, 0.0), np.where(s == 1, -v, v))
    return v.astype(np.float32).reshape(np.shape(patterns))


def _pattern(high: np.ndarray | int, low: np.ndarray | int) -> np.ndarray:
    """Stored ``<u4`` patterns of VAX values whose words are w0 = high, w1 = low."""
    return (np.asarray(low, np.uint32) << np.uint32(16) | np.asarray(high, np.uint32)).astype("<u4")


def _bits(a: np.ndarray) -> np.ndarray:
    return np.nan_to_num(a.astype(np.float32), nan=7.0).view(np.uint32)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_vax_to_ieee_matches_definition_on_random_patterns(seed: int) -> None:
    rng = np.random.default_rng(seed)
    pats = rng.integers(0, 2 ** 32, 150_000, dtype=np.uint64).astype(np.uint32)
    # force every exponent class: 0 (zero, dirty zero, reserved), 1, 2, 3, 254, 255
    for k, e in enumerate((0, 1, 2, 3, 254, 255)):
        sel = slice(k, None, 13)
        u = (pats[sel] & np.uint32(0x807FFFFF)) | np.uint32(e << 23)
        pats[sel] = ((u << np.uint32(16)) | (u >> np.uint32(16))).astype(np.uint32)
    pats[::97] = 0
    got, reserved = vax_to_ieee(pats)
    want = np.array([vax_reference(int(p)) for p in pats], dtype=np.float64).astype(np.float32)
    np.testing.assert_array_equal(_bits(got), _bits(want))
    assert reserved == int(np.isnan(want).sum()) > 0
    # the vectorised reference used by the exhaustive tests below agrees with this one
    np.testing.assert_array_equal(_bits(vax_reference_array(pats)), _bits(want))


def _assert_exact(patterns: np.ndarray) -> None:
    """Bit-identical to the reference (NaN: numpy's float32 NaN), reserved count from the bits."""
    want = vax_reference_array(patterns)
    got, reserved = vax_to_ieee(patterns)
    assert got.shape == patterns.shape and got.dtype == np.float32
    np.testing.assert_array_equal(got.view(np.uint32), want.view(np.uint32))
    b = np.ascontiguousarray(patterns).view(np.uint8).reshape(-1, 4)
    assert reserved == int(np.count_nonzero((b[:, 1] == 0x80) & (b[:, 0] < 0x80)))
    assert (got[np.isnan(got)].view(np.uint32) == np.float32(np.nan).view(np.uint32)).all()


def test_vax_to_ieee_every_high_word() -> None:
    # all 2**16 first words (sign, exponent, 7 fraction bits) x second words chosen for the
    # rounding of exponents 1-2 (the ties, all ones) and the zero / dirty-zero boundary
    high = np.arange(1 << 16, dtype=np.uint32)
    for low in (0x0000, 0x0001, 0x0002, 0x0003, 0x8000, 0x7FFF, 0xFFFF, 0x1234):
        _assert_exact(_pattern(high, low))


def test_vax_to_ieee_random_patterns_any_block(monkeypatch) -> None:
    rng = np.random.default_rng(14)
    pats = rng.integers(0, 2 ** 32, 1 << 22, dtype=np.uint64).astype("<u4")
    _assert_exact(pats)
    # realistic blocks without rare patterns, between blocks with one rare pattern each
    vals = (rng.standard_normal(1 << 20) * 10.0 ** rng.integers(-3, 4, 1 << 20))
    pats = ieee_to_vax(vals.astype(np.float32))
    pats[rng.random(pats.size) < 0.2] = 0
    monkeypatch.setattr(numbers, "VAX_BLOCK", 1 << 12)
    for k, rare in enumerate((0x0001_0000, 0x0000_8000, 0x0000_7F80, 0x0000_FFFF, 0x5555_8055)):
        pats[(2 * k + 1) << 12] = rare     # dirty zero, reserved, exponent 255 (+, -), reserved
    _assert_exact(pats)


def test_vax_rare_path_only_for_blocks_with_rare_patterns(monkeypatch) -> None:
    # the cheap block test must pass zero and every exponent 1..254 (both signs, extreme
    # fractions) and catch each kind of rare pattern alone in its block
    calls = []
    real = numbers._convert_rare
    monkeypatch.setattr(numbers, "_convert_rare", lambda o: calls.append(o.size) or real(o))
    monkeypatch.setattr(numbers, "VAX_BLOCK", 4096)
    e = np.arange(1, 255, dtype=np.uint32)
    clean = [_pattern(h, w) for h in (e << 7, e << 7 | 0x7F, e << 7 | 0x8000, e << 7 | 0x807F)
             for w in (0, 0xFFFF)]
    clean = np.concatenate([*clean, np.zeros(4096 * 3 - 254 * 8, "<u4")])
    _assert_exact(clean)
    assert calls == []
    rare = [(0x0000, 0x0001), (0x007F, 0xFFFF), (0x8000, 0x0000), (0x807F, 0xFFFF),
            (0x7F80, 0x0000), (0x7FFF, 0xFFFF), (0xFF80, 0x0000), (0xFFFF, 0xFFFF)]
    for high, low in rare:
        pats = clean.copy()
        pats[5000] = _pattern(high, low)
        _assert_exact(pats)
    assert calls == [4096] * len(rare)


def test_vax_to_ieee_layouts_and_errstate(monkeypatch) -> None:
    rng = np.random.default_rng(15)
    pats = rng.integers(0, 2 ** 32, (300, 7, 4), dtype=np.uint64).astype("<u4")
    pats[:, 0] = ieee_to_vax(rng.standard_normal((300, 4)).astype(np.float32))  # clean rows
    monkeypatch.setattr(numbers, "VAX_BLOCK", 1000)       # blocks of whole rows, and a tail
    # strided views read in place, flattenable or not; a 0-d one; the same bytes as float32
    views = [pats[..., 1], pats[..., :3], pats[::-3, :, 2:], pats.T, pats[:, 0], pats[5, 3, 1, ...],
             pats[:40].view(np.float32)[:, 2:5], pats.reshape(4, 1050, 2)[:, :1020, 0]]
    for view in views:
        with np.errstate(all="raise"):          # subnormal results, NaN: no error raised
            got, reserved = vax_to_ieee(view)
        want = vax_reference_array(view)
        assert got.shape == view.shape
        assert got.view(np.uint32).tobytes() == want.view(np.uint32).tobytes()
        assert reserved == int(np.isnan(want).sum())
    for n in (0, 1, 999, 1000, 1001, 5000):
        want = vax_reference_array(pats.reshape(-1)[:n]).view(np.uint32)
        buf = pats.reshape(-1)[:n].copy()
        got, reserved = vax_to_ieee(buf, out=buf)               # in place, <u4
        assert got is buf and buf.tobytes() == want.tobytes()
        f32 = pats.reshape(-1)[:n].view(np.float32).copy().reshape(-1, 1)
        assert vax_to_ieee(f32, out=f32)[1] == reserved       # in place, float32, 2-d
        assert f32.view(np.uint32).tobytes() == want.tobytes()
        out = np.empty(n, np.float32)
        assert vax_to_ieee(pats.reshape(-1)[:n].tobytes(), out=out)[0] is out
        assert out.view(np.uint32).tobytes() == want.tobytes()


def test_vax_test_vectors() -> None:
    # C3D-FORMAT.md 4.2 table
    for value, dec, intel, mips in [(50.0, "48 43 00 00", "00 00 48 42", "42 48 00 00"),
                                    (2.72, "2e 41 7b 14", "7b 14 2e 40", "40 2e 14 7b"),
                                    (1.0, "80 40 00 00", "00 00 80 3f", "3f 80 00 00"),
                                    (-1.0, "80 c0 00 00", "00 00 80 bf", "bf 80 00 00")]:
        assert DEC.f32(bytes.fromhex(dec)) == np.float32(value)
        assert INTEL.f32(bytes.fromhex(intel)) == np.float32(value)
        assert MIPS.f32(bytes.fromhex(mips)) == np.float32(value)
        assert ieee_to_vax(np.float32([value])).tobytes() == bytes.fromhex(dec)


def test_vax_shapes_and_round_trip() -> None:
    rng = np.random.default_rng(3)
    x = (rng.standard_normal((40, 7, 3)) * np.exp2(rng.integers(-126, 126, (40, 7, 3))))
    x = x.astype(np.float32)
    x[np.abs(x) < 2.0 ** -128] = 0.0      # below the VAX F range: documented flush to zero
    back, reserved = vax_to_ieee(ieee_to_vax(x).reshape(x.shape))
    assert back.shape == x.shape and reserved == 0
    np.testing.assert_array_equal(back, x)
    # IEEE subnormals >= 2**-128 are VAX exponents 1-2 and survive exactly
    tiny = np.float32([2.0 ** -128, 3 * 2.0 ** -129, -(2.0 ** -127)])
    np.testing.assert_array_equal(vax_to_ieee(ieee_to_vax(tiny))[0], tiny)


def _patterns(seed: int, n: int) -> np.ndarray:
    """Random VAX F patterns (as stored, little-endian ``<u4``) with every exponent class."""
    rng = np.random.default_rng(seed)
    pats = rng.integers(0, 2 ** 32, n, dtype=np.uint64).astype(np.uint32)
    for k, e in enumerate((0, 1, 2, 3, 254, 255)):
        sel = slice(k, None, 7)
        u = (pats[sel] & np.uint32(0x807FFFFF)) | np.uint32(e << 23)
        pats[sel] = ((u << np.uint32(16)) | (u >> np.uint32(16))).astype(np.uint32)
    pats[::31] = 0
    return pats


@pytest.mark.parametrize("count", [1, 2, 5, 16])
def test_few_vax_reals_match_the_definition(count: int) -> None:
    """DEC.reals of a few values (header reals, scalar parameters) takes an integer path of
    its own: every value, the reserved-operand count, dtype and writability as 4.2 says."""
    pats = _patterns(count, 4000 * count)
    for lo in range(0, pats.size, count):
        chunk = pats[lo:lo + count]
        got, reserved = DEC.reals(chunk.tobytes())
        want = np.array([vax_reference(int(p)) for p in chunk]).astype(np.float32)
        np.testing.assert_array_equal(_bits(got), _bits(want))
        assert reserved == int(np.isnan(want).sum())
        assert got.dtype == np.float32 and got.shape == (count,) and got.flags.writeable


def test_vax_real_matches_the_definition() -> None:
    pats = _patterns(9, 20000)
    raw = pats.tobytes()
    for i, p in enumerate(pats):
        got, reserved = vax_real(raw, 4 * i)
        want = float(np.float32(vax_reference(int(p))))
        assert (math.isnan(got) and math.isnan(want)) or got == want, hex(int(p))
        assert reserved == math.isnan(want)
