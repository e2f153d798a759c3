"""One upload being parsed: a :class:`~c3dlazy.push.PushReader` plus what the records need.

Framework-free and synchronous: the app decides *where* each step runs (on the
event loop for small pieces, on the worker pool for large ones); an
:class:`Ingest` only feeds bytes, folds the completed chunks into frame and
valid-sample counts, keeps the first error and accounts the CPU time spent.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable
from typing import Any

import numpy as np

from .. import verdict
from ..errors import C3DError
from ..limits import Limits
from ..push import PushReader

__all__ = ["TIME_LIMIT", "Ingest"]

#: error code of an upload whose decoding used up ``--max-seconds``
TIME_LIMIT = "TIME_LIMIT"


class Ingest:
    """The parse of one upload.

    ``feed(data)`` and ``finish()`` never raise for file content: a
    :class:`C3DError` (or the exhausted decode budget) is kept in ``error`` and
    every later call is a no-op, so the caller stops reading the body when
    ``done`` turns true.
    """

    def __init__(self, mode: str, *, name: str, chunk_frames: int, limits: Limits,
                 max_seconds: float, count_samples: bool = False,
                 size: int | None = None) -> None:
        self.mode = mode
        self.name = name
        self.max_seconds = float(max_seconds)
        # ``size``: the declared Content-Length (enforced by the HTTP layer), so the
        # layout is resolved as for the file itself
        self.reader = PushReader(mode=mode, limits=limits, chunk_frames=chunk_frames, name=name,
                                 size=size)
        self.count_samples = count_samples
        self.valid_counts: np.ndarray | None = None
        self.frames_read = 0
        self.bytes_fed = 0
        self.cpu_seconds = 0.0
        self.error: dict[str, Any] | None = None
        self.finished = False
        self._started = time.perf_counter()

    def __repr__(self) -> str:
        state = "error " + self.error["code"] if self.error else (
            "finished" if self.finished else "reading")
        return (f"<Ingest {self.name!r} {self.mode} {state}: {self.bytes_fed} bytes fed, "
                f"{self.frames_read} frames, {self.cpu_seconds:.3f} s CPU>")

    @property
    def done(self) -> bool:
        """True once the record is settled (an error, or the input ended)."""
        return self.finished or self.error is not None

    def feed(self, data: bytes | memoryview) -> None:
        """Parse the next bytes of the body."""
        if self.done:
            return
        self.bytes_fed += len(data)
        self._step(self.reader.feed, data)

    def finish(self) -> None:
        """End of the body: flush the last frames (strict: missing frames are an error)."""
        if self.done:
            return
        self._step(self.reader.close)
        self.finished = True

    def _step(self, call: Callable[..., Iterable[Any]], *args: Any) -> None:
        # thread_time: the CPU this thread spent, so waiting for the GIL or for a
        # worker under load never counts against the upload's budget
        t0 = time.thread_time()
        try:
            for chunk in call(*args):
                self._take(chunk)
        except C3DError as exc:
            self.error = verdict.refusal_record(exc)
        finally:
            self.cpu_seconds += time.thread_time() - t0
        if self.error is None and self.cpu_seconds > self.max_seconds:
            self.error = verdict.error_record(
                TIME_LIMIT, f"decoding used {self.cpu_seconds:.2f} s of CPU, over the budget of "
                            f"{self.max_seconds:g} s, after {self.bytes_fed} bytes")

    def _take(self, chunk: Any) -> None:
        self.frames_read = chunk.stop
        if self.count_samples:
            counts = verdict.valid_per_point(chunk)
            if self.valid_counts is None:
                self.valid_counts = np.zeros(counts.shape, dtype=np.int64)
            self.valid_counts += counts

    # ------------------------------------------------------------------ records
    def _settled_reader(self) -> Any | None:
        # a reader that never got past its parameters has no layout to report,
        # as a file refused at open() in ``verdict.validate``
        return self.reader if self.reader.ready else None

    def validation_record(self) -> dict[str, Any]:
        """The ``c3dlazy validate --json`` record of this upload."""
        return verdict.validation_record(self.name, self.mode, self._settled_reader(),
                                         self.frames_read, self.error,
                                         time.perf_counter() - self._started)

    def summary_record(self) -> dict[str, Any]:
        """The ``verdict.summarise`` record of this upload."""
        if self.error is not None:
            return verdict.summary_error_record(self.name, self.error)
        reader = self._settled_reader()
        if reader is None:  # finish() without error always leaves a ready reader
            return verdict.summary_error_record(
                self.name, verdict.error_record("INTERNAL", "input ended before its layout"))
        counts = self.valid_counts
        if counts is None:
            counts = np.zeros(reader.point_count, dtype=np.int64)
        return verdict.summary_record(reader, self.name, counts, self.frames_read)
