"""Structure-aware mutations of C3D files (custom libFuzzer mutator and property tests).

A blind byte mutator mostly breaks the header key, the parameter pointer or the
processor byte, and every such input is refused in the first 600 bytes: the
record walk, the layout resolution and the data decoders are rarely reached.
:func:`locate` finds the fields of a C3D file with its own small, tolerant
walker (independent of c3dlazy), :func:`repair` restores the three fields that
gate everything else, and :func:`mutate` applies one targeted change: a header
word, a record field (name length, group id, offset, type, dimension count,
dimensions, description length), the processor byte, a bit flip, a truncation,
an insertion, or random bytes in the data section.

Nothing here imports c3dlazy, so the harness can instrument c3dlazy alone.
"""

from __future__ import annotations

import random
from dataclasses import dataclass, field

BLOCK = 512
PROCESSORS = (84, 85, 86)
#: the header words (1-based) that hold counts, pointers, scale and rate
HEADER_WORDS = (2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 148, 149, 150, 151)
VALUES16 = (0, 0xFFFF, 0x7FFF, 0x8000, 1, 2, 0x00FF, 0x0100, 0x7FFE, 0xFFFE)
VALUES8 = (0, 0xFF, 0x7F, 0x80, 1, 2, 0xFE, 0x81)


@dataclass
class Record:
    start: int
    name_len_pos: int
    gid_pos: int
    name: tuple[int, int]
    offset_pos: int
    kind: str                                  # "group" | "parameter"
    type_pos: int | None = None
    ndims_pos: int | None = None
    dims: tuple[int, int] | None = None        # byte range of the dimension bytes
    data: tuple[int, int] | None = None
    desc_len_pos: int | None = None


@dataclass
class Structure:
    size: int
    pb: int
    section: int | None                          # byte offset of the parameter section
    proc_pos: int | None
    big_endian: bool
    data_start: int | None                       # byte offset from header word 9
    records: list[Record] = field(default_factory=list)


def locate(data: bytes, max_records: int = 4096) -> Structure:
    """Find the header, parameter section, records and data start of ``data`` (tolerant)."""
    size = len(data)
    pb = data[0] if size else 0
    section = (pb - 1) * BLOCK if pb >= 1 else None
    proc_pos = section + 3 if section is not None and section + 4 <= size else None
    proc = data[proc_pos] if proc_pos is not None else 84
    big = proc == 86
    order = "big" if big else "little"
    ds = None
    if size >= 18:
        d = int.from_bytes(data[16:18], order)
        ds = (d - 1) * BLOCK if d >= 1 else None
    st = Structure(size, pb, section, proc_pos, big, ds)
    if section is None or proc_pos is None:
        return st
    pos = section + 4
    end = min(size, section + 255 * BLOCK)
    while pos + 2 <= end and len(st.records) < max_records:
        n = data[pos] - 256 if data[pos] >= 128 else data[pos]
        g = data[pos + 1] - 256 if data[pos + 1] >= 128 else data[pos + 1]
        if n == 0 or g == 0:
            break
        nlen = abs(n)
        off_pos = pos + 2 + nlen
        if off_pos + 2 > end:
            break
        off = int.from_bytes(data[off_pos:off_pos + 2], order, signed=True)
        rec = Record(pos, pos, pos + 1, (pos + 2, off_pos), off_pos,
                     "group" if g < 0 else "parameter")
        body = off_pos + 2
        if g < 0:
            if body < end:
                rec.desc_len_pos = body
        elif body + 2 <= end:
            rec.type_pos, rec.ndims_pos = body, body + 1
            nd = data[body + 1]
            rec.dims = (body + 2, min(body + 2 + nd, end))
            t = data[body] - 256 if data[body] >= 128 else data[body]
            width = {-1: 1, 1: 1, 2: 2, 4: 4}.get(t, 1)
            prod = 1
            for b in data[rec.dims[0]:rec.dims[1]]:
                prod *= b
            d0 = rec.dims[1]
            rec.data = (d0, min(d0 + width * prod, end))
            if rec.data[1] < end:
                rec.desc_len_pos = rec.data[1]
        st.records.append(rec)
        if off <= 0:
            break
        nxt = off_pos + off
        if nxt <= pos:
            break
        pos = nxt
    return st


