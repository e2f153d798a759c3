"""Processor number formats: the only module that knows byte order and VAX reals.

Intel: little-endian integers, IEEE little-endian reals.
DEC:   little-endian integers, VAX F-floating reals (C3D-FORMAT.md 4.2).
MIPS:  big-endian integers, IEEE big-endian reals.

VAX F layout, as the two little-endian 16-bit words ``w0 w1`` of a value:
``u = w0 << 16 | w1`` has sign bit 31, exponent bits 30..23 (excess 128) and a
23-bit fraction with a hidden bit. Its IEEE equivalent is the same pattern with
the exponent lowered by 2 (``u - 0x01000000``) whenever that exponent stays
>= 1; exponents 1 and 2 become IEEE subnormals and exponent 0 is zero (sign 0)
or the "reserved operand" (sign 1), which has no IEEE value.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass

import numpy as np

__all__ = [
    "DEC",
    "FORMATS",
    "INTEL",
    "MIPS",
    "PROCESSOR_CODES",
    "NumberFormat",
    "VaxReservedOperand",
    "ieee_to_vax",
    "vax_to_ieee",
]

PROCESSOR_CODES = {84: "intel", 85: "dec", 86: "mips"}


class VaxReservedOperand(ValueError):
    """A VAX F reserved operand (exponent 0, sign 1) where a number is required."""


def _rotate16(x: np.ndarray) -> np.ndarray:
    return (x << np.uint32(16)) | (x >> np.uint32(16))


def vax_to_ieee(raw: np.ndarray | bytes | memoryview, out: np.ndarray | None = None
                ) -> tuple[np.ndarray, int]:
    """Convert VAX F reals to IEEE float32, vectorised and exact.

    ``raw`` is any buffer of 4-byte VAX values (or a ``<u4`` array of their
    little-endian patterns, any shape). Returns ``(values, n_reserved)``:
    reserved operands become NaN and are counted so the caller can report them.
    ``out`` (optional) is a C-contiguous 4-byte array of ``raw``'s size that
    receives the float32 values; it may be ``raw`` itself (converted in place).

    Works in cache-sized blocks with in-place integer operations: swap the two
    16-bit words, subtract 2 from the exponent, zero every exponent < 3; then the
    rare patterns (exponents 1-2, reserved operands) are recomputed by index in
    float64 and rounded once to float32.
    """
    if isinstance(raw, np.ndarray):
        x = raw if raw.dtype == np.dtype("<u4") else np.ascontiguousarray(raw).view("<u4")
    else:
        x = np.frombuffer(raw, dtype="<u4")
    shape = x.shape
    xf = x.reshape(-1)
    if out is None:
        of = np.empty(xf.shape, np.uint32)
    else:
        if out.size != xf.size or out.dtype.itemsize != 4 or not out.flags.c_contiguous:
            raise ValueError("out must be a C-contiguous 4-byte array of the input's size")
        of = out.reshape(-1).view(np.uint32)
    n_reserved = 0
    block = 1 << 16
    tmp = np.empty(min(block, xf.size), np.uint32)
    for lo in range(0, xf.size, block):
        src = xf[lo:lo + block]
        o = of[lo:lo + block]
        t = tmp[:src.size]
        np.right_shift(src, 16, out=t)             # before o is written: o may be src
        np.left_shift(src, 16, out=o)
        o |= t                                     # u = w0 << 16 | w1
        np.bitwise_and(o, 0x7F800000, out=t)       # exponent field
        normal = t >= 0x01800000                   # e >= 3
        rare = ~normal
        rare &= o > 0x007FFFFF                     # e in 1..2, or the sign set with e = 0
        idx = np.flatnonzero(rare) if rare.any() else None
        u = o[idx] if idx is not None else None    # the rare patterns, before they change
        o -= np.uint32(0x01000000)                 # IEEE exponent = e - 2
        o *= normal                                # e < 3 -> +0.0 (zero, dirty zero)
        if idx is not None and u is not None:
            e = ((u >> np.uint32(23)) & np.uint32(0xFF)).astype(np.float64)
            sign = (u >> np.uint32(31)).astype(bool)
            frac = (u & np.uint32(0x7FFFFF)).astype(np.float64)
            vals = np.where(e > 0, (1.0 + frac / 8388608.0) * np.exp2(e - 129.0), 0.0)
            vals = np.where(sign, -vals, vals)
            reserved = (e == 0) & sign
            n_reserved += int(reserved.sum())
            vals[reserved] = np.nan
            o[idx] = vals.astype(np.float32).view(np.uint32)
    values = of.view("<f4").reshape(shape)
    return (values if out is None else out), n_reserved


#: inputs up to this many bytes take :func:`_vax_to_ieee_few` (header reals, scalar
#: parameters): the vectorised path costs ~25 us of numpy calls however few values it gets
_FEW_BYTES = 64


def _vax_bits(u: int) -> tuple[int, bool]:
    """IEEE float32 bits of one VAX F pattern ``u = w0 << 16 | w1``, and whether it is a
    reserved operand: integer arithmetic giving exactly what :func:`vax_to_ieee` gives."""
    e = (u >> 23) & 0xFF
    if e >= 3:
        return u - 0x01000000, False
    if u <= 0x007FFFFF:
        return 0, False                         # exponent 0, sign 0: zero (dirty zero)
    if e == 0:
        return 0x7FC00000, True                 # sign 1, exponent 0: NaN, counted
    # exponent 1-2: (2**23 + frac) * 2**(e - 152), an IEEE subnormal of unit 2**-149,
    # rounded half to even (as the float64 -> float32 cast does)
    m, shift = (1 << 23) | (u & 0x7FFFFF), 3 - e
    q, r = m >> shift, m & ((1 << shift) - 1)
    half = 1 << (shift - 1)
    if r > half or (r == half and q & 1):
        q += 1
    return (u & 0x80000000) | q, False


def _vax_to_ieee_few(raw: bytes | memoryview) -> tuple[np.ndarray, int]:
    n = len(raw) // 4
    words = struct.unpack(f"<{2 * n}H", raw)
    bits = []
    n_reserved = 0
    for i in range(0, 2 * n, 2):
        b, reserved = _vax_bits(words[i] << 16 | words[i + 1])
        bits.append(b)
        n_reserved += reserved
    return np.array(bits, dtype=np.uint32).view("<f4"), n_reserved


def vax_real(buf: bytes | memoryview, pos: int = 0) -> tuple[float, bool]:
    """The VAX F real at ``buf[pos:pos + 4]`` as a Python float (NaN for a reserved operand),
    and whether it is one: ``float(vax_to_ieee(...)[0][0])`` without arrays."""
    w0, w1 = struct.unpack_from("<2H", buf, pos)
    bits, reserved = _vax_bits(w0 << 16 | w1)
    return struct.unpack("<f", struct.pack("<I", bits))[0], reserved


def ieee_to_vax(values: np.ndarray) -> np.ndarray:
    """Encode float32 values as VAX F; returns a ``<u4`` array to write as bytes.

    Values too small for VAX F (|x| < 2**-128) become 0; NaN, infinities and
    |x| >= 2**127 cannot be represented and raise ``ValueError``.
    """
    v = np.asarray(values, dtype=np.float32)
    if not np.all(np.isfinite(v)):
        raise ValueError("VAX F cannot represent NaN or infinity")
    if np.any(np.abs(v) >= np.float32(2.0 ** 127)):
        raise ValueError("VAX F cannot represent |x| >= 2**127")
    bits = v.view(np.uint32).astype(np.uint32)
    exp = (bits >> np.uint32(23)) & np.uint32(0xFF)
    big = exp >= 1  # IEEE normal: VAX exponent = IEEE + 2 (always <= 255 here)
    u = np.where(big, bits + np.uint32(0x01000000), np.uint32(0)).astype(np.uint32)
    small = (~big) & ((bits & np.uint32(0x7FFFFFFF)) != 0)
    if small.any():
        # IEEE subnormals: exact as VAX exponents 1-2 when >= 2**-128, else flush to 0.
        x = v[small].astype(np.float64)
        mag = np.abs(x)
        m, ex = np.frexp(mag)          # mag = m * 2**ex, 0.5 <= m < 1
        e_vax = ex + 128
        frac = np.round((m * 2.0 - 1.0) * 8388608.0).astype(np.int64)
        carry = frac >= 8388608
        frac = np.where(carry, 0, frac)
        e_vax = np.where(carry, e_vax + 1, e_vax)
        ok = e_vax >= 1
        enc = (np.where(x < 0, 1, 0).astype(np.uint64) << np.uint64(31)) | \
              (e_vax.astype(np.uint64) << np.uint64(23)) | frac.astype(np.uint64)
        enc = np.where(ok, enc, 0).astype(np.uint32)
        u[small] = enc
    return _rotate16(u).astype("<u4")


@dataclass(frozen=True)
class NumberFormat:
    """Byte order and real format of one processor type."""

    name: str            # "intel" | "dec" | "mips"
    code: int            # processor byte: 84 | 85 | 86
    int16: np.dtype
    uint16: np.dtype
    float32: np.dtype    # storage dtype of reals; for DEC the raw ``<u4`` pattern

    @property
    def vax(self) -> bool:
        return self.name == "dec"

    @property
    def byteorder(self) -> str:
        return ">" if self.name == "mips" else "<"

    # -- scalar readers (Python ints / floats) ---------------------------------
    def u16(self, buf: bytes | memoryview, pos: int = 0) -> int:
        b0, b1 = buf[pos], buf[pos + 1]
        return (b0 << 8 | b1) if self.name == "mips" else (b1 << 8 | b0)

    def i16(self, buf: bytes | memoryview, pos: int = 0) -> int:
        v = self.u16(buf, pos)
        return v - 0x10000 if v >= 0x8000 else v

    def f32(self, buf: bytes | memoryview, pos: int = 0) -> float:
        """One real as a Python float.

        Raises :class:`VaxReservedOperand` for DEC reserved operands.
        """
        vals, reserved = self.reals(bytes(buf[pos:pos + 4]))
        if reserved:
            raise VaxReservedOperand("VAX reserved operand")
        return float(vals[0])

    # -- array readers ---------------------------------------------------------

    def reals(self, buf: bytes | memoryview | np.ndarray) -> tuple[np.ndarray, int]:
        """Reals as native float32 plus the number of DEC reserved operands (NaN)."""
        if self.vax:
            if not isinstance(buf, np.ndarray) and len(buf) <= _FEW_BYTES and not len(buf) % 4:
                return _vax_to_ieee_few(buf)
            return vax_to_ieee(buf)
        arr = np.frombuffer(buf, dtype=self.float32) if not isinstance(buf, np.ndarray) else buf
        return arr.astype(np.float32), 0

    # -- writers ----------------------------------------------------------------

    def encode_reals(self, values: np.ndarray) -> bytes:
        if self.vax:
            return ieee_to_vax(np.asarray(values, dtype=np.float32)).tobytes()
        return np.asarray(values, dtype=np.float32).astype(self.float32).tobytes()

    def __repr__(self) -> str:
        return f"NumberFormat({self.name!r})"


INTEL = NumberFormat("intel", 84, np.dtype("<i2"), np.dtype("<u2"), np.dtype("<f4"))
DEC = NumberFormat("dec", 85, np.dtype("<i2"), np.dtype("<u2"), np.dtype("<u4"))
MIPS = NumberFormat("mips", 86, np.dtype(">i2"), np.dtype(">u2"), np.dtype(">f4"))
FORMATS = {"intel": INTEL, "dec": DEC, "mips": MIPS}
