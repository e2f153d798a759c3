"""``c3dlazy.PushReader``: a sans-IO reader fed the bytes of a C3D file as they arrive.

For event loops and servers (an upload body arrives as a series of byte chunks)::

    r = c3dlazy.PushReader(mode="lenient")
    for piece in body:                 # any split, one byte at a time included
        for chunk in r.feed(piece):    # the chunks those bytes completed
            consume(chunk)
    for chunk in r.close():            # the end of the input
        consume(chunk)
    r.diagnostics, r.frame_count, r.point_labels, ...

No I/O and no threads: the caller moves the bytes. Each ``feed`` costs
O(len(data)) plus the decode of the frames it completes. The header and parameters
are parsed once, when the bytes they need have arrived (block 1, the parameter
section header, the 255-block parameter window or the end of the input); the frames
then go through the same incremental core as the stream backend of
:meth:`c3dlazy.C3DFile.iter_chunks` (:class:`c3dlazy.feed.FrameFeed`), so the
chunks, the frame count and the diagnostics are those of ``iter_chunks`` over a
non-seekable stream of the same bytes. Memory stays bounded by the bytes received
plus a fixed budget (``Limits.max_chunk_bytes``, the calibration sample, one block).
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from typing import Any

import numpy as np

from .decode import FlagStats
from .errors import C3DError, Diagnostic, LimitExceededError, Severity, TruncatedError, guard
from .feed import FrameFeed
from .file import C3DFile, Chunk, check_options, parse
from .header import BLOCK, Header
from .layout import FrameLayout
from .limits import Limits
from .parameters import Group, Parameter, ParameterIndex
from .source import FeedBuffer, NeedBytes

__all__ = ["PushReader"]


class PushReader:
    """Parse a C3D file from bytes pushed in with :meth:`feed`; decoded chunks come back.

    Parameters
    ----------
    mode:
        ``"lenient"`` (default: recover and record a diagnostic) or ``"strict"``.
    limits:
        :class:`~c3dlazy.Limits`; defaults are safe for untrusted input.
    unsigned:
        ``None`` detects unsigned files, ``True``/``False`` forces the reading.
    chunk_frames:
        Frames per chunk (cut so a chunk holds at most ``limits.max_chunk_bytes``).
    invalid_points:
        ``"flag"`` or ``"keep"`` (lenient only), as for :func:`c3dlazy.open`.
    name:
        What :attr:`name` answers (for records and logs).
    size:
        The input's total size in bytes when the caller knows it before the end (an
        HTTP ``Content-Length`` the server enforces, a file's size). The layout is then
        resolved as for a file of that size (the size settles header/parameter
        conflicts the same way), with the checks that need the final block run at
        :meth:`close`. More bytes than ``size`` raise ``SIZE_MISMATCH``; fewer are a
        truncation (strict: :class:`~c3dlazy.TruncatedError`).

    Once :attr:`ready`, the metadata answer as on a :class:`~c3dlazy.C3DFile`
    (``header``, ``parameters``, ``groups``, ``point_labels``, ``frame_count``,
    ``diagnostics``, ``interpretation``, ...). A file that states no frame count
    (``interpretation["open_ended"]``) has ``frame_count`` 0 until :meth:`close`.
    A :class:`~c3dlazy.C3DError` raised by :meth:`feed` or :meth:`close` ends the
    reader: later calls raise it again.
    """

    def __init__(self, mode: str = "lenient", limits: Limits | None = None,
                 unsigned: bool | None = None, chunk_frames: int = 1024, *,
                 invalid_points: str = "flag", name: str = "<push>",
                 size: int | None = None) -> None:
        check_options(mode, invalid_points)
        if isinstance(chunk_frames, bool) or not isinstance(chunk_frames, int) or \
                chunk_frames < 1:
            raise ValueError("chunk_frames must be a positive int")
        if unsigned not in (None, True, False):
            raise ValueError("unsigned must be None, True or False")
        if size is not None and (isinstance(size, bool) or not isinstance(size, int)
                                 or size < 0):
            raise ValueError("size must be None or a non-negative int")
        self._size = size
        self._mode = mode
        self._limits = limits or Limits()
        self._unsigned = unsigned
        self._chunk_frames = chunk_frames
        self._invalid_points = invalid_points
        self._name = name
        self._src = FeedBuffer(max_buffer=self._limits.max_stream_header_bytes, size=size)
        self._need = BLOCK          # try the parse once this many bytes are there
        self._file: C3DFile | None = None
        self._frames: FrameFeed | None = None
        self._error: C3DError | None = None
        self._stats: FlagStats | None = None   # ALL_POINTS_INVALID over the whole input
        self._closed = False
        self.bytes_received = 0

    # -- feeding -------------------------------------------------------------------------
    def feed(self, data: bytes | bytearray | memoryview) -> list[Chunk]:
        """Take the next bytes of the input; return the chunks they completed (maybe none)."""
        self._check_feedable()
        mv = memoryview(data)
        if mv.ndim != 1 or mv.itemsize != 1:
            mv = mv.cast("B")
        if self._size is not None and self.bytes_received + len(mv) > self._size:
            self._error = C3DError(f"more than the declared {self._size} bytes were fed",
                                   code="SIZE_MISMATCH", where="input",
                                   offset=self._size)
            raise self._error
        self.bytes_received += len(mv)
        if self._quietly_buffered(mv):
            return []
        with self._failing():
            out: list[Chunk] = []
            while self._file is None and len(mv):
                take = max(0, self._need - self._src.available)
                self._src.append(mv[:take])
                mv = mv[take:]
                if self._src.available >= self._need:
                    out += self._try_parse()
            if self._frames is not None and len(mv):
                out += self._decoding(self._frames.push, mv)
            return out

    def _quietly_buffered(self, mv: memoryview) -> bool:
        """Small pieces that complete nothing are only buffered (no decode, no safety-net
        set-up): one-byte feeds cost a few bytecodes each."""
        try:
            if self._frames is not None:
                return self._frames.absorb(mv)
            if self._src.available + len(mv) < self._need:
                self._src.append(mv)
                return True
        except MemoryError:
            self._error = LimitExceededError("resource exhausted while buffering pushed bytes",
                                             code="LIMIT_RESOURCES")
            raise self._error from None
        except C3DError as err:
            self._error = err
            raise
        return False

    def close(self) -> list[Chunk]:
        """End the input; return the remaining chunks.

        Strict mode raises :class:`~c3dlazy.TruncatedError` when declared frames are
        missing; lenient mode returns the whole frames present and records ``TRUNCATED``.
        An input that ends before its header and parameters raises the error
        :func:`c3dlazy.open` would raise for those bytes.
        """
        if self._error is not None:
            raise self._again()
        if self._closed:
            return []
        self._closed = True
        self._src.end()
        with self._failing():
            out: list[Chunk] = []
            if self._file is None:
                out += self._try_parse()
            if self._size is not None and self.bytes_received < self._size:
                assert self._file is not None
                self._file._sink.report(
                    "SIZE_MISMATCH", "input", f"the input ended after {self.bytes_received} "
                    f"of the declared {self._size} bytes", raw=self._size,
                    chosen=self.bytes_received, severity=Severity.ERROR, error=TruncatedError,
                    offset=self.bytes_received)
            assert self._frames is not None and self._file is not None
            out += self._decoding(self._frames.finish)
            if self._stats is not None and self.frames_done == self._file.frame_count:
                self._file._conclude_flags(self._stats)
            return out

    def _decoding(self, step, *args) -> list[Chunk]:
        """Run a frame step with the pass's flag counters handed to the decoder (as
        ``iter_chunks`` does), so a complete input settles ``ALL_POINTS_INVALID``."""
        f = self._file
        assert f is not None
        f._pass_stats = self._stats
        try:
            return step(*args)
        finally:
            f._pass_stats = None

    def _try_parse(self) -> list[Chunk]:
        """Parse header and parameters from what arrived; ``[]`` while bytes are missing."""
        try:
            f = parse(self._src, True, self._mode, self._limits, self._unsigned, self._name,
                      self._invalid_points)
        except NeedBytes as need:
            # every attempt asks for more than arrived, so attempts are few (block 1, the
            # parameter header, the parameter window) and each is O(bytes buffered)
            self._need = max(need.upto, self._src.available + 1)
            return []
        self._file = f
        if f.point_count and not f._flags_checked:
            self._stats = FlagStats()
        start, buffered = self._src.take_from(f.layout.data_offset)
        self._frames = FrameFeed(f, self._chunk_frames, start)
        return self._decoding(self._frames.push, buffered)

    def _check_feedable(self) -> None:
        if self._error is not None:
            raise self._again()
        if self._closed:
            raise ValueError("feed() after close()")

    @contextmanager
    def _failing(self) -> Iterator[None]:
        """The safety net of :func:`guard`; a C3DError ends the reader."""
        try:
            with guard("reading pushed bytes"):
                try:
                    yield
                except NeedBytes as exc:   # never leaves the parse attempt; a bug if it does
                    raise RuntimeError(f"bytes up to {exc.upto} wanted outside the parse") \
                        from None
        except C3DError as err:
            self._error = err
            raise

    def _again(self) -> C3DError:
        err = self._error
        assert err is not None
        return type(err)(str(err.args[0]) if err.args else err.code, code=err.code,
                         where=err.where, offset=err.offset)

    # -- state ---------------------------------------------------------------------------
    @property
    def ready(self) -> bool:
        """Header and parameters are parsed: the metadata below answer."""
        return self._file is not None

    @property
    def closed(self) -> bool:
        return self._closed

    @property
    def frames_done(self) -> int:
        """Frames returned in chunks so far."""
        return self._frames.frames_done if self._frames is not None else 0

    @property
    def chunk_frames(self) -> int:
        """Frames per chunk actually used (``chunk_frames`` cut to the chunk budget)."""
        return self._frames.chunk_frames if self._frames is not None else self._chunk_frames

    @property
    def file(self) -> C3DFile:
        """The parsed file (metadata only: its frames come out of :meth:`feed`)."""
        if self._file is None:
            raise C3DError("the header and parameters have not arrived yet (see .ready)",
                           code="NOT_READY", where=self._name)
        return self._file

    @property
    def name(self) -> str:
        return self._name

    @property
    def mode(self) -> str:
        return self._mode

    @property
    def limits(self) -> Limits:
        return self._limits

    # -- metadata, as on C3DFile ----------------------------------------------------------
    @property
    def header(self) -> Header:
        return self.file.header

    @property
    def layout(self) -> FrameLayout:
        return self.file.layout

    @property
    def parameters(self) -> Mapping[str, Parameter]:
        return self.file.parameters

    @property
    def groups(self) -> Mapping[str, Group]:
        return self.file.groups

    @property
    def parameter_index(self) -> ParameterIndex:
        return self.file.parameter_index

    def __getitem__(self, key: str) -> Any:
        return self.file[key]

    def __contains__(self, key: object) -> bool:
        return self._file is not None and key in self._file

    @property
    def diagnostics(self) -> list[Diagnostic]:
        """Every diagnostic so far (``[]`` before :attr:`ready`)."""
        return self._file.diagnostics if self._file is not None else []

    @property
    def interpretation(self) -> Mapping[str, Any]:
        return self.file.interpretation

    def unsigned_value(self, key: str) -> np.ndarray:
        return self.file.unsigned_value(key)

    @property
    def point_labels(self) -> list[str]:
        return self.file.point_labels

    @property
    def analog_labels(self) -> list[str]:
        return self.file.analog_labels

    @property
    def point_descriptions(self) -> list[str]:
        return self.file.point_descriptions

    @property
    def analog_descriptions(self) -> list[str]:
        return self.file.analog_descriptions

    @property
    def analog_units(self) -> list[str]:
        return self.file.analog_units

    @property
    def point_units(self) -> str:
        return self.file.point_units

    @property
    def raw_header(self) -> bytes:
        return self.file.raw_header

    @property
    def events(self) -> Any:
        """Header events and the ``EVENT`` group (:attr:`c3dlazy.C3DFile.events`)."""
        return self.file.events

    @property
    def force_platforms(self) -> Any:
        """The force platforms as described by the parameters (their signals are in the
        chunks' analogs)."""
        return self.file.force_platforms

    @property
    def point_types(self) -> Any:
        return self.file.point_types

    @property
    def frame_count(self) -> int:
        return self.file.frame_count

    @property
    def point_count(self) -> int:
        return self.file.point_count

    @property
    def analog_channel_count(self) -> int:
        return self.file.analog_channel_count

    @property
    def analog_samples_per_frame(self) -> int:
        return self.file.analog_samples_per_frame

    @property
    def point_rate(self) -> float:
        return self.file.point_rate

    @property
    def analog_rate(self) -> float:
        return self.file.analog_rate

    @property
    def first_frame(self) -> int:
        return self.file.first_frame

    @property
    def storage(self) -> str:
        return self.file.storage

    @property
    def processor(self) -> str:
        return self.file.processor

    def __repr__(self) -> str:
        state = "failed" if self._error is not None else "closed" if self._closed else \
            "ready" if self.ready else "waiting"
        what = ""
        if self._file is not None:
            f = self._file
            what = (f" {f.processor}/{f.storage} frames={f.frame_count} "
                    f"points={f.point_count} analog={f.analog_channel_count}x"
                    f"{f.analog_samples_per_frame}")
        return (f"<PushReader {self._name!r} {state} received={self.bytes_received} "
                f"frames_done={self.frames_done}{what}>")
