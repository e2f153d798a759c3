"""Number formats: VAX F <-> IEEE conversion checked value by value against C3D-FORMAT.md 4.2."""

from __future__ import annotations

import math
import struct

import numpy as np
import pytest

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
