"""The writer's promise on every file the reader opens (issue 15), shared by the ``copy`` fuzz
target and the tests.

For any input that ``c3dlazy.open(..., mode="lenient")`` accepts, ``c3dlazy.copy()`` either

* writes a file that re-opens leniently with identical counts, points, residuals, camera
  masks, analogs, header events and parameter values (each value equal, or both sides
  raising the same ``C3DError`` code), or
* raises a ``C3DError`` subclass (never ``code="INTERNAL"``) - for content it cannot
  encode an ``UnrepresentableError`` naming the record.

Anything else (a ``ValueError`` or other stray exception, a copy that does not re-open or
differs) raises :class:`fuzz.promise.PromiseBroken`. :func:`check_copy` returns
``"rejected"`` (the reader refused the input: not the writer's business), ``"refused:CODE"``
or ``"copied"``. Parameter values the copy rewrites by design are compared with the
reader's decision instead: ``POINT:DATA_START`` (the new data block) and, in a copy without
frames, ``POINT:USED``, ``ANALOG:USED`` and ``POINT:SCALE`` (see :func:`c3dlazy.copy`).
"""

from __future__ import annotations

import io
from typing import Any

import numpy as np

import c3dlazy
from c3dlazy.errors import C3DError
from fuzz.promise import PromiseBroken

__all__ = ["ARRAYS", "check_copy", "compare"]

ARRAYS = ("points", "residuals", "camera_masks", "analogs")
COUNTS = ("frame_count", "point_count", "analog_channel_count", "analog_samples_per_frame",
          "storage")


def _broken(step: str, message: str, exc: BaseException | None = None) -> PromiseBroken:
    return PromiseBroken(message, source="copy", mode="lenient", step=step, exc=exc)


def _get(step: str, fn: Any) -> tuple[str, Any]:
    """('ok', value) or ('error', code); anything but a C3DError breaks the promise."""
    try:
        return "ok", fn()
    except C3DError as exc:
        if exc.code == "INTERNAL":
            raise _broken(step, f"INTERNAL error: {exc}", exc) from exc
        return "error", exc.code


def _same(a: Any, b: Any) -> bool:
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray) or isinstance(a, np.generic):
        x, y = np.asarray(a), np.asarray(b)
        if x.dtype != y.dtype or x.shape != y.shape:
            return False
        if x.dtype.kind == "f":
            return x.tobytes() == y.tobytes() or bool(np.array_equal(x, y, equal_nan=True))
        return bool(np.array_equal(x, y))
    if isinstance(a, (list, tuple)) and isinstance(b, (list, tuple)):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b, strict=True))
    return bool(a == b)


def _events(f: Any) -> list:
    return [(e.label, np.float32(e.time).tobytes(), e.display) for e in f.header.events]


def _decided(src: Any) -> dict[str, Any]:
    """Parameters the copy rewrites by design, with the value each must hold."""
    lay = src.layout
    find = src.parameter_index.find
    out: dict[str, Any] = {}
    wanted = [("POINT:DATA_START", None)]
    if not lay.frame_count:
        wanted += [("POINT:USED", lay.point_count), ("ANALOG:USED", lay.analog_channel_count),
                   ("POINT:SCALE", None)]
    for key, value in wanted:
        p = find(key)                  # the record the reader uses (aliases included)
        if p is not None:
            out[p.key] = value
    return out


def compare(src: Any, dst: Any) -> None:
    """Raise PromiseBroken unless ``dst`` (the re-opened copy) holds what ``src`` holds."""
    for name in COUNTS:
        a = _get(name, lambda n=name: getattr(src, n))
        b = _get(name, lambda n=name: getattr(dst, n))
        if a != b:
            raise _broken("compare", f"{name}: source {a}, copy {b}")
    if _events(src) != _events(dst):
        raise _broken("compare", f"header events differ: {_events(src)} / {_events(dst)}")
    for name in ARRAYS:
        a = _get(name, lambda n=name: np.asarray(getattr(src, n)[:]))
        b = _get(name, lambda n=name: np.asarray(getattr(dst, n)[:]))
        if a[0] != b[0] or (a[0] == "error" and a != b) or \
                (a[0] == "ok" and not _same(a[1], b[1])):
            raise _broken("compare", f"{name} differ after the copy "
                                     f"({a[0]} {getattr(a[1], 'shape', a[1])} / "
                                     f"{b[0]} {getattr(b[1], 'shape', b[1])})")
    keys_a, keys_b = list(src.parameters), list(dst.parameters)
    if keys_a != keys_b:
        raise _broken("compare", f"parameter keys differ: {set(keys_a) ^ set(keys_b)}")
    decided = _decided(src)
    for key in keys_a:
        a = _get(key, lambda k=key: src.parameters[k].value)
        b = _get(key, lambda k=key: dst.parameters[k].value)
        if key in decided and src.parameters[key].type_code != -1:
            want = decided[key]       # a character value is not rewritten: compared below
            got = np.ravel(b[1]) if b[0] == "ok" else np.zeros(0)
            if want is not None and got.size and np.isfinite(got[0]) and \
                    int(got[0]) & 0xFFFF != want & 0xFFFF:
                raise _broken("compare", f"{key} = {b[1]} in the copy, the reader decided {want}")
            continue
        if a[0] != b[0] or not _same(a[1], b[1]):
            raise _broken("compare", f"parameter {key}: source {a}, copy {b}")


def check_copy(data: bytes, *, limits: c3dlazy.Limits | None = None) -> str:
    """Run the copy promise on ``data`` (see the module doc)."""
    data = bytes(data)
    try:
        src = c3dlazy.open(data, mode="lenient", limits=limits)
    except C3DError:
        return "rejected"            # the reader's promise (fuzz.promise) covers refusals
    with src:
        out = io.BytesIO()
        try:
            c3dlazy.copy(data, out)
        except C3DError as exc:
            if exc.code == "INTERNAL":
                raise _broken("copy", f"INTERNAL error: {exc}", exc) from exc
            if isinstance(exc, c3dlazy.UnrepresentableError) and not exc.where:
                raise _broken("copy", f"UnrepresentableError names no record: {exc}",
                              exc) from exc
            return f"refused:{exc.code}"
        except Exception as exc:
            raise _broken("copy", f"{type(exc).__name__} escaped copy(): {exc}", exc) from exc
        try:
            dst = c3dlazy.open(out.getvalue(), mode="lenient", limits=limits)
        except Exception as exc:
            raise _broken("reopen", f"the copy does not re-open: {type(exc).__name__}: {exc}",
                          exc) from exc
        with dst:
            try:
                compare(src, dst)
            except PromiseBroken:
                raise
            except Exception as exc:
                raise _broken("compare", f"{type(exc).__name__} while comparing: {exc}",
                              exc) from exc
    return "copied"
