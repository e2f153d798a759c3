"""A tiny, independent C3D byte builder (C3D-FORMAT.md 2.1, 3.1-3.4, 4).

It never uses c3dlazy code, so tests and fuzz seeds built on it check the reader against the
format, not against itself. Shared by ``tests/`` (through ``conftest.py``) and ``fuzz/seeds.py``.
"""

from __future__ import annotations

import struct as _struct

BLOCK = 512
PROC = {"intel": 84, "dec": 85, "mips": 86}


def _order(fmt: str) -> str:
    return ">" if fmt == "mips" else "<"


def enc_real(value: float, fmt: str = "intel") -> bytes:
    """One float32 in the file format; DEC from the IEEE bytes (4.2 recipe, e >= 3 only)."""
    if fmt == "mips":
        return _struct.pack(">f", value)
    ieee = _struct.pack("<f", value)
    if fmt == "intel":
        return ieee
    if value == 0.0:
        return b"\0\0\0\0"
    e = ((ieee[3] & 0x7F) << 1) | (ieee[2] >> 7)
    assert 1 <= e <= 252, "test encoder handles normal values only"
    # IEEE little-endian b2 b3 b0 (b1-1)  <=>  DEC b0 b1 b2 b3
    return bytes([ieee[2], ieee[3] + 1, ieee[0], ieee[1]])


def enc_i16(value: int, fmt: str = "intel") -> bytes:
    return _struct.pack(_order(fmt) + "h", value)


def enc_u16(value: int, fmt: str = "intel") -> bytes:
    return _struct.pack(_order(fmt) + "H", value)


def group_record(name: bytes | str, gid: int, desc: bytes | str = b"", *, locked: bool = False,
                 offset: int | None = None, fmt: str = "intel", desc_len: int | None = None,
                 omit_desc_len: bool = False) -> bytes:
    """A group record (3.3). ``offset`` defaults to the normal ``3 + m``."""
    name = name.encode() if isinstance(name, str) else name
    desc = desc.encode() if isinstance(desc, str) else desc
    n = -len(name) if locked else len(name)
    body = desc if omit_desc_len else bytes([len(desc) if desc_len is None else desc_len]) + desc
    if offset is None:
        offset = 2 + len(body)
    return bytes([n & 0xFF, (-gid) & 0xFF]) + name + enc_i16(offset, fmt) + body


def param_record(name: bytes | str, gid: int, typ: int, dims: tuple[int, ...] | list[int],
                 data: bytes, desc: bytes | str = b"", *, locked: bool = False,
                 offset: int | None = None, fmt: str = "intel", desc_len: int | None = None,
                 omit_desc_len: bool = False, ndims: int | None = None) -> bytes:
    """A parameter record (3.4). ``offset`` defaults to the normal ``5 + d + T + m``."""
    name = name.encode() if isinstance(name, str) else name
    desc = desc.encode() if isinstance(desc, str) else desc
    n = -len(name) if locked else len(name)
    tail = desc if omit_desc_len else bytes([len(desc) if desc_len is None else desc_len]) + desc
    body = bytes([typ & 0xFF, len(dims) if ndims is None else ndims]) + bytes(dims) + data + tail
    if offset is None:
        offset = 2 + len(body)
    return bytes([n & 0xFF, gid & 0xFF]) + name + enc_i16(offset, fmt) + body


def char_data(strings: list[str], width: int) -> bytes:
    return b"".join(s.encode("latin-1").ljust(width, b" ") for s in strings)


def int_param(name: str, gid: int, value: int, fmt: str = "intel", **kw) -> bytes:
    return param_record(name, gid, 2, (), enc_i16(value, fmt), fmt=fmt, **kw)


def real_param(name: str, gid: int, value: float, fmt: str = "intel", **kw) -> bytes:
    return param_record(name, gid, 4, (), enc_real(value, fmt), fmt=fmt, **kw)


def header_block(*, pb: int = 2, key: int = 0x50, points: int = 0, analog: int = 0,
                 first: int = 1, last: int = 0, gap: int = 0, scale: float = -1.0,
                 data_start: int = 3, samples: int = 0, rate: float = 50.0,
                 events: list[tuple[str, float, int]] = (), event_count: int | None = None,
                 event_key: int = 12345, fmt: str = "intel",
                 raw_scale: bytes | None = None, raw_rate: bytes | None = None) -> bytearray:
    """Block 1 (2.1)."""
    b = bytearray(BLOCK)
    b[0], b[1] = pb & 0xFF, key
    for word, v in ((2, points), (3, analog), (4, first), (5, last), (6, gap), (9, data_start),
                    (10, samples), (150, event_key),
                    (151, len(events) if event_count is None else event_count)):
        b[2 * (word - 1):2 * word] = enc_u16(v, fmt)
    b[12:16] = raw_scale if raw_scale is not None else enc_real(scale, fmt)
    b[20:24] = raw_rate if raw_rate is not None else enc_real(rate, fmt)
    for i, (label, t, flag) in enumerate(events[:18]):
        b[304 + 4 * i:308 + 4 * i] = enc_real(t, fmt)
        b[376 + i] = flag
        b[396 + 4 * i:400 + 4 * i] = label.encode("latin-1").ljust(4)[:4]
    return b


def build_c3d(records: list[bytes] | bytes = (), *, fmt: str = "intel", proc: int | None = None,
              pb: int = 2, block_count: int | None = None, terminate: bool = True,
              data: bytes = b"", data_start: int | None = None, param_blocks: int | None = None,
              pad: bytes = b"\0", **header) -> bytes:
    """Header + parameter section (+ optional data) as bytes.

    The parameter section starts at block ``pb`` with ``00 50 <block_count> <proc>`` and is
    padded to ``param_blocks`` blocks (default: as many as the records need); the data
    section starts right after it unless ``data_start`` says otherwise.
    """
    recs = records if isinstance(records, (bytes, bytearray)) else b"".join(records)
    section = bytes([0, 0x50, 0, PROC[fmt] if proc is None else proc]) + recs
    if terminate:
        section += b"\0\0"
    nblocks = param_blocks or max(1, -(-len(section) // BLOCK))
    section = section[:nblocks * BLOCK].ljust(nblocks * BLOCK, pad)
    section = section[:2] + bytes([nblocks if block_count is None else block_count]) + section[3:]
    ds = pb + nblocks if data_start is None else data_start
    head = header_block(pb=pb, data_start=ds, fmt=fmt, **header)
    gap = bytes((pb - 2) * BLOCK)
    out = bytes(head) + gap + section
    if data:
        out = out.ljust((ds - 1) * BLOCK, b"\0") + data
    return out
