"""Rebuild the two ``copy`` regression inputs of issue 15 from a corpus file.

``python -m fuzz.copy_regressions [CORPUS_DIR]`` writes into ``fuzz/regressions/``:

``copy-dims-over-7.bin``
    ``c3d.org/sample_16/basketball.c3d`` with ``POINT:RATE`` given 8 dimensions of 1 (the
    reader accepts up to ``Limits.max_dims`` with ``PARAM_DIMS_OVER_7``; ``copy`` used to
    raise ``ValueError: b'RATE': more than 7 dimensions``).
``copy-labels-record-65032.bin``
    the same file with ``POINT:LABELS`` widened to 255 x 255 characters, a record of 65032
    bytes whose offset field (read unsigned by the lenient walk) a signed 16-bit field
    cannot hold (``copy`` used to raise ``ValueError: record b'LABELS' has 65032 bytes``).

Records are spliced with :mod:`fuzz.rawc3d` (the independent builder); the parameter
section grows by whole blocks, and header word 9 and ``POINT:DATA_START`` follow it.
"""

from __future__ import annotations

import struct
import sys
from pathlib import Path

from fuzz.rawc3d import BLOCK, enc_real, param_record

REPO = Path(__file__).resolve().parent.parent
SOURCE = "c3d.org/sample_16/basketball.c3d"


def _records(section: bytes) -> list[tuple[int, int, bytes, int]]:
    """(start, length, name, group id) of each record of an Intel parameter section."""
    out, p = [], 4
    while p + 4 <= len(section):
        n = abs(struct.unpack("b", section[p:p + 1])[0])
        if n == 0:
            break
        gid = struct.unpack("b", section[p + 1:p + 2])[0]
        name = section[p + 2:p + 2 + n]
        off = struct.unpack("<H", section[p + 2 + n:p + 4 + n])[0]
        length = 2 + n + off
        out.append((p, length, name, gid))
        p += length
    return out


def splice(data: bytes, group_id: int, name: bytes, new_record: bytes) -> bytes:
    """Replace parameter ``name`` of group ``group_id`` by ``new_record`` (Intel files)."""
    pb = data[0]
    start = (pb - 1) * BLOCK
    old_blocks = data[start + 2]
    data_start = struct.unpack("<H", data[16:18])[0]
    section = data[start:start + old_blocks * BLOCK]
    recs = _records(section)
    body = b""
    for p, length, nm, gid in recs:
        rec = section[p:p + length]
        if gid == group_id and nm.rstrip(b" ").upper() == name:
            rec = new_record
        body += rec
    blocks = -(-(4 + len(body) + 2) // BLOCK)
    new_start = pb + blocks
    out = bytearray((section[:4] + body).ljust(blocks * BLOCK, b"\0"))
    out[2] = blocks
    # POINT:DATA_START (group 2 in the source file) follows the section
    for p, _length, nm, gid in _records(bytes(out)):
        if gid == 2 and nm.rstrip(b" ").upper() == b"DATA_START":
            n = len(nm)
            value_at = p + 2 + n + 2 + 2 + out[p + 2 + n + 3]
            out[value_at:value_at + 2] = struct.pack("<h", new_start)
    header = bytearray(data[:start])
    header[16:18] = struct.pack("<H", new_start)
    return bytes(header) + bytes(out) + data[(data_start - 1) * BLOCK:]


def dims_over_7(data: bytes, gid: int = 2, name: str = "RATE", typ: int = 4,
                value: bytes = enc_real(25.0), dims: tuple[int, ...] = (1,) * 8) -> bytes:
    """Parameter ``name`` of group ``gid`` rewritten with ``dims`` (more than 7)."""
    rec = param_record(name, gid, typ, dims, value)
    return splice(data, gid, name.encode(), rec)


def long_char_record(data: bytes, gid: int = 2, name: str = "LABELS", points: int = 22,
                     prefix: str = "M") -> bytes:
    """Parameter ``name`` widened to 255 x 255 characters: a 65032-byte record."""
    names = [f"{prefix}{i:02d}".encode() for i in range(points)]
    value = b"".join(n.ljust(255, b" ") for n in names) + b" " * 255 * (255 - points)
    rec = bytearray(param_record(name, gid, -1, (255, 255), value, offset=0))
    n = len(name)
    rec[2 + n:4 + n] = struct.pack("<H", len(rec) - 2 - n)   # 65032 > 32767: read unsigned
    return splice(data, gid, name.encode(), bytes(rec))


def labels_record_65032(data: bytes) -> bytes:
    return long_char_record(data)


def build(corpus: Path, out_dir: Path) -> dict[str, bytes]:
    data = (corpus / SOURCE).read_bytes()
    made = {"copy-dims-over-7.bin": dims_over_7(data),
            "copy-labels-record-65032.bin": labels_record_65032(data)}
    for name, blob in made.items():
        (out_dir / name).write_bytes(blob)
    return made


if __name__ == "__main__":  # pragma: no cover
    corpus = Path(sys.argv[1]) if len(sys.argv) > 1 else REPO.parent / "shared" / "corpus"
    for name, blob in build(corpus, REPO / "fuzz" / "regressions").items():
        print(name, len(blob), "bytes")
