"""The end of a fed input (:class:`c3dlazy.feed.FrameFeed`): block padding, a rotation
section after the frames, trailing bytes.

These rules settle where the frames of a pushed or streamed input end and what the bytes
after them are, the way :mod:`c3dlazy.layout` settles them for a file of the same size
(C3D-FORMAT.md 5.6, 5.9, 6.3). They are a mixin of ``FrameFeed``: they read and move its
frame state (``_pend``, ``_lo``, ``_F``, ...), declared below; ``_cap`` is the input's
:class:`~c3dlazy.capture.Capture`.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from .errors import Severity
from .layout import (
    padding_frames,
    report_padding,
    report_tail,
    rotation_after_frames,
    rotation_geometry,
    section_after,
    tail_plan,
)

if TYPE_CHECKING:
    from .pending import PendingBytes

__all__ = ["InputEnd"]


class InputEnd:
    """Padding, rotation-section and trailing-byte rules of a fed input (a mixin)."""

    # the frame state of FrameFeed these rules read and settle
    _cap: Any
    _sink: Any
    _fb: int                            # bytes per frame
    _d: int                             # data start offset
    _F: int | None                      # frame count, once known
    _declared: int | None               # the count a TRUNCATED report measures against
    _lo: int                            # next frame to hand out
    _at: int                            # input offset of the next byte
    _pend: PendingBytes                 # frame bytes from frame _lo on
    _settle_padding: bool
    _trailing_where: str
    _pads: tuple[tuple[int, int], ...]  # padding regions after the frames, in input order
    _pad_nonzero: list[int]             # ... and the non-zero bytes seen in each
    _rot: tuple[int, int] | None        # a rotation section still to settle
    _rot_frames: int | None
    _stated_rot: bool
    _bounded: int | None                # the start of the rotation section ending the frames
    _count_rule: str                    # the rule the count came from (for the padding)

    def _report_padding(self, pad: int, total: int, before_rotation: bool = False) -> None:
        report_padding(self._sink, pad, total, self._fb, self._d, self._count_rule,
                       before_rotation)
        self._cap.interp["padding_frames"] = pad

    # -- a rotation section after the frames (C3D-FORMAT.md 5.6, 5.9) ---------------------
    def _pending_rotation(self, cap: Any) -> tuple[int, int] | None:
        """``(start, bytes per frame)`` of a declared rotation section that starts among
        the frames whose count the input settles (``None``: there is none, or the layout
        settled it with the file's size)."""
        lay = cap.layout
        if not self._fb or not (cap.end.rotation or lay.file_size is None):
            return None
        geo = rotation_geometry(cap.index, cap.engine.override, lay.point_rate)
        if geo is None or geo[0] <= self._d:
            return None
        if self._F is not None and self._d + self._F * self._fb <= geo[0]:
            return None             # the frames end before it: nothing to settle
        return geo

    def _settle_rotation(self, final: bool) -> None:
        """Called with every byte in ``_pend`` once the input reaches the section's start,
        and when it ends. The frames end at the section when the input holds all of it
        (with the frames before it less their block padding); not when the input ends
        before, nor when a stated count's frames all arrive (it fits: its frames run on)."""
        assert self._rot is not None
        start = self._rot[0]
        if self._stated_rot and self._at >= self._d + (self._F or 0) * self._fb:
            self._rot = None
            return
        if self._at < start:
            if final:
                self._rot = None
            return
        if self._rot_frames is None:
            n = (start - self._d) // self._fb
            tail = self._pend.view()[:start - self._d - self._lo * self._fb]
            self._rot_frames = n - padding_frames(tail, self._d + self._lo * self._fb, n,
                                                  self._fb, self._d)
            tail.release()
        F = self._rot_frames
        # the geometry found at the start is kept: only the fit changes as bytes arrive
        rot = section_after(self._rot, self._cap.index.walk, F,
                            self._d + F * self._fb, self._at)
        if rot is None and final:
            self._rot = None            # the section is not all there: its bytes are frames
        elif rot is not None and (final or not self._stated_rot):
            self._end_frames_at(F, rot)
        elif len(self._pend) > self._cap.limits.max_chunk_bytes:
            self._give_up_rotation(start)

    def _give_up_rotation(self, start: int) -> None:
        """Holding more bytes to settle the section would let a declared size, not the
        input, decide the memory: the bytes from its start are read as frames."""
        self._sink.report("ROTATION_INVALID", "ROTATION:DATA_START",
                          f"the rotation section at byte {start} is not settled within the "
                          f"{self._cap.limits.max_chunk_bytes} bytes held back "
                          "(Limits.max_chunk_bytes); its bytes are read as frames",
                          raw=start, chosen="frames", severity=Severity.ERROR, offset=start)
        self._rot = None

    def _end_frames_at(self, F: int, rot: tuple[int, int]) -> None:
        """The frames are the ``F`` before the rotation section ``rot``: the bytes after
        them are its padding, the section and what follows (reported at the end)."""
        n = (rot[0] - self._d) // self._fb
        if n > F:
            self._report_padding(n - F, n, before_rotation=True)
        last_end = self._d + F * self._fb
        keep = last_end - self._d - self._lo * self._fb
        self._F, self._rot, self._bounded, self._settle_padding = F, None, rot[0], False
        if not self._stated_rot:
            self._declared = F       # a count from the size: these are all its frames
        self._pads = tuple((lo, hi) for lo, hi, _ in tail_plan(last_end, rot).pads)
        self._pad_nonzero = [0] * len(self._pads)
        rest = self._pend.view()[keep:]
        self._tally(rest, last_end)
        rest.release()
        self._pend.truncate(keep)

    def _tail_pads(self, cap: Any) -> tuple[tuple[int, int], ...]:
        """The padding regions after the declared frames, with a rotation section the
        parameters place after them (its fit in the input is only known at the end)."""
        end = self._d + (self._F or 0) * self._fb
        lay = cap.layout
        rot = rotation_after_frames(cap.index, cap.engine.override,
                                    lay.frame_count, lay.point_rate, end, None)
        return tuple((lo, hi) for lo, hi, _ in tail_plan(end, rot).pads)

    def _tally(self, mv: memoryview, at: int) -> None:
        """Count the non-zero bytes of ``mv`` (input offset ``at``) inside the padding."""
        if not self._pads or at >= self._pads[-1][1]:
            return              # past the last padding (the regions are in input order)
        for i, (lo, hi) in enumerate(self._pads):
            a, b = max(lo, at) - at, min(hi, at + len(mv)) - at
            if a < b:
                part = mv[a:b]
                self._pad_nonzero[i] += len(part) - bytes(part).count(0)

    def _trailing_declared(self, last_end: int) -> None:
        """Every declared frame arrived: the bytes after them, reported as the layout does
        for a file of the size the input had (a rotation section that does not fit it is
        no section there either)."""
        lay = self._cap.layout
        rot = rotation_after_frames(self._cap.index, self._cap.engine.override,
                                    self._F or 0, lay.point_rate, last_end, self._at)
        plan = tail_plan(last_end, rot)
        report_tail(self._sink, self._trailing_where, plan, self._at,
                    self._pad_nonzero[:len(plan.pads)])

    def _trailing(self, last_end: int, n: int, pad_nonzero: int) -> None:
        """Bytes after the last frame: zero padding to the next block is the normal layout
        (C3D-FORMAT.md 5.6); reported are the bytes beyond it and non-zero padding."""
        report_tail(self._sink, self._trailing_where, tail_plan(last_end, None),
                    last_end + n, [pad_nonzero])

