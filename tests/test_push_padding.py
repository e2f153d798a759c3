"""``PushReader(size=N)`` and ``c3dlazy.open`` of the same bytes agree when the frame
count comes from the size and the frames end inside a block (C3D-FORMAT.md 6.3, 5.6:
the data are padded to a 512-byte block, and block padding is not a frame).

The files are long enough that the push parser settles the layout before the final
block arrives (its parameter window is 255 blocks), so the padding and the bytes after
the last frame are settled by the frame feed at the end of the input; the frame sizes
do not divide 512, so whole frames of the size end before the input does. Built with
the independent byte builder of ``test_block_padding`` (integer storage, one point and
``fb / 2 - 4`` analog channels): frame ``i`` stores X = ``i % 30000 + 1`` (no real frame
is all zero), every 7th frame's point is invalid (NaN), and the bytes after the frames
are one of the ``TAILS`` below.
"""

from __future__ import annotations

import numpy as np
import pytest
from test_block_padding import _file

import c3dlazy
from c3dlazy.errors import Diagnostics
from tests.conftest import BLOCK

FRAME_BYTES = (12, 40, 600)         # none divides 512 (600: a frame larger than a block)
TAILS = ("zero", "nonzero", "absent", "partial", "mixed", "block")
HOW = ("saturated", "truncated", "none stated")
PIECES = (7, 512, None)             # None: the whole input in one feed


