"""A generated capture whose every value is known from its frame/point/sample index, and a
byte source wrapper that records every range read (shared by the integration tests)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

import c3dlazy

RATE = 100.0
S = 2          # analog samples per frame
A = 3          # analog channels


def expected_points(lo: int, hi: int, P: int) -> np.ndarray:
    """x = frame index, y = point index, z = frame % 7 + 0.5; NaN where (i + p) % 97 == 0."""
    i = np.arange(lo, hi, dtype=np.float64)[:, None]
    p = np.arange(P, dtype=np.float64)[None, :]
    out = np.stack(np.broadcast_arrays(i, p, i % 7 + 0.5), axis=-1).astype(np.float32)
    out[((i + p) % 97 == 0)] = np.nan
    return out


def expected_analogs(lo_sample: int, hi_sample: int) -> np.ndarray:
    """channel c of sample n = (n % 1000) + c / 4."""
    n = np.arange(lo_sample, hi_sample, dtype=np.float64)[:, None]
    return ((n % 1000) + np.arange(A)[None, :] / 4).astype(np.float32)


def write_capture(path: Path, frames: int, P: int, labels: list[str] | None = None,
                  chunk: int = 20000) -> Path:
    """Write the capture with :class:`c3dlazy.Writer` in ``chunk``-frame pieces."""
    with c3dlazy.Writer(path, n_points=P, n_analog=A, analog_samples_per_frame=S,
                        point_rate=RATE, point_labels=labels) as w:
        for lo in range(0, frames, chunk):
            hi = min(frames, lo + chunk)
            w.write_frames(expected_points(lo, hi, P), analogs=expected_analogs(lo * S, hi * S))
    return path


class RecordingSource:
    """Wraps a c3dlazy byte source; ``reads`` lists every (offset, length) handed out."""

    def __init__(self, inner) -> None:
        self._inner = inner
        self.reads: list[tuple[int, int]] = []
        self.closed = False

    def read(self, offset: int, n: int, what: str = "bytes"):
        self.reads.append((offset, n))
        return self._inner.read(offset, n, what)

    def view(self, offset: int, n: int, what: str = "bytes"):
        self.reads.append((offset, n))
        return self._inner.view(offset, n, what)

    def close(self) -> None:
        self.closed = True
        self._inner.close()

    def __getattr__(self, name: str):
        return getattr(self._inner, name)


def record_sources(monkeypatch) -> list[RecordingSource]:
    """Every source c3dlazy.open makes from now on is recorded; returns the list of them."""
    made: list[RecordingSource] = []
    real = c3dlazy.file.make_source

    def fake(source, backend=None, **kw):
        src, owns = real(source, backend, **kw)
        made.append(RecordingSource(src))
        return made[-1], owns

    monkeypatch.setattr(c3dlazy.file, "make_source", fake)
    return made


def data_reads(reads: list[tuple[int, int]], data_offset: int) -> list[tuple[int, int]]:
    """The reads that touch the data section."""
    return [(o, n) for o, n in reads if o + n > data_offset]