def repair(data: bytes, rng: random.Random | None = None) -> bytes:
    """Make the key byte, parameter pointer and processor byte valid (so parsing goes on)."""
    b = bytearray(data)
    if len(b) < BLOCK + 4:
        b.extend(bytes(BLOCK + 4 - len(b)))
    b[1] = 0x50
    nblocks = (len(b) - 4) // BLOCK + 1          # blocks whose first 4 bytes exist
    if not (2 <= b[0] <= nblocks):
        b[0] = 2
    p = (b[0] - 1) * BLOCK + 3
    if b[p] not in PROCESSORS:
        b[p] = (rng or random).choice(PROCESSORS) if rng is not None else 84
    return bytes(b)


def _put16(b: bytearray, pos: int, value: int, big: bool) -> None:
    if pos >= 0 and pos + 2 <= len(b):
        b[pos:pos + 2] = (value & 0xFFFF).to_bytes(2, "big" if big else "little")


# -- single mutations ----------------------------------------------------------------------

def m_header_word(b: bytearray, st: Structure, rng: random.Random) -> str:
    w = rng.choice(HEADER_WORDS)
    v = rng.choice(VALUES16)
    _put16(b, 2 * (w - 1), v, st.big_endian)
    return f"header word {w} = 0x{v:04X}"


def m_processor(b: bytearray, st: Structure, rng: random.Random) -> str:
    if st.proc_pos is None or st.proc_pos >= len(b):
        return "processor: none"
    v = rng.choice([p for p in PROCESSORS if p != b[st.proc_pos]] + [0, 83, 87, 255])
    b[st.proc_pos] = v
    return f"processor byte = {v}"


def m_record_field(b: bytearray, st: Structure, rng: random.Random) -> str:
    if not st.records:
        return m_param_byte(b, st, rng)
    r = rng.choice(st.records)
    choices = ["name_len", "gid", "offset", "name"]
    if r.type_pos is not None:
        choices += ["type", "ndims", "dims", "dims", "data"]
    if r.desc_len_pos is not None:
        choices.append("desc_len")
    what = rng.choice(choices)
    if what == "name_len":
        b[r.name_len_pos] = rng.choice(VALUES8)
    elif what == "gid":
        b[r.gid_pos] = rng.choice(VALUES8)
    elif what == "name":
        lo, hi = r.name
        if hi > lo:
            b[rng.randrange(lo, hi)] = rng.choice((0, 0x1F, 0x7F, 0xFF, 0x20, ord("a")))
    elif what == "offset":
        here = r.offset_pos
        v = rng.choice((0, -1, -2, -(here - st.section) if st.section is not None else -4,
                        0x7FFF, -0x8000, 1, 2, 3, 0x4000, rng.randrange(-0x8000, 0x8000)))
        _put16(b, here, v, st.big_endian)
        return f"record at {r.start}: offset = {v}"
    elif what == "type":
        b[r.type_pos] = rng.choice((0, 3, 0xFF, 1, 2, 4, 0x80, 0x7F))
    elif what == "ndims":
        b[r.ndims_pos] = rng.choice((0, 1, 7, 8, 16, 17, 255))
    elif what == "dims":
        lo, hi = r.dims
        if hi > lo:
            b[rng.randrange(lo, hi)] = rng.choice((255, 0, 1, 128))
        else:
            b[r.ndims_pos] = rng.choice((1, 2, 16))
    elif what == "data":
        lo, hi = r.data
        if hi > lo:
            i = rng.randrange(lo, hi)
            b[i] = rng.choice(VALUES8)
            if rng.random() < 0.5 and i + 2 <= hi:
                _put16(b, i, rng.choice(VALUES16), st.big_endian)
    elif what == "desc_len":
        b[r.desc_len_pos] = rng.choice(VALUES8)
    return f"record at {r.start}: {what}"


def m_param_byte(b: bytearray, st: Structure, rng: random.Random) -> str:
    if st.section is None or st.section + 4 >= len(b):
        return m_bitflip(b, st, rng)
    hi = min(len(b), st.section + BLOCK * 4, st.data_start if st.data_start and
             st.data_start > st.section + 4 else len(b))
    if hi <= st.section + 4:
        hi = min(len(b), st.section + BLOCK)
    i = rng.randrange(st.section + 4, max(st.section + 5, hi))
    if i < len(b):
        b[i] = rng.choice(VALUES8)
    return f"parameter byte {i}"