def _frames(n: int, fb: int) -> bytes:
    words = np.ones((n, fb // 2), dtype="<i2")
    words[:, 0] = np.arange(n) % 30000 + 1      # X
    words[:, 3] = 0                              # W4 = 0: valid ...
    words[::7, 3] = -1                           # ... but every 7th point is invalid
    return words.tobytes()


def _tail(kind: str, data_bytes: int) -> bytes:
    """What follows ``data_bytes`` of frames (from the data start, a block boundary)."""
    pad = -data_bytes % BLOCK
    return {
        "zero": bytes(pad),                             # zero padding to the block
        "nonzero": b"\xaa" * pad,                       # padding that is not zero
        "absent": b"",                                  # no padding: ends mid-block
        "partial": bytes(pad // 2),                     # zero, but short of the block
        "mixed": bytes(pad - 3) + b"\x01\x02\x03",      # zero but its last 3 bytes
        "block": bytes(pad + BLOCK),                    # and a whole zero block more
    }[kind]


def _capture(fb: int, how: str, kind: str) -> bytes:
    n = 132_000 // fb + 1       # > 255 blocks of frames
    body = _frames(n, fb)
    assert len(body) % BLOCK and len(body) % fb == 0
    body += _tail(kind, len(body))
    if how == "saturated":      # ezc3d's encoding: POINT:FRAMES = -1, header 1..65535
        raw = _file(n, fb, data=body)
    elif how == "truncated":    # a stated count larger than the file
        raw = _file(n, fb, frames_param=n + 1000, last=n + 1000, data=body)
    else:                       # no count stated (header last frame before the first)
        raw = _file(n, fb, frames_param=None, last=0, data=body)
    assert len(raw) > 256 * BLOCK
    return raw


def _expected_count(raw: bytes, fb: int) -> int:
    """The rule of C3D-FORMAT.md 6.3, from the bytes: the whole frames the size holds,
    less the all-zero ones wholly inside the final block of a block-aligned input."""
    d = (int.from_bytes(raw[16:18], "little") - 1) * BLOCK
    n = (len(raw) - d) // fb
    if len(raw) % BLOCK == 0:
        while n and d + (n - 1) * fb >= len(raw) - BLOCK and \
                not any(raw[d + (n - 1) * fb:d + n * fb]):
            n -= 1
    return n


class _Run:
    """Frames, count, diagnostics (with the offset each report gave) and the error."""

    def __init__(self) -> None:
        self.chunks: list = []
        self.reports: list[tuple] = []
        self.error: tuple | None = None
        self.frame_count: int | None = None

    def arrays(self) -> list[bytes]:
        """Every decoded array, as bytes: equal means equal bit for bit (NaN included)."""
        out = []
        for name in ("points", "residuals", "camera_masks", "analogs"):
            parts = [getattr(c, name) for c in self.chunks]
            out.append(np.concatenate(parts).tobytes() if parts else b"")
        return out

    def summary(self) -> tuple:
        # a multiset: a pushed input reports its end after the analog calibration's
        # diagnostics, a file before them
        return self.frame_count, sorted(self.reports, key=repr), self.error


def _spied(monkeypatch, read) -> _Run:
    run = _Run()
    original = Diagnostics.report

    def spy(self, code, where, message, **kw):
        sev = kw.get("severity", c3dlazy.Severity.WARN)
        run.reports.append((code, sev.value, where, message, repr(kw.get("raw")),
                            repr(kw.get("chosen")), kw.get("offset")))
        return original(self, code, where, message, **kw)
    with monkeypatch.context() as mp:
        mp.setattr(Diagnostics, "report", spy)
        try:
            read(run)
        except c3dlazy.C3DError as exc:
            run.error = (exc.code, str(exc), exc.offset)
    return run


def _by_open(raw: bytes, mode: str):
    def read(run: _Run) -> None:
        with c3dlazy.open(raw, mode=mode) as f:
            run.chunks = list(f.iter_chunks(frames=500))
            run.frame_count = f.frame_count
    return read


def _by_push(raw: bytes, mode: str, piece: int | None):
    def read(run: _Run) -> None:
        r = c3dlazy.PushReader(mode=mode, size=len(raw), chunk_frames=500)
        step = piece or len(raw)
        for i in range(0, len(raw), step):
            run.chunks += r.feed(raw[i:i + step])
        run.chunks += r.close()
        run.frame_count = r.frame_count
    return read


def _check(monkeypatch, raw: bytes, fb: int, mode: str, pieces) -> None:
    want = _spied(monkeypatch, _by_open(raw, mode))
    if want.error is None:
        assert want.frame_count == _expected_count(raw, fb)
    for piece in pieces:
        got = _spied(monkeypatch, _by_push(raw, mode, piece))
        assert got.summary() == want.summary(), piece
        assert got.arrays() == want.arrays(), piece


@pytest.mark.parametrize("kind", TAILS)
@pytest.mark.parametrize("how", HOW)
@pytest.mark.parametrize("fb", FRAME_BYTES)
@pytest.mark.parametrize("mode", ["lenient", "strict"])
def test_pushed_with_its_size_reads_as_the_file(monkeypatch, mode: str, fb: int, how: str,
                                                 kind: str) -> None:
    _check(monkeypatch, _capture(fb, how, kind), fb, mode, PIECES)


@pytest.mark.parametrize("kind", ["zero", "mixed", "block"])
@pytest.mark.parametrize("mode", ["lenient", "strict"])
def test_pushed_one_byte_at_a_time_reads_as_the_file(monkeypatch, mode: str,
                                                     kind: str) -> None:
    _check(monkeypatch, _capture(40, "saturated", kind), 40, mode, [1])


def test_the_cases_cover_padding_found_missed_and_beyond() -> None:
    """Premises of the matrix (from the bytes): padding frames with and without bytes
    after them, inputs that are not block-aligned, and bytes beyond the padding."""
    seen = set()
    for fb in FRAME_BYTES:
        for kind in TAILS:
            raw = _capture(fb, "saturated", kind)
            d = (int.from_bytes(raw[16:18], "little") - 1) * BLOCK
            whole = (len(raw) - d) // fb
            pad = whole - _expected_count(raw, fb)
            rest = (len(raw) - d) % fb
            seen.add(("padding" if pad else "none", "rest" if rest else "exact",
                      "aligned" if len(raw) % BLOCK == 0 else "unaligned"))
    assert ("padding", "rest", "aligned") in seen       # the frames end before the input
    assert ("none", "rest", "unaligned") in seen
    assert ("none", "rest", "aligned") in seen
