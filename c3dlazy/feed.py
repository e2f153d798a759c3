"""The incremental frame decoder: frame bytes in, decoded chunks out, as the bytes arrive.

One core for every forward-only input: the non-seekable stream backend of
:meth:`c3dlazy.C3DFile.iter_chunks` reads pieces from its stream and pushes them
here, and :class:`c3dlazy.PushReader` pushes what its caller feeds. Both decode
through the capture's :class:`~c3dlazy.codec.FrameCodec`, as every file read does.

Memory is bounded by the bytes that arrived plus a fixed budget: nothing is
allocated from a declared count. Pending bytes are at most one chunk
(``Limits.max_chunk_bytes``, or one frame when a frame is larger), the
calibration sample (``calibration.SAMPLE_BYTES``) and one block held back at the
end of the data so block padding can be told from frames when the input ends
(C3D-FORMAT.md 6.3: "read until the stream ends" counts exclude trailing all-zero
frames inside the final block). While a rotation section may end the frames of a
count the input settles (5.6, 5.9), the bytes from the block before its start are
held until the input shows whether it does, up to ``Limits.max_chunk_bytes`` (then
they are frames, and that is reported).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from .calibration import SAMPLE_BYTES
from .decode import FlagStats
from .errors import Severity, TruncatedError
from .feed_end import InputEnd
from .header import BLOCK
from .layout import held_text, padding_frames, report_size_count
from .pending import PendingBytes

__all__ = ["FrameFeed", "chunk_frames"]


def chunk_frames(frames: int, frame_bytes: int, budget: int) -> int:
    """Frames per chunk: ``frames``, cut so a chunk holds at most ``budget`` bytes
    (but always one frame, however large)."""
    if frame_bytes <= 0:
        return frames
    return max(1, min(frames, budget // frame_bytes))


class FrameFeed(InputEnd):
    """Turns frame bytes pushed in order into :class:`~c3dlazy.codec.Chunk` objects.

    ``capture`` is the parsed input (:class:`~c3dlazy.capture.Capture`: layout, sink,
    codec, the end-of-input checks its layout left); ``start`` is the input offset of the
    first byte that will be pushed; ``stats``: the pass's flag counters (the feed hands
    them to the decoder; the caller concludes from them).
    """

    def __init__(self, capture: Any, frames: int, start: int,
                 stats: FlagStats | None = None) -> None:
        lay = capture.layout
        self._cap = capture
        self._codec = capture.codec
        self._stats = stats
        self._sink = capture.sink
        self._fb = lay.frame_bytes
        self._d = lay.data_offset
        self._open_ended = lay.open_ended
        self._F: int | None = None if lay.open_ended else lay.frame_count
        self._declared = self._F    # the count a TRUNCATED report measures against
        self._k = chunk_frames(frames, self._fb,
                               min(capture.limits.max_chunk_bytes, capture.read_cap))
        self._at = start            # input offset of the next byte pushed
        self._lo = 0                # next frame to hand out
        # frame bytes from frame _lo on, not yet handed out
        self._pend = PendingBytes(self._k * self._fb + 2 * BLOCK)
        self._mv = memoryview(b"")  # the rest of the piece being pushed
        # the block padding after the last declared frame (and after a rotation section
        # that follows the frames) and the non-zero bytes seen in each, as they pass
        self._pads = self._tail_pads(capture) if self._F is not None else ()
        self._pad_nonzero = [0] * len(self._pads)
        self._finished = False
        # the input's size is known but its final block was not there at the parse: a
        # count taken from that size may still lose its padding frames, and the bytes
        # after the last frame are reported here, as the layout would for a file
        end = capture.end
        self._settle_padding = end.padding
        # the rule the layout took the count from, and the report of that count it left
        # to the end of the input (the count the input settles is the one it states)
        self._count_rule: str = end.count_rule
        self._count_code: str | None = end.count_code
        self._trailing_where = "end of file" if end.trailing else "end of stream"
        # a rotation section that starts among the frames the input may hold: a count
        # the input settles ends where it starts when the section is all there (a stated
        # count only when the input ends short of it), as the layout has it for a file
        self._stated_rot = self._F is not None and lay.file_size is None
        self._rot = self._pending_rotation(capture)
        self._rot_frames: int | None = None     # frames before it, once its start is here
        self._bounded: int | None = None        # the section's start, when it ends the frames
        n = min(self._F or 0, 256, max(1, SAMPLE_BYTES // max(1, self._fb)))
        self._sample = n if lay.analog_per_frame and self._fb else 0
        # the calibration is computed when there are analogs to decode, as a file read
        # computes it: no analog channel, or no frame (a count of 0), none (a parameter
        # nothing needs is no error; C3D-FORMAT.md 8: nothing else influences decoding)
        if lay.analog_per_frame and not self._sample and self._F != 0:
            self._calibrate(0)

    @property
    def frames_done(self) -> int:
        """Frames handed out so far."""
        return self._lo

    @property
    def chunk_frames(self) -> int:
        """Frames per chunk handed out (at most ``Limits.max_chunk_bytes`` of frame bytes)."""
        return self._k

    # -- bytes in ---------------------------------------------------------------------
    def _accept(self, data: bytes | bytearray | memoryview) -> memoryview:
        """The frame bytes of ``data``: what precedes the data start or follows the last
        declared frame is counted and dropped."""
        mv = memoryview(data)
        if mv.ndim != 1 or mv.itemsize != 1:
            mv = mv.cast("B")
        n = len(mv)
        lo = max(0, min(n, self._d - self._at))
        hi = n
        if self._F is not None and self._fb:
            hi = max(lo, min(n, self._d + self._F * self._fb - self._at))
        if hi < n:
            self._tally(mv[hi:], self._at + hi)
        self._at += n
        # a count from the size settles its padding in the final block of the input, which
        # ends after the last whole frame: those (fewer than a frame's) bytes are kept too
        return mv[lo:] if self._settle_padding else mv[lo:hi]

    def _have(self) -> int:
        return len(self._pend) + len(self._mv)

    def _certain(self, have: int | None = None) -> int:
        """Whole frames that may be handed out now (none that could still turn out to be
        block padding when the input ends here); ``have``: pending bytes (default: all)."""
        if have is None:
            have = self._have()
        whole = have // self._fb
        if self._rot is not None:   # none that could be padding before the section
            whole = min(whole, max(0, (self._rot[0] - BLOCK - self._d) // self._fb - self._lo))
        if self._F is not None:
            whole = min(whole, self._F - self._lo)
            if self._lo + whole == self._F and not self._settle_padding:
                return whole       # every declared frame is here: no truncation, no padding
        return min(whole, max(0, have - BLOCK) // self._fb)

    def _take(self, n: int) -> np.ndarray:
        """The next ``n`` pending bytes, from the buffered rest first, then the piece (each
        byte copied once, into the pending buffer)."""
        short = n - len(self._pend)
        if short > 0:
            self._pend.extend(self._mv[:short])
            self._mv = self._mv[short:]
        return self._pend.take(n)

    def _keep_rest(self) -> None:
        if len(self._mv):
            self._pend.extend(self._mv)
        self._mv = memoryview(b"")

    def absorb(self, data: bytes | bytearray | memoryview) -> bool:
        """The fast path of :meth:`push` for a small piece inside the frames that completes
        nothing: buffer it and return True (else nothing is done: call :meth:`push`)."""
        n = len(data)
        if self._finished or n > 4096 or (self._rot is not None and
                                         self._at + n >= self._rot[0]):
            return False
        end = None if self._F is None else self._d + self._F * self._fb
        if self._at + n <= self._d or (end is not None and not self._settle_padding
                                       and self._at >= -(-end // BLOCK) * BLOCK):
            # before the data start, or after the last frame and its block padding: counted
            if end is not None and self._at >= end:
                self._tally(memoryview(data), self._at)
            self._at += n
            return True
        if not self._fb or self._at < self._d or (end is not None and self._at + n > end):
            return False
        due = self._sample if self._sample and not self._codec.calibrated else self._k
        if self._certain(len(self._pend) + n) >= due:
            return False
        self._pend.extend(data)
        self._at += n
        return True

    def push(self, data: bytes | bytearray | memoryview) -> list:
        """Push the next bytes of the input; return the chunks they complete."""
        if self._finished:
            raise ValueError("the frame feed has ended")
        self._mv = self._accept(data)
        out: list = []
        if not self._fb:
            self._mv = memoryview(b"")
            return out
        if self._rot is not None and self._at >= self._rot[0]:
            self._keep_rest()
            self._settle_rotation(final=False)
        if self._sample and not self._codec.calibrated:
            self._keep_rest()
            if self._certain() < self._sample:
                return out
            self._calibrate(self._sample)
        while self._certain() >= self._k:
            out.append(self._emit(self._k))
        self._keep_rest()
        return out

    # -- decode ------------------------------------------------------------------------
    def _calibrate(self, n: int) -> None:
        """The analog calibration from the first ``n`` frames (the sample every backend
        uses); none without analogs to decode."""
        if self._codec.calibrated or not self._cap.layout.analog_per_frame:
            return
        recs = None
        if n:
            self._keep_rest()
            recs = self._codec.records(self._pend.head(n * self._fb), n)
        self._codec.calibrate_from(recs)

    def _emit(self, n: int):
        data = self._take(n * self._fb)
        chunk = self._codec.chunk(self._lo, self._codec.records(data, n), _no_sample,
                                  self._stats)
        self._lo += n
        self._cap.frames_arrived = self._lo
        return chunk

    # -- the end -----------------------------------------------------------------------
    def finish(self) -> list:
        """The input has ended: the remaining whole frames (and the diagnostics of the end).

        Strict mode raises :class:`TruncatedError` when declared frames are missing.
        """
        if self._finished:
            return []
        self._finished = True
        self._mv = memoryview(b"")
        if not self._fb:
            return self._frames_without_bytes()
        self._keep_rest()
        if self._rot is not None:
            self._settle_rotation(final=True)
        have = len(self._pend)
        whole = have // self._fb
        if self._F is not None:
            whole = min(whole, self._F - self._lo)
        total = self._lo + whole
        expected = self._declared
        if self._F is None or total < self._F or self._settle_padding:
            pad = padding_frames(self._pend.view(), self._d + self._lo * self._fb, total, self._fb,
                                  self._d) if have else 0
            if pad:
                self._report_padding(pad, total)
                whole -= pad
                total -= pad
                if self._settle_padding and expected is not None:
                    expected -= pad       # a count from the size: padding is not a frame
        if expected is not None and total < expected:
            self._sink.report("TRUNCATED", "data section",
                              f"the stream ended after {total} of {self._declared} declared "
                              "frames", raw=self._declared, chosen=total, severity=Severity.ERROR,
                              error=TruncatedError, offset=self._d + total * self._fb)
        if self._count_code is not None:
            report_size_count(self._sink, self._count_code, total, held_text(self._bounded))
        if total:
            self._calibrate(min(self._sample, total))
        out = []
        while whole > 0:
            n = min(self._k, whole)
            out.append(self._emit(n))
            whole -= n
        last_end = self._d + total * self._fb
        if self._cap.layout.file_size is not None and self._trailing_where == "end of stream":
            pass        # the input ended within the parameter window: the layout reported it
        elif self._F is not None and total == self._F:
            self._trailing_declared(last_end)
        else:
            tail = self._pend.view()
            pad_view = tail[:max(0, -(-last_end // BLOCK) * BLOCK - last_end)]
            self._trailing(last_end, len(tail), len(pad_view) - bytes(pad_view).count(0))
            pad_view.release()
            tail.release()
        if self._open_ended:
            self._end_of_stream()
        elif total != self._cap.layout.frame_count:   # (lenient) the frames present
            self._cap.count_from_stream(
                total, "end of stream (truncated)" if total != expected
                else "file size (before the rotation section)" if self._bounded is not None
                else "file size (block padding)")
        self._pend = PendingBytes()
        return out

    def _end_of_stream(self) -> None:
        self._sink.report("FRAMES_FROM_STREAM", "frame count",
                          f"no frame count stated (POINT:FRAMES saturated); the stream held "
                          f"{self._lo} frames", raw=None, chosen=self._lo,
                          severity=Severity.INFO)
        self._cap.count_from_stream(self._lo)

    def _frames_without_bytes(self) -> list:
        F = self._cap.layout.frame_count
        codec = self._codec
        out = [codec.chunk(lo, codec.empty_records(min(self._k, F - lo)), _no_sample,
                           self._stats) for lo in range(0, F, self._k)]
        self._lo = F
        return out


def _no_sample() -> None:
    """A fed input has no frames to look back at: its calibration is computed from the
    first frames as they pass (:meth:`FrameFeed._calibrate`), before any chunk."""
    return None
