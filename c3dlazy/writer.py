"""Writing C3D files: :func:`write` (whole arrays), :class:`Writer` (streaming) and :func:`copy`.

Layout written (C3D-FORMAT.md 1-6, 8)
------------------------------------
* block 1: the header; block 2 onwards: the parameter section; the data
  section starts on the block right after it (header word 9 and
  ``POINT:DATA_START`` always agree). The file is padded with zeros to a whole
  block (``pad=False`` turns this off).
* Every number after header word 1 goes through :mod:`c3dlazy.numbers`
  (``FORMATS[processor]``), the only module that knows byte orders and VAX F.
* Parameter records carry their natural offsets (``5 + d + T + m`` /
  ``3 + m``) and the chain ends with a zero name-length byte (plus zero
  padding to the block end); byte 2 of the section is the exact block count.

Counts and long captures (6.1)
------------------------------
Header words 4/5 hold ``first_frame`` and ``min(first_frame + F - 1, 65535)``.
``POINT:FRAMES`` is an integer (the unsigned 16-bit pattern above 32767) while
``F < 65535`` and a real from 65535 on (``-1``/65535 as an integer is the
"saturated" marker of 7.2, so it is avoided). ``TRIAL:ACTUAL_START_FIELD`` /
``ACTUAL_END_FIELD`` hold the first and last frame numbers as two unsigned
words (low, high; omitted for an empty file); ``long_frames=True`` adds ``POINT:LONG_FRAMES``
(real). ``LABELS``/``DESCRIPTIONS``/``UNITS``/``SCALE``/``OFFSET`` with more
than 255 entries (any 1-D list value, in fact) continue in ``NAME2``,
``NAME3``... (8.1).

Data (5.1-5.5)
--------------
* points ``(F, P, 3)``; any non-finite coordinate marks the point invalid:
  ``W4 = -1`` and coordinates 0.
* integer storage: ``int16 = round(x / scale)`` (scale > 0); ``W4`` = camera
  mask (7 bits) in the high byte, residual in units of ``|scale|`` in the low
  byte. Float storage: coordinates as reals, ``W4`` is the real value of that
  same 16-bit word (``-1.0`` when invalid); the stored scale is negative.
* residuals ``(F, P)`` are in the coordinate units (like the reader's
  ``f.residuals``) and are stored as ``round(r / |scale|)`` (0-255); NaN
  means 0. Camera masks ``(F, P)`` are 0-127.
* integer files also get ``ANALOG:FORMAT = "SIGNED"`` (unless the caller gives
  ``"UNSIGNED"``, which allows samples 0..65535).
* analogs ``(F*S, A)`` are **physical values** (what ``f.analogs`` returns);
  stored = ``value / (SCALE[c] * GEN_SCALE) + OFFSET[c]`` (5.5). Float
  storage: ``SCALE = 1``, ``OFFSET = 0``, ``GEN_SCALE = 1`` unless given
  (``analog_scale=``, ``analog_offset=``, ``gen_scale=``). Integer storage:
  :func:`write` picks per-channel SCALE/OFFSET so each channel uses the 16-bit
  range (:mod:`c3dlazy.analog_encoding`); :class:`Writer` (which cannot see the
  data in advance) needs ``analog_scale=``. Codes are int16 (uint16 when
  ``ANALOG:FORMAT = "UNSIGNED"``); a value that is not finite or whose code
  falls outside raises ``ValueError`` naming the channel and sample.
  ``raw_analogs=True`` writes the given values as the stored codes/reals.
  More than 255 channels continue in ``SCALE2``/``OFFSET2``... (8.1).

Streaming
---------
:class:`Writer` writes the header and a parameter section sized for the worst
case (``POINT:FRAMES`` real), streams frames chunk by chunk (memory bounded by
the chunk), and on :meth:`Writer.close` seeks back and rewrites header and
parameter section with the final counts. A non-seekable target needs
``n_frames=`` up front (checked on close).
"""

from __future__ import annotations

import contextlib
import math
import os
from collections.abc import Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, BinaryIO

import numpy as np

from . import analog_encoding
from .errors import UnrepresentableError
from .numbers import FORMATS, NumberFormat

__all__ = ["GroupSpec", "HeaderEventSpec", "ParamSpec", "Writer", "copy", "write"]

BLOCK = 512
MAX_EVENTS = 18
_TYPE_CODES = {"char": -1, "byte": 1, "int": 2, "float": 4, "real": 4,
               -1: -1, 1: 1, 2: 2, 4: 4}
_TYPE_SIZE = {-1: 1, 1: 1, 2: 2, 4: 4}
# parameters the writer computes itself; give them through keyword arguments
_MANAGED = {
    ("POINT", "USED"), ("POINT", "FRAMES"), ("POINT", "DATA_START"), ("POINT", "SCALE"),
    ("POINT", "RATE"), ("POINT", "LONG_FRAMES"), ("POINT", "LABELS"),
    ("ANALOG", "USED"), ("ANALOG", "LABELS"),
    ("ANALOG", "SCALE"), ("ANALOG", "OFFSET"), ("ANALOG", "GEN_SCALE"),
    ("TRIAL", "ACTUAL_START_FIELD"), ("TRIAL", "ACTUAL_END_FIELD"),
}


@dataclass
class ParamSpec:
    """A parameter value with explicit type, dims, description and locked flag.

    ``type``: ``"char"``, ``"byte"``, ``"int"``, ``"float"`` (or -1, 1, 2, 4);
    ``None`` infers it from the value (str -> char, int8/uint8 -> byte,
    int16/uint16/Python int -> int, float -> float). ``dims`` overrides the
    dimensions (numeric: the element dims; char: including the string width
    first); the value is taken flat in Fortran order when ``dims`` is given.
    """

    value: Any
    type: str | int | None = None
    description: str | bytes = ""
    locked: bool = False
    dims: tuple[int, ...] | None = None
    #: the value bytes already in the target processor's format (``type`` and ``dims``
    #: required, ``value`` ignored): how :func:`c3dlazy.repair` keeps values bit for bit
    raw: bytes | None = None


@dataclass
class GroupSpec:
    """A group with a description/locked flag: ``{"NAME": GroupSpec({...params...}, "text")}``."""

    params: Mapping[str, Any] = field(default_factory=dict)
    description: str | bytes = ""
    locked: bool = False


@dataclass
class HeaderEventSpec:
    label: str
    time: float
    display: bool = True