def m_bitflip(b: bytearray, st: Structure, rng: random.Random) -> str:
    if not b:
        return "bitflip: empty"
    i = rng.randrange(len(b))
    b[i] ^= 1 << rng.randrange(8)
    return f"bitflip at {i}"


def m_data(b: bytearray, st: Structure, rng: random.Random) -> str:
    lo = st.data_start if st.data_start and st.data_start < len(b) else BLOCK * 2
    if lo >= len(b):
        return m_bitflip(b, st, rng)
    for _ in range(rng.randrange(1, 8)):
        i = rng.randrange(lo, len(b))
        b[i] = rng.randrange(256)
    if rng.random() < 0.3 and len(b) - lo >= 4:
        i = rng.randrange(lo, len(b) - 3)
        b[i:i + 4] = rng.choice((b"\x00\x00\xc0\x7f", b"\x00\x00\x80\x7f", b"\x00\x7f\x00\x7f",
                                 b"\x00\x80\x00\x00", b"\xff\xff\xff\xff", b"\x00\x00\x80\xbf",
                                 b"\x00\xff\x7f\x47"))
    return f"data bytes from {lo}"


def m_truncate(b: bytearray, st: Structure, rng: random.Random) -> str:
    if len(b) <= 1:
        return "truncate: tiny"
    cuts = [rng.randrange(len(b))]
    if st.section is not None:
        cuts += [st.section + 4, st.section + 3]
    if st.data_start:
        cuts += [st.data_start, st.data_start + 1]
    for r in st.records[:64]:
        cuts.append(r.offset_pos + 1)
    n = max(0, min(len(b) - 1, rng.choice(cuts)))
    del b[n:]
    return f"truncate to {n}"


def m_insert(b: bytearray, st: Structure, rng: random.Random) -> str:
    i = rng.randrange(len(b) + 1)
    n = rng.choice((1, 2, 3, 4, 512))
    b[i:i] = bytes(rng.randrange(256) for _ in range(n)) if n < 16 else bytes(n)
    return f"insert {n} at {i}"


def m_duplicate_record(b: bytearray, st: Structure, rng: random.Random) -> str:
    if not st.records:
        return m_insert(b, st, rng)
    r = rng.choice(st.records)
    end = r.desc_len_pos + 1 + b[r.desc_len_pos] if r.desc_len_pos is not None and \
        r.desc_len_pos < len(b) else r.offset_pos + 2
    chunk = bytes(b[r.start:end])
    at = rng.choice(st.records).start
    b[at:at] = chunk
    return f"duplicate record {r.start} at {at}"


MUTATIONS = (
    (m_header_word, 4), (m_record_field, 8), (m_param_byte, 3), (m_processor, 1),
    (m_bitflip, 3), (m_data, 3), (m_truncate, 2), (m_insert, 1), (m_duplicate_record, 1),
)
_FUNCS = [f for f, w in MUTATIONS for _ in range(w)]


def mutate(data: bytes, rng: random.Random, *, max_size: int | None = None,
           op: str | None = None) -> tuple[bytes, str]:
    """One structure-aware mutation of ``data``; returns the new bytes and what was done."""
    b = bytearray(data)
    st = locate(data)
    fn = rng.choice(_FUNCS) if op is None else globals()[f"m_{op}"]
    what = fn(b, st, rng)
    out = bytes(b)
    if max_size is not None and len(out) > max_size:
        out = out[:max_size]
    return out, what


def custom_mutator(data: bytes, max_size: int, seed: int, fuzz_mutate=None) -> bytes:
    """libFuzzer custom mutator: half libFuzzer's own mutation + repair, half structural.

    ``fuzz_mutate`` is ``atheris.Mutate`` (passed in so this module does not
    import atheris). One input in ten is left unrepaired so the header checks
    stay covered.
    """
    rng = random.Random(seed)
    r = rng.random()
    if fuzz_mutate is not None and r < 0.45:
        out = fuzz_mutate(data, max_size)
    else:
        out = data
        for _ in range(1 + (rng.random() < 0.3) + (rng.random() < 0.1)):
            out, _ = mutate(out, rng, max_size=max_size)
    if rng.random() < 0.9:
        out = repair(out, rng)
    return out[:max_size]