# -- records ----------------------------------------------------------------------------
@dataclass
class _Rec:
    kind: str                   # "group" | "param"
    name: bytes
    gid: int                    # positive
    locked: bool = False
    desc: bytes = b""
    type: int = 0
    dims: tuple[int, ...] = ()
    value: Any = None           # char/byte: bytes; int: int64 array (pattern); float: float32 array
    raw: bytes | None = None    # value bytes already in the target format (copy)
    max_dims: int = 7           # copy writes what the reader accepted (the byte holds 255)
    origin: int | None = None   # copy: file offset of the source record

    @property
    def key(self) -> str:
        return self.name.decode("latin-1").rstrip(" ").upper()

    def value_bytes(self, fmt: NumberFormat) -> bytes:
        if self.raw is not None:
            return self.raw
        if self.type in (-1, 1):
            return bytes(self.value)
        if self.type == 2:
            return _u16_bytes(fmt, self.value)
        return fmt.encode_reals(np.asarray(self.value, dtype=np.float32))

    def encode(self, fmt: NumberFormat) -> bytes:
        n = len(self.name)
        if not 1 <= n <= 127:
            raise ValueError(f"name {self.name!r} must have 1-127 bytes")
        if any(c < 0x20 or c == 0x7F for c in self.name):
            raise ValueError(f"name {self.name!r} contains control bytes")
        if len(self.desc) > 255:
            raise ValueError(f"description of {self.name!r} has {len(self.desc)} bytes (max 255)")
        if not 1 <= self.gid <= 127:
            raise ValueError(f"group id {self.gid} of {self.name!r} must be 1-127")
        nl = (-n if self.locked else n) & 0xFF
        if self.kind == "group":
            body = bytes([len(self.desc)]) + self.desc
            head = bytes([nl, (-self.gid) & 0xFF]) + self.name
        else:
            if len(self.dims) > self.max_dims:
                raise ValueError(f"{self.name!r}: more than {self.max_dims} dimensions")
            if any(not 0 <= d <= 255 for d in self.dims):
                raise ValueError(f"{self.name!r}: dimensions {self.dims} must be 0-255")
            data = self.value_bytes(fmt)
            expect = _TYPE_SIZE[self.type] * math.prod(self.dims)
            if len(data) != expect:
                raise ValueError(f"{self.name!r}: {len(data)} value bytes for dims {self.dims}")
            body = bytes([self.type & 0xFF, len(self.dims)]) + bytes(self.dims) + data + \
                bytes([len(self.desc)]) + self.desc
            head = bytes([nl, self.gid]) + self.name
        off = 2 + len(body)
        if off > 32767:
            raise ValueError(f"record {self.name!r} has {off} bytes; the offset field holds 32767")
        return head + _u16_bytes(fmt, [off]) + body


def _u16_bytes(fmt: NumberFormat, values: Any) -> bytes:
    """Integers in -32768..65535 as 16-bit words (unsigned pattern above 32767)."""
    a = np.asarray(values, dtype=np.int64).reshape(-1)
    if a.size and (a.min() < -32768 or a.max() > 65535):
        raise ValueError(f"16-bit value out of range: {a.min()}..{a.max()}")
    return (a & 0xFFFF).astype(np.uint16).astype(fmt.uint16).tobytes()


def _text(s: str | bytes) -> bytes:
    return s if isinstance(s, bytes) else s.encode("utf-8")


def _char_param(name: str, strings: Sequence[str | bytes], *, width: int | None = None,
                dims: tuple[int, ...] | None = None) -> tuple[int, tuple[int, ...], bytes]:
    enc = [_text(s) for s in strings]
    w = max((len(s) for s in enc), default=0) if width is None else width
    if any(len(s) > w for s in enc):
        raise ValueError(f"{name}: string longer than the width {w}")
    data = b"".join(s.ljust(w, b" ") for s in enc)
    if dims is None:
        dims = (w, len(enc))
    return -1, dims, data


#: value bytes a record may hold so that its 16-bit offset field spans it (with a
#: 127-byte name, 2 + 7 dimension bytes and a 255-byte description to spare)
MAX_VALUE_BYTES = 32767 - 2 - 2 - 7 - 1 - 255


def _split_list(name: str, items: list, item_bytes: int = 1) -> list[tuple[str, list]]:
    """``NAME``, ``NAME2``... holding at most 255 entries each (C3D-FORMAT.md 8.1), and no
    more than a record's 16-bit offset can span (``item_bytes`` per entry)."""
    per = max(1, min(255, MAX_VALUE_BYTES // max(1, item_bytes)))
    if len(items) <= per:
        return [(name, items)]
    out = []
    for k, i in enumerate(range(0, len(items), per)):
        out.append((name if k == 0 else f"{name}{k + 1}", items[i:i + per]))
    return out


def _make_params(name: str, spec: Any, gid: int) -> list[_Rec]:
    """One caller value -> one or more records (1-D values > 255 entries are continued)."""
    if isinstance(spec, ParamSpec):
        value, tname, desc, locked, dims = spec.value, spec.type, spec.description, \
            spec.locked, spec.dims
    else:
        value, tname, desc, locked, dims = spec, None, "", False, None
    tcode = None if tname is None else _TYPE_CODES.get(tname)
    if tname is not None and tcode is None:
        raise ValueError(f"{name}: unknown type {tname!r}")
    dbytes = _text(desc)
    nbytes = name.encode("ascii")

    def rec(t: int, d: tuple[int, ...], v: Any, nm: bytes = nbytes) -> _Rec:
        return _Rec("param", nm, gid, locked, dbytes, t, tuple(int(x) for x in d), v)

    if isinstance(spec, ParamSpec) and spec.raw is not None:
        if tcode is None or dims is None:
            raise ValueError(f"{name}: a raw value needs type= and dims=")
        r = rec(tcode, dims, None)
        r.raw = bytes(spec.raw)
        return [r]

    is_char = tcode == -1 or (tcode is None and (
        isinstance(value, (str, bytes)) or
        (isinstance(value, (list, tuple)) and len(value) > 0 and
         all(isinstance(s, (str, bytes)) for s in value)) or
        (isinstance(value, np.ndarray) and value.dtype.kind in "US")))
    if is_char:
        if isinstance(value, (str, bytes)):
            b = _text(value)
            if dims is None:
                if len(b) > 255:
                    raise ValueError(f"{name}: string of {len(b)} bytes (max 255)")
                return [rec(-1, (len(b),), b)]
            return [rec(-1, dims, b.ljust(math.prod(dims), b" "))]
        if isinstance(value, np.ndarray):
            arr = value
            strings = list(arr.ravel(order="F").tolist())
            if dims is None:
                w = max((len(_text(s)) for s in strings), default=0)
                dims = (w, *arr.shape)
            _, d, data = _char_param(name, strings, width=dims[0] if dims else 1, dims=dims)
            return [rec(-1, d, data)]
        items = list(value)
        if dims is not None:
            _, d, data = _char_param(name, items, width=dims[0] if dims else 1, dims=dims)
            return [rec(-1, d, data)]
        out = []
        width = max((len(_text(s)) for s in items), default=0)
        for nm, part in _split_list(name, items, width):
            _, d, data = _char_param(nm, part)
            out.append(rec(-1, d, data, nm.encode("ascii")))
        return out
    # numeric
    arr = np.asarray(value)
    if arr.dtype.kind not in "biuf":
        raise ValueError(f"{name}: cannot store a value of dtype {arr.dtype}")
    if tcode is None:
        if arr.dtype.kind == "f":
            tcode = 4
        elif arr.dtype in (np.int8, np.uint8):
            tcode = 1
        else:
            tcode = 2
    parts: list[tuple[str, np.ndarray, tuple[int, ...]]]
    if dims is not None:
        values = arr.reshape(-1, order="F")
        if values.size != math.prod(dims):
            raise ValueError(f"{name}: {values.size} values for dims {dims}")
        parts = [(name, values, tuple(dims))]
    elif arr.ndim == 0:
        parts = [(name, arr.reshape(1), ())]
    elif arr.ndim == 1 and arr.size > 255:
        parts = [(nm, np.asarray(p), (len(p),)) for nm, p in _split_list(name, list(arr))]
    else:
        parts = [(name, arr.reshape(-1, order="F"), arr.shape)]
    out = []
    for nm, values, d in parts:
        if tcode == 4:
            v32 = np.asarray(values, dtype=np.float64).astype(np.float32)
            out.append(rec(4, d, v32, nm.encode("ascii")))
        elif tcode == 2:
            v = np.asarray(values)
            if v.dtype.kind == "f" and (not np.all(np.isfinite(v))
                                        or not np.all(v == np.round(v))):
                raise ValueError(f"{nm}: non-integral value for an int parameter")
            v = v.astype(np.int64)
            if v.size and (v.min() < -32768 or v.max() > 65535):
                raise ValueError(f"{nm}: value out of the 16-bit range")
            out.append(rec(2, d, v, nm.encode("ascii")))
        elif tcode == 1:
            v = np.asarray(values).astype(np.int64)
            if v.size and (v.min() < -128 or v.max() > 255):
                raise ValueError(f"{nm}: value out of the byte range")
            out.append(rec(1, d, (v & 0xFF).astype(np.uint8).tobytes(), nm.encode("ascii")))
        else:
            raise ValueError(f"{nm}: type {tcode} is not numeric")
    return out


# -- header ------------------------------------------------------------------------------
def _events(events: Iterable[Any] | None) -> list[tuple[bytes, float, bool]]:
    out = []
    for e in events or ():
        if isinstance(e, Mapping):
            label, time, disp = e["label"], e["time"], e.get("display", True)
        elif isinstance(e, HeaderEventSpec):
            label, time, disp = e.label, e.time, e.display
        else:
            t = tuple(e)
            label, time, disp = t[0], t[1], (t[2] if len(t) > 2 else True)
        b = label.encode("latin-1") if isinstance(label, str) else bytes(label)
        if len(b) > 4:
            raise ValueError(f"header event label {label!r} has more than 4 characters")
        out.append((b.ljust(4, b" "), float(time), bool(disp)))
    if len(out) > MAX_EVENTS:
        raise ValueError(f"{len(out)} header events; the header holds at most 18")
    return out


def _header(fmt: NumberFormat, *, P: int, AS: int, first: int, last: int, max_gap: int,
            scale: float, data_start: int, S: int, rate: float,
            events: list[tuple[bytes, float, bool]], label_range_key: int = 0,
            label_range_block: int = 0, event_key: int = 12345) -> bytes:
    for nm, v in (("point count", P), ("analog measurements per frame (A*S)", AS),
                  ("first frame", first), ("last frame", last), ("data start block", data_start),
                  ("analog samples per frame", S), ("max gap", max_gap)):
        if not 0 <= v <= 65535:
            raise ValueError(f"header {nm} {v} does not fit 16 bits")
    h = bytearray(BLOCK)
    h[0], h[1] = 2, 0x50
    h[2:12] = _u16_bytes(fmt, [P, AS, first, last, max_gap])
    h[12:16] = fmt.encode_reals(np.array([scale], np.float32))
    h[16:20] = _u16_bytes(fmt, [data_start, S])
    h[20:24] = fmt.encode_reals(np.array([rate], np.float32))
    h[294:302] = _u16_bytes(fmt, [label_range_key, label_range_block, event_key, len(events)])
    if events:
        n = len(events)
        h[304:304 + 4 * n] = fmt.encode_reals(np.array([e[1] for e in events], np.float32))
        for i, (label, _t, disp) in enumerate(events):
            h[376 + i] = 1 if disp else 0
            h[396 + 4 * i:400 + 4 * i] = label
    return bytes(h)


def _section(fmt: NumberFormat, records: list[_Rec], blocks: int | None = None) -> bytes:
    """Parameter section bytes (4-byte header, records, zero terminator, padding)."""
    body = b"".join(r.encode(fmt) for r in records)
    need = 4 + len(body) + 2                       # two zero bytes end the chain
    nblocks = -(-need // BLOCK)
    if blocks is None:
        blocks = nblocks
    if nblocks > blocks:
        raise ValueError(f"parameter section needs {nblocks} blocks, {blocks} reserved")
    if blocks > 255:
        raise ValueError(f"parameter section of {blocks} blocks; the format allows 255")
    head = bytes([1, 0x50, blocks, fmt.code])
    return (head + body).ljust(blocks * BLOCK, b"\0")


# -- target handling ----------------------------------------------------------------------
def _open_target(target: Any) -> tuple[BinaryIO, bool]:
    if isinstance(target, (str, os.PathLike)):
        return open(target, "w+b"), True
    if not hasattr(target, "write"):
        raise TypeError("target must be a path or a binary file object")
    return target, False


def _seekable(fh: Any) -> bool:
    try:
        return bool(fh.seekable())
    except (AttributeError, OSError, ValueError):
        return False


# -- the streaming writer --------------------------------------------------------------------
class Writer:
    """Stream a C3D file frame chunk by frame chunk (a context manager).

    >>> with Writer("out.c3d", n_points=2, point_rate=100.0) as w:   # doctest: +SKIP
    ...     for chunk in chunks:              # (n, 2, 3) arrays
    ...         w.write_frames(chunk)

    Analog values are physical (module doc). ``analog_scale``/``analog_offset``
    (scalar or per channel) and ``gen_scale`` set the calibration written; integer
    storage with analog channels needs ``analog_scale`` (the range is unknown while
    streaming) unless ``raw_analogs=True`` (values are the stored codes).
    ``default_metadata=False`` leaves out the POINT/ANALOG ``UNITS`` and
    ``DESCRIPTIONS`` defaults. ``ValueError``/``TypeError`` signal bad arguments.
    """

    def __init__(self, target: Any, *, n_points: int, n_analog: int = 0,
                 analog_samples_per_frame: int | None = None, analog_rate: float | None = None,
                 point_rate: float, storage: str = "float", scale: float | None = None,
                 processor: str = "intel", parameters: Mapping[str, Any] | None = None,
                 events: Iterable[Any] | None = None, point_labels: Sequence[str] | None = None,
                 analog_labels: Sequence[str] | None = None, n_frames: int | None = None,
                 first_frame: int = 1, long_frames: bool = False, max_gap: int = 0,
                 pad: bool = True, analog_scale: Any = None, analog_offset: Any = None,
                 gen_scale: float | None = None, raw_analogs: bool = False,
                 default_metadata: bool = True) -> None:
        if processor not in FORMATS:
            raise ValueError(f"processor must be one of {sorted(FORMATS)}, not {processor!r}")
        if storage not in ("float", "int"):
            raise ValueError(f"storage must be 'float' or 'int', not {storage!r}")
        self.fmt = FORMATS[processor]
        self.storage = storage
        self.P = int(n_points)
        self.A = int(n_analog)
        if self.P < 0 or self.A < 0:
            raise ValueError("n_points and n_analog must be >= 0")
        self.point_rate = float(point_rate)
        # a file with neither points nor analog channels has nothing a rate applies to
        empty = self.P == 0 and self.A == 0 and self.point_rate == 0
        if not (math.isfinite(self.point_rate) and (self.point_rate > 0 or empty)):
            raise ValueError(f"point_rate must be positive, not {point_rate!r}")
        if analog_samples_per_frame is not None:
            S = int(analog_samples_per_frame)
        elif analog_rate is not None and self.A:
            r = float(analog_rate) / self.point_rate
            S = round(r)
            if S < 1 or abs(r - S) > 1e-6 * max(1.0, r):
                raise ValueError(f"analog_rate / point_rate = {r:g} is not an integer; give "
                                 "analog_samples_per_frame")
        else:
            S = 1
        if S < 0 or (self.A and S < 1):
            raise ValueError("analog_samples_per_frame must be >= 1")
        self.S = S
        self.analog_rate = float(analog_rate) if analog_rate is not None else self.point_rate * S
        if scale is None:
            if storage == "int":
                raise ValueError("integer storage needs a scale (coordinate = int16 * scale)")
            scale = -1.0
        scale = float(scale)
        if scale == 0 or not math.isfinite(scale):
            raise ValueError(f"scale must be finite and non-zero, not {scale!r}")
        # the sign selects the storage (5.2); keep the float32 value the file will hold
        self.scale = float(np.float32(abs(scale) if storage == "int" else -abs(scale)))
        self.first_frame = int(first_frame)
        self.long_frames = bool(long_frames)
        self.max_gap = int(max_gap)
        self.pad = pad
        self.n_frames_hint = None if n_frames is None else int(n_frames)
        self.events = _events(events)
        labels = [f"P{i + 1:03d}" for i in range(self.P)] if point_labels is None \
            else list(point_labels)
        if len(labels) != self.P:
            raise ValueError(f"{len(labels)} point labels for {self.P} points")
        alabels = [f"A{i + 1:03d}" for i in range(self.A)] if analog_labels is None \
            else list(analog_labels)
        if len(alabels) != self.A:
            raise ValueError(f"{len(alabels)} analog labels for {self.A} channels")
        self._point_labels = labels
        self._analog_labels = alabels
        self._user = self._normalise_user(parameters)
        self._analog_unsigned = False
        fmtp = self._user_value("ANALOG", "FORMAT")
        if isinstance(fmtp, str) and fmtp.strip().upper() == "UNSIGNED":
            self._analog_unsigned = True
        self.raw_analogs = bool(raw_analogs)
        # POINT/ANALOG UNITS and DESCRIPTIONS defaults ("mm", "V", ""); repair() keeps only
        # what the source states
        self.default_metadata = bool(default_metadata)
        self.analog_calibration = analog_encoding.resolve(
            None, self.A, storage=storage, raw=self.raw_analogs, scale=analog_scale,
            offset=analog_offset, gen_scale=gen_scale, unsigned=self._analog_unsigned)

        self.frames = 0
        self._closed = False
        self._fh, self._owns = _open_target(target)
        try:
            self._seekable = _seekable(self._fh)
            if not self._seekable and self.n_frames_hint is None:
                raise ValueError("a non-seekable target needs n_frames= (counts cannot be "
                                 "patched on close)")
            self._start = self._fh.tell() if self._seekable else 0
            worst = max(self.n_frames_hint or 0, 65536)
            self._blocks = len(_section(self.fmt, self._records(worst, data_start=65535))) // BLOCK
            self.data_start = 2 + self._blocks
            if self.data_start > 65535:
                raise ValueError("data start block beyond 65535")
            self._fh.write(self._header_bytes(self.n_frames_hint or 0))
            self._fh.write(self._section_bytes(self.n_frames_hint or 0))
        except BaseException:
            if self._owns:
                self._fh.close()
            raise

    # -- parameters ---------------------------------------------------------------
    @staticmethod
    def _normalise_user(parameters: Mapping[str, Any] | None) -> list[tuple[str, GroupSpec]]:
        out: list[tuple[str, GroupSpec]] = []
        for gname, g in (parameters or {}).items():
            spec = g if isinstance(g, GroupSpec) else GroupSpec(dict(g))
            for pname in spec.params:
                if (gname.upper(), pname.upper()) in _MANAGED:
                    raise ValueError(f"{gname}:{pname} is written by the writer; use the "
                                     "keyword arguments (n_points, point_rate, scale, labels...)")
            out.append((gname, spec))
        return out

    def _user_value(self, group: str, name: str) -> Any:
        for gname, spec in self._user:
            if gname.upper() == group:
                for pname, v in spec.params.items():
                    if pname.upper() == name:
                        return v.value if isinstance(v, ParamSpec) else v
        return None

    def _records(self, frames: int, data_start: int | None = None) -> list[_Rec]:
        data_start = self.data_start if data_start is None else data_start
        first = self.first_frame
        last = first + frames - 1
        A = self.A
        cal = self.analog_calibration
        std: dict[str, dict[str, Any]] = {
            "POINT": {
                "USED": ParamSpec(np.int64(self.P), "int", "Number of points per frame", True),
                "FRAMES": (ParamSpec(np.float32(frames), "float", "Number of frames", True)
                           if frames >= 65535 else
                           ParamSpec(np.int64(frames), "int", "Number of frames", True)),
                "DATA_START": ParamSpec(np.int64(data_start), "int",
                                        "First block of the 3D data", True),
                "SCALE": ParamSpec(np.float32(self.scale), "float", "3D scale factor", True),
                "RATE": ParamSpec(np.float32(self.point_rate), "float", "3D frame rate (Hz)",
                                  True),
                "UNITS": ParamSpec("mm", "char", "Units of the 3D data"),
                "LABELS": ParamSpec(self._point_labels, "char", "Point labels"),
                "DESCRIPTIONS": ParamSpec([""] * self.P, "char", "Point descriptions"),
            },
            "ANALOG": {
                "USED": ParamSpec(np.int64(A), "int", "Number of analog channels", True),
                "RATE": ParamSpec(np.float32(self.analog_rate), "float",
                                  "Analog sample rate (Hz)", True),
                "GEN_SCALE": ParamSpec(np.float32(cal.gen_scale), "float",
                                       "General analog scale"),
                "SCALE": ParamSpec(cal.scale, "float", "Analog channel scales"),
                "OFFSET": ParamSpec(cal.offset, "int", "Analog channel offsets"),
                "UNITS": ParamSpec(["V"] * A, "char", "Analog units"),
                "LABELS": ParamSpec(self._analog_labels, "char", "Analog labels"),
                "DESCRIPTIONS": ParamSpec([""] * A, "char", "Analog descriptions"),
            },
            "TRIAL": {} if not frames else {
                "ACTUAL_START_FIELD": ParamSpec(np.array([first & 0xFFFF, first >> 16]), "int",
                                                "First frame (low word, high word)"),
                "ACTUAL_END_FIELD": ParamSpec(np.array([last & 0xFFFF, last >> 16]), "int",
                                              "Last frame (low word, high word)"),
            },
        }
        if not self.default_metadata:
            for g in ("POINT", "ANALOG"):
                for k in ("UNITS", "DESCRIPTIONS"):
                    del std[g][k]
        if self.storage == "int":
            # explicit, so no reader has to guess the signedness of the samples (5.5, 7.2)
            std["ANALOG"]["FORMAT"] = ParamSpec("UNSIGNED" if self._analog_unsigned else "SIGNED",
                                                "char", "Integer analog sample format")
        if self.long_frames:
            std["POINT"]["LONG_FRAMES"] = ParamSpec(np.float32(frames), "float",
                                                    "Number of frames", True)
        gdesc = {"POINT": "3-D point parameters", "ANALOG": "Analog data parameters",
                 "TRIAL": "Trial information"}
        groups: list[tuple[str, GroupSpec]] = [(k, GroupSpec(v, gdesc[k])) for k, v in std.items()]
        for gname, spec in self._user:
            hit = next((g for g in groups if g[0].upper() == gname.upper()), None)
            if hit is None:
                groups.append((gname, GroupSpec(dict(spec.params), spec.description,
                                                spec.locked)))
                continue
            merged = dict(hit[1].params)
            for pname, v in spec.params.items():
                old = next((k for k in merged if k.upper() == pname.upper()), None)
                if old is not None:
                    merged[old] = v
                else:
                    merged[pname] = v
            hit[1].params = merged
            if spec.description:
                hit[1].description = spec.description
            hit[1].locked = hit[1].locked or spec.locked
        if len(groups) > 127:
            raise ValueError("more than 127 groups")
        recs: list[_Rec] = []
        for gid, (gname, spec) in enumerate(groups, start=1):
            recs.append(_Rec("group", gname.encode("ascii"), gid, spec.locked,
                             _text(spec.description)))
            for pname, v in spec.params.items():
                recs.extend(_make_params(pname, v, gid))
        return recs

    def _section_bytes(self, frames: int) -> bytes:
        return _section(self.fmt, self._records(frames), self._blocks)

    def _header_bytes(self, frames: int) -> bytes:
        last = min(self.first_frame + frames - 1, 65535) if frames else 0
        first = min(self.first_frame, 65535)
        return _header(self.fmt, P=self.P, AS=self.A * self.S, first=first, last=last,
                       max_gap=self.max_gap, scale=self.scale, data_start=self.data_start,
                       S=self.S, rate=self.point_rate, events=self.events)

    # -- frames ----------------------------------------------------------------------------
    def _encode(self, points: Any, residuals: Any, camera_masks: Any, analogs: Any) -> bytes:
        P, A, S = self.P, self.A, self.S
        if points is None:
            if P:
                raise ValueError(f"points are required ({P} points per frame)")
            if analogs is None:
                raise ValueError("nothing to write: no points and no analogs")
            an = np.asarray(analogs)
            if an.ndim != 2 or an.shape[1] != A or an.shape[0] % max(S, 1):
                raise ValueError(f"analogs must have shape (n*{S}, {A}), not {an.shape}")
            n = an.shape[0] // S
            pts = np.zeros((n, 0, 3))
        else:
            pts = np.asarray(points, dtype=np.float64)
            if pts.ndim == 2 and P:
                pts = pts[None]
            if pts.ndim != 3 or pts.shape[1:] != (P, 3):
                raise ValueError(f"points must have shape (n, {P}, 3), not {pts.shape}")
            n = pts.shape[0]
        invalid = np.asarray(~np.isfinite(pts).all(axis=2))
        ascale = abs(self.scale)
        if residuals is None:
            res = np.zeros((n, P), np.int64)
        else:
            r = np.asarray(residuals, dtype=np.float64).reshape(n, P)
            r = np.where(invalid | np.isnan(r), 0.0, r)
            q = np.round(r / ascale)
            if q.size and (q.min() < 0 or q.max() > 255):
                raise ValueError("residuals must lie in 0..255 units of |scale| "
                                 f"(|scale| = {ascale:g})")
            res = q.astype(np.int64)
        if camera_masks is None:
            cam = np.zeros((n, P), np.int64)
        else:
            cam = np.asarray(camera_masks).reshape(n, P).astype(np.int64)
            cam = np.where(invalid, 0, cam)
            if cam.size and (cam.min() < 0 or cam.max() > 127):
                raise ValueError("camera masks have 7 bits (0..127)")
        w4 = np.where(invalid, -1, (cam << 8) | res)
        if A:
            if analogs is None:
                raise ValueError(f"analogs are required ({A} channels)")
            an = np.asarray(analogs, dtype=np.float64)
            if an.shape != (n * S, A):
                raise ValueError(f"analogs must have shape ({n * S}, {A}), not {an.shape}")
            an = self._stored_analogs(an).reshape(n, S * A)
        else:
            an = np.zeros((n, 0))
        if self.storage == "int":
            coords = np.where(invalid[..., None], 0.0, pts)
            q = np.round(coords / self.scale)
            if q.size and (q.min() < -32768 or q.max() > 32767):
                raise ValueError(f"coordinates overflow int16 with scale {self.scale:g}")
            block = np.empty((n, P, 4), np.int64)
            block[..., :3] = q
            block[..., 3] = w4
            words = np.concatenate([block.reshape(n, 4 * P), an.astype(np.int64)], axis=1)
            return _u16_bytes(self.fmt, words)
        block = np.empty((n, P, 4), np.float32)
        block[..., :3] = np.where(invalid[..., None], 0.0, pts)
        block[..., 3] = w4
        words = np.concatenate([block.reshape(n, 4 * P), an.astype(np.float32)], axis=1)
        return self.fmt.encode_reals(words)

    def _stored_analogs(self, values: np.ndarray) -> np.ndarray:
        """(n*S, A) caller values -> the values to store (codes for integer storage)."""
        first = self.frames * self.S
        if self.storage == "int":
            analog_encoding.check_finite(values, first)
        if not self.raw_analogs:
            return analog_encoding.encode_physical(
                values, self.analog_calibration, storage=self.storage,
                unsigned=self._analog_unsigned, first_sample=first)
        if self.storage == "float":
            return values
        lo, hi = (0, 65535) if self._analog_unsigned else (-32768, 32767)
        bad = (values != np.round(values)) | (values < lo) | (values > hi)
        if bad.any():
            row, col = np.argwhere(bad)[0]
            raise ValueError(f"raw analog channel {int(col)} sample {first + int(row)} is "
                             f"{values[row, col]:g}; integer codes must be integers in {lo}..{hi}")
        return values

    def write_frames(self, points: Any = None, residuals: Any = None, camera_masks: Any = None,
                     analogs: Any = None) -> int:
        """Append ``n`` frames; returns the total number of frames written so far."""
        if self._closed:
            raise ValueError("writer is closed")
        data = self._encode(points, residuals, camera_masks, analogs)
        fb = (4 * self.P + self.A * self.S) * (2 if self.storage == "int" else 4)
        n = len(data) // fb if fb else (0 if points is None else np.asarray(points).shape[0])
        self._fh.write(data)
        self.frames += n
        return self.frames

    def close(self) -> None:
        """Pad, then patch header and parameter section with the final frame count."""
        if self._closed:
            return
        self._closed = True
        try:
            fb = (4 * self.P + self.A * self.S) * (2 if self.storage == "int" else 4)
            end = (self.data_start - 1) * BLOCK + self.frames * fb
            if self.pad and end % BLOCK:
                self._fh.write(b"\0" * (BLOCK - end % BLOCK))
            if self._seekable:
                pos = self._fh.tell()
                self._fh.seek(self._start)
                self._fh.write(self._header_bytes(self.frames))
                self._fh.write(self._section_bytes(self.frames))
                self._fh.seek(pos)
            elif self.frames != self.n_frames_hint:
                raise ValueError(f"{self.frames} frames written but n_frames={self.n_frames_hint} "
                                 "was declared on a non-seekable target")
            self._fh.flush()
        finally:
            if self._owns:
                self._fh.close()

    def __enter__(self) -> Writer:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is not None and self._owns:
            self._closed = True
            self._fh.close()
            return
        self.close()


def _user_format(parameters: Mapping[str, Any] | None) -> Any:
    """The caller's ``ANALOG:FORMAT`` value (or None), looked up case-insensitively."""
    for gname, g in (parameters or {}).items():
        if gname.upper() == "ANALOG":
            params = g.params if isinstance(g, GroupSpec) else g
            for pname, v in params.items():
                if pname.upper() == "FORMAT":
                    return v.value if isinstance(v, ParamSpec) else v
    return None


def _chunk_frames(frame_values: int, target_bytes: int = 8 << 20) -> int:
    return max(1, target_bytes // max(1, frame_values * 8))


def write(target: Any, points: Any = None, *, residuals: Any = None, camera_masks: Any = None,
          analogs: Any = None, point_labels: Sequence[str] | None = None,
          analog_labels: Sequence[str] | None = None, point_rate: float,
          analog_rate: float | None = None, storage: str = "float", scale: float | None = None,
          processor: str = "intel", parameters: Mapping[str, Any] | None = None,
          events: Iterable[Any] | None = None, analog_scale: Any = None,
          analog_offset: Any = None, gen_scale: float | None = None, raw_analogs: bool = False,
          **options: Any) -> None:
    """Write a whole capture. See the module documentation for the encoding rules.

    ``points`` ``(F, P, 3)`` (NaN = invalid; may be ``None`` for analog-only
    files), ``analogs`` ``(F*S, A)`` physical values (what ``f.analogs``
    returns; stored codes with ``raw_analogs=True``). Integer storage without a
    ``scale`` picks ``max|x| / 32000``; without ``analog_scale`` it picks
    per-channel ``ANALOG:SCALE``/``OFFSET`` from the data
    (:mod:`c3dlazy.analog_encoding`). Extra ``options`` go to :class:`Writer`
    (``first_frame``, ``long_frames``, ``max_gap``, ``pad``,
    ``analog_samples_per_frame``).

    Raises ``ValueError``/``TypeError`` for arguments the format cannot hold
    (wrong shapes, values out of range, non-finite analog values with integer
    storage - naming the channel and sample).
    """
    pts = None if points is None else np.asarray(points)
    an = None if analogs is None else np.asarray(analogs)
    if an is not None and an.ndim == 1:
        an = an[:, None]
    A = 0 if an is None else an.shape[1]
    S = options.pop("analog_samples_per_frame", None)
    if pts is not None:
        if pts.ndim != 3 or pts.shape[2] != 3:
            raise ValueError(f"points must have shape (frames, points, 3), not {pts.shape}")
        F, P = pts.shape[0], pts.shape[1]
        if an is not None and A and S is None:
            if F == 0:
                S = None
            elif an.shape[0] % F:
                raise ValueError(f"{an.shape[0]} analog rows are not a multiple of {F} frames")
            else:
                S = an.shape[0] // F
    else:
        P = 0
        if an is None:
            raise ValueError("give points and/or analogs")
        if S is None:
            r = (analog_rate or point_rate) / point_rate
            S = round(r)
        F = an.shape[0] // S if S else 0
    if storage == "int" and scale is None:
        m = float(np.nanmax(np.abs(np.where(np.isfinite(pts), pts, np.nan)))) \
            if pts is not None and pts.size and np.isfinite(pts).any() else 0.0
        scale = m / 32000.0 if m > 0 else 0.1
    unsigned = isinstance(_user_format(parameters), str) and \
        _user_format(parameters).strip().upper() == "UNSIGNED"
    cal = analog_encoding.resolve(
        None if an is None else np.asarray(an, dtype=np.float64), A, storage=storage,
        raw=raw_analogs, scale=analog_scale, offset=analog_offset, gen_scale=gen_scale,
        unsigned=unsigned)
    rot = _Rotations.make(options, F, point_rate, FORMATS.get(processor))
    if rot is not None:
        parameters = rot.group(parameters)
    with Writer(target, n_points=P, n_analog=A, analog_samples_per_frame=S,
                analog_rate=analog_rate, point_rate=point_rate, storage=storage, scale=scale,
                processor=processor, parameters=parameters, events=events,
                point_labels=point_labels, analog_labels=analog_labels, n_frames=F,
                analog_scale=cal.scale, analog_offset=cal.offset, gen_scale=cal.gen_scale,
                raw_analogs=raw_analogs, **options) as w:
        if rot is not None:
            rot.place(w, F)          # before close() rewrites the parameter section
        step = _chunk_frames(4 * P + A * w.S)
        for i in range(0, F, step):
            j = min(F, i + step)
            w.write_frames(None if pts is None else pts[i:j],
                           None if residuals is None else np.asarray(residuals)[i:j],
                           None if camera_masks is None else np.asarray(camera_masks)[i:j],
                           None if an is None else an[i * w.S:j * w.S])


    if rot is not None:
        rot.append(target)


class _Rotations:
    """``write(..., rotations=(F x ratio, R, 4, 4), rotation_ratio=1, rotation_reliability=
    (F x ratio, R), rotation_labels=[...])``: the ROTATION section (C3D-FORMAT.md 5.9) after
    the data, at the next block; a matrix with a NaN is stored invalid (reliability -1)."""

    def __init__(self, values: bytes, R: int, ratio: int, rate: float, labels: list[str],
                 frames: int) -> None:
        self.values, self.R, self.ratio, self.labels = values, R, ratio, labels
        self.rate, self.frames = rate, frames
        self.start = ParamSpec(0, "int")
        self.block = 0

    @classmethod
    def make(cls, options: dict, F: int, point_rate: float,
             fmt: NumberFormat | None) -> _Rotations | None:
        m = options.pop("rotations", None)
        ratio = int(options.pop("rotation_ratio", 1))
        rel = options.pop("rotation_reliability", None)
        labels = options.pop("rotation_labels", None)
        if m is None or fmt is None:
            return None
        m = np.asarray(m, dtype=np.float64)
        if ratio < 1 or m.ndim != 4 or m.shape[2:] != (4, 4) or m.shape[0] != F * ratio:
            raise ValueError(f"rotations must have shape ({F} x rotation_ratio, R, 4, 4), "
                             f"not {m.shape}")
        ok = np.isfinite(m).all(axis=(2, 3))
        rel = np.where(ok, 0.0, -1.0) if rel is None else np.asarray(rel, dtype=np.float64)
        if rel.shape != m.shape[:2]:
            raise ValueError(f"rotation_reliability must have shape {m.shape[:2]}")
        rel = np.where(ok, rel, -1.0)
        cols = np.where(ok[..., None, None], m, 0.0).transpose(0, 1, 3, 2)  # column-major
        vals = np.concatenate([cols.reshape(m.shape[0], m.shape[1], 16), rel[..., None]], -1)
        R = m.shape[1]
        names = [f"R{i + 1:03d}" for i in range(R)] if labels is None else list(labels)
        return cls(fmt.encode_reals(vals.astype(np.float32).reshape(-1)), R, ratio,
                   point_rate * ratio, names, F)

    def group(self, parameters: Mapping[str, Any] | None) -> dict[str, Any]:
        out = dict(parameters or {})
        out["ROTATION"] = {"USED": ParamSpec(self.R, "int"), "DATA_START": self.start,
                           "RATE": float(self.rate), "RATIO": ParamSpec(self.ratio, "int"),
                           "FRAMES": ParamSpec(self.frames, "int"),
                           "LABELS": list(self.labels) or [""]}
        return out

    def place(self, w: Writer, F: int) -> None:
        if not w._seekable:
            raise ValueError("rotations need a seekable target")
        fb = (4 * w.P + w.A * w.S) * (2 if w.storage == "int" else 4)
        self.block = w.data_start + -(-(F * fb) // BLOCK)
        if self.block > 65535:
            raise ValueError("the rotation section would start beyond block 65535")
        self.start.value = self.block if self.block < 32768 else self.block - 65536

    def append(self, target: Any) -> None:
        at = (self.block - 1) * BLOCK
        if isinstance(target, (str, os.PathLike)):
            with open(target, "r+b") as fh:
                self._write(fh, at)
        else:
            self._write(target, at)

    def _write(self, fh: Any, at: int) -> None:
        end = fh.seek(0, os.SEEK_END)
        if end < at:
            fh.write(b"\0" * (at - end))
        fh.seek(at)
        fh.write(self.values)
        pad = -len(self.values) % BLOCK
        fh.write(b"\0" * pad)
        fh.flush()


# -- copy ----------------------------------------------------------------------------------
def _recode_words(raw: bytes, src: NumberFormat, dst: NumberFormat, kind: int) -> bytes:
    if src.name == dst.name or kind in (-1, 1) or not raw:
        return raw
    if kind == 2:
        return np.frombuffer(raw, dtype=src.uint16).astype(dst.uint16).tobytes()
    vals, _reserved = src.reals(raw)
    return dst.encode_reals(vals)


@contextlib.contextmanager
def _unrepresentable(where: str) -> Iterator[None]:
    """File content the writer cannot encode is an :class:`UnrepresentableError`, not the
    ``ValueError`` the same check gives a caller's argument in :func:`write`."""
    try:
        yield
    except ValueError as exc:
        raise UnrepresentableError(f"cannot re-encode {where}: {exc}", code="UNREPRESENTABLE",
                                   where=where) from exc


def _copy_records(f: Any, sfmt: NumberFormat, dfmt: NumberFormat) -> list[_Rec]:
    """Every group and parameter record of ``f`` in file order, value bytes in ``dfmt``."""
    index = f.parameter_index
    names = {r.group_id: r.key for r in index.records if r.kind == "group"}
    recs: list[_Rec] = []
    for ref in index.records:
        desc = index.description_bytes(ref)
        if ref.kind == "group":
            recs.append(_Rec("group", bytes(ref.name_raw), ref.group_id, ref.locked, desc))
            continue
        where = f"{names.get(ref.group_id, f'group id {ref.group_id}')}:{ref.key}"
        with _unrepresentable(where):
            raw = _recode_words(index.value_bytes(ref), sfmt, dfmt, ref.type)
        recs.append(_Rec("param", bytes(ref.name_raw), ref.group_id, ref.locked, desc, ref.type,
                         tuple(ref.dims), None, raw, max_dims=255, origin=ref.offset))
    return recs


def _param_recs(f: Any, recs: list[_Rec], key: str) -> list[_Rec]:
    """The record the reader uses for ``key`` (its look-up, aliases included), if any."""
    p = f.parameter_index.find(key)
    if p is None:
        return []
    return [r for r in recs if r.kind == "param" and r.origin == p.record.offset]


def _set_first_number(rec: _Rec, value: float, fmt: NumberFormat) -> None:
    """Replace the first element of a numeric record's value (the count it states)."""
    if not rec.raw or rec.type == -1:
        return
    size = _TYPE_SIZE[rec.type]
    if len(rec.raw) < size:
        return
    if rec.type == 4:
        head = fmt.encode_reals(np.array([value], np.float32))
    elif rec.type == 2:
        head = _u16_bytes(fmt, [int(value)])
    else:
        head = bytes([int(value) & 0xFF])
    rec.raw = head + rec.raw[size:]


def _state_decisions(f: Any, recs: list[_Rec], fmt: NumberFormat) -> None:
    """Counts the reader settled from the file size, stated so the copy needs no size.

    With frames, the copy's exact size settles the same conflicts the same way (and the
    header words below are set to the decisions). A copy without frames has no size to
    settle anything, so the count parameters that lost are rewritten to the decision.
    """
    lay = f.layout
    if lay.frame_count:
        return
    for group, name, value in (("POINT", "USED", lay.point_count),
                               ("ANALOG", "USED", lay.analog_channel_count)):
        for r in _param_recs(f, recs, f"{group}:{name}"):
            with _unrepresentable(f"{group}:{name}"):
                _set_first_number(r, value, fmt)
    h = f.header
    header_says_float = math.isfinite(h.scale) and h.scale < 0
    if lay.point_count or lay.analog_per_frame:
        for r in _param_recs(f, recs, "POINT:SCALE"):
            if r.type == 4 and r.raw:
                stated = float(fmt.reals(r.raw[:4])[0][0])
                if not math.isfinite(stated) or stated == 0 or \
                        (stated < 0) != (lay.storage == "float") or \
                        header_says_float != (lay.storage == "float"):
                    with _unrepresentable("POINT:SCALE"):
                        _set_first_number(r, lay.scale, fmt)


def _copy_header(f: Any, sfmt: NumberFormat, dfmt: NumberFormat, data_start: int) -> bytes:
    """Block 1 with its stated values, the data pointer, and the counts the reader decided."""
    h, lay = f.header, f.layout
    P, AS, S = lay.point_count, lay.analog_per_frame, lay.analog_samples_per_frame
    first, last = _frame_statement(f) or (h.first_frame, h.last_frame)
    if not AS:
        AS, S = h.analog_per_frame if lay.analog_channel_count else 0, \
            h.analog_samples_per_frame
    scale = h.scale
    if not math.isfinite(scale) or scale == 0 or (scale < 0) != (lay.storage == "float"):
        scale = lay.scale if (P or AS) else scale
    with _unrepresentable("the header"):
        if sfmt.name == dfmt.name:
            hb = bytearray(f.raw_header)
            hb[0] = 2
            hb[2:10] = _u16_bytes(dfmt, [P, AS, first, last])
            hb[16:20] = _u16_bytes(dfmt, [data_start, S])
            if scale != h.scale or (scale == scale) != (h.scale == h.scale):
                hb[12:16] = dfmt.encode_reals(np.array([scale], np.float32))
            return bytes(hb)
        events = [(e.label.encode("latin-1", "replace")[:4].ljust(4, b" "), e.time, e.display)
                  for e in h.events]
        return _header(dfmt, P=P, AS=AS, first=first, last=last,
                       max_gap=h.max_gap, scale=scale, data_start=data_start, S=S,
                       rate=h.frame_rate, events=events, label_range_key=h.label_range_key,
                       label_range_block=h.label_range_block, event_key=h.event_label_key)


def _copy_section(f: Any, recs: list[_Rec], fmt: NumberFormat) -> tuple[bytes, int]:
    """The parameter section and the data start block it leaves (POINT:DATA_START set)."""
    if not recs:
        return bytes([1, 0x50, 1, fmt.code]).ljust(BLOCK, b"\0"), 3
    names = {r.gid: r.key for r in recs if r.kind == "group"}

    def encoded(blocks: int | None) -> bytes:
        for r in recs:
            with _unrepresentable(f"{names.get(r.gid, f'group id {r.gid}')}:{r.key}"
                                  if r.kind == "param" else f"group {r.key}"):
                r.encode(fmt)
        with _unrepresentable("the parameter section"):
            return _section(fmt, recs, blocks)

    section = encoded(None)
    data_start = 2 + len(section) // BLOCK
    data_recs = [r for r in _param_recs(f, recs, "POINT:DATA_START")
                 if r.type == 2 and r.raw is not None and len(r.raw) >= 2]
    for r in data_recs:
        r.raw = _u16_bytes(fmt, [data_start]) + (r.raw or b"")[2:]
    if data_recs:
        section = encoded(len(section) // BLOCK)
    return section, data_start


def _copy_frames(f: Any, fh: BinaryIO, sfmt: NumberFormat, dfmt: NumberFormat) -> int:
    """Write the ``f.frame_count`` frames the reader resolves; returns the bytes written."""
    layout = f.layout
    fb = layout.frame_bytes
    n = layout.frame_count if layout.data_start_block > 0 else 0
    written = 0
    if fb and n:
        step = max(1, (4 << 20) // fb)
        kind = 2 if layout.storage == "int" else 4
        for i in range(0, n, step):
            j = min(n, i + step)
            raw = f.read_raw_frames(i, j)
            with _unrepresentable(f"the frame data (frames {i}..{j - 1})"):
                fh.write(_recode_words(bytes(raw), sfmt, dfmt, kind))
            written += (j - i) * fb
    return written


def _counted_from_size(f: Any) -> bool:
    """Did the reader take the frame count from the file size (not from a stated count)?"""
    source = str(f.interpretation.get("frame_count_source", ""))
    return source.startswith(("file size", "end of stream"))


def _frame_statement(f: Any) -> tuple[int, int] | None:
    """Header words 4-5 (first, last) that state a frame count the reader took from the
    file size (none stated, or all stated ones beyond the file): the copy holds exactly
    those frames, so the size would no longer decide the same way (a stated count could
    fit, trailing zero frames could pass for block padding). None when not needed or when
    16 bits cannot hold it."""
    F = f.layout.frame_count
    first = f.header.first_frame
    if not F or not _counted_from_size(f) or first + F - 1 > 65535:
        return None
    return first, first + F - 1


def _check_padding_block(f: Any) -> None:
    """Without a header statement, the zero block after the data must not let a stated
    count fit that the source's size did not."""
    lay = f.layout
    if not lay.frame_count or not _counted_from_size(f) or _frame_statement(f) is not None \
            or not lay.frame_bytes:
        return
    room = lay.frame_count + BLOCK // lay.frame_bytes
    stated = f.interpretation.get("frame_count_candidates") or {}
    hit = [k for k, v in stated.items() if lay.frame_count < v <= room]
    if hit:
        raise UnrepresentableError(
            f"the frame count {lay.frame_count} comes from the file size; header words 4-5 "
            f"cannot state it (first frame {f.header.first_frame}) and {hit[0]} "
            f"({stated[hit[0]]}) would fit the copy", code="UNREPRESENTABLE",
            where="frame count")


def copy(src: Any, dst: Any, *, processor: str | None = None, pad: bool = False) -> None:
    """Losslessly re-encode ``src`` (opened leniently) into ``dst``.

    Every parameter and group record is re-written in its original order (also
    duplicates, orphans, parameters the reader does not interpret and more than 7
    dimensions) with its raw name, group id, type, dims, value bytes, description
    and locked flag; ``POINT:DATA_START`` is updated. The header keeps its stated
    values (frames, rate, events...) except the parameter and data pointers and the
    counts the reader decided (points, analog values per frame, samples per frame,
    the storage sign of the scale, a frame range counted from the size). A copy without
    frames has no size to settle a conflict the source's size settled: there
    ``POINT:USED``, ``ANALOG:USED`` and ``POINT:SCALE`` are rewritten to the reader's
    decisions. The data are the
    ``f.frame_count`` frames the reader resolves; when it counted them from the file
    size, header words 4-5 state that count (else, where 16 bits cannot, one zero block
    follows block-aligned data so trailing all-zero frames are not taken for padding).
    With the same processor (default)
    all value bytes are copied verbatim; with another ``processor`` integers are
    byte-swapped and reals re-encoded (a DEC reserved operand becomes NaN).

    Raises :class:`UnrepresentableError` (a :class:`C3DError`) naming the record
    when the content cannot be written as it is: a record longer than its 16-bit
    offset can span (:func:`c3dlazy.repair` splits those), a real VAX F cannot
    hold (NaN, infinity, beyond 2**127), more than 255 parameter blocks.
    ``ValueError``/``TypeError`` only for bad arguments (``processor``, ``dst``).
    """
    from .file import open as c3d_open

    if processor is not None and processor not in FORMATS:
        raise ValueError(f"processor must be one of {sorted(FORMATS)}, not {processor!r}")
    with c3d_open(src, mode="lenient") as f:
        sfmt = FORMATS[f.processor]
        dfmt = FORMATS[processor or f.processor]
        recs = _copy_records(f, sfmt, dfmt)
        _state_decisions(f, recs, dfmt)
        _check_padding_block(f)
        section, data_start = _copy_section(f, recs, dfmt)
        header = _copy_header(f, sfmt, dfmt, data_start)
        fh, owns = _open_target(dst)
        try:
            fh.write(header)
            fh.write(section)
            written = _copy_frames(f, fh, sfmt, dfmt)
            end = (data_start - 1) * BLOCK + written
            if pad and end % BLOCK:
                fh.write(b"\0" * (BLOCK - end % BLOCK))
                end += BLOCK - end % BLOCK
            if written and end % BLOCK == 0 and _counted_from_size(f) and \
                    _frame_statement(f) is None:
                # a count the reader takes from the size drops all-zero frames inside a
                # block-aligned final block (padding, C3D-FORMAT.md 6.3): one zero block
                # after the data makes that block padding, and the frames stay frames
                fh.write(b"\0" * BLOCK)
            fh.flush()
        finally:
            if owns:
                fh.close()
