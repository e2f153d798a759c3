"""The store endpoints (``serve --store DIR``): upload, query, download, frames, delete,
changes.

``POST /v1/captures`` streams the body through the same feeder as ``/v1/validate`` into
an :class:`~c3dlazy.store.intake.Intake` (hash, staged file, parse in one pass) and
then commits it (:meth:`c3dlazy.store.Store.commit`); every answer about a capture
carries its id (the ``X-Capture-Id`` header, the access log's ``id``). Blocking store
work (the index, fsync, rename) runs on a thread pool of its own.
"""

from __future__ import annotations

import functools
import math
import re
from collections.abc import Awaitable, Callable
from datetime import UTC, datetime
from typing import Any
from urllib.parse import quote

import anyio.to_thread
from starlette.requests import Request
from starlette.responses import JSONResponse, Response, StreamingResponse

from .. import verdict
from ..errors import C3DError
from ..store import Refused, Store, StoreFull, check_name, parse_id
from ..store.intake import Intake
from .app import (
    LOG_KEY,
    MODES,
    Service,
    _answer,
    _declared_length,
    _declared_linger,
    _read_body,
    _refusal,
)
from .auth import allows
from .frames import WindowError, read_window, to_json, to_npz
from .openapi import Endpoint, Param, Reply, ref, refusal

__all__ = ["store_endpoints"]

ID_HEADER = "x-capture-id"
_INT64 = (1 << 63) - 1
_ID = Param("id", {"type": "string"}, "path", "the capture id: sha256: and 64 hex digits")


def _svc(request: Request) -> Service:
    return request.app.state.service


def _log(request: Request) -> dict[str, Any]:
    return request.scope.setdefault(LOG_KEY, {})


async def _run(svc: Service, call: Callable[..., Any], *args: Any) -> Any:
    return await anyio.to_thread.run_sync(call, *args, limiter=svc.store_limiter)


def _error(status: int, code: str, message: str, log: dict[str, Any],
           headers: dict[str, str] | None = None) -> JSONResponse:
    log["code"] = code
    return JSONResponse({"error": verdict.error_record(code, message)}, status_code=status,
                        headers=headers)


def _id_headers(cid: str) -> dict[str, str]:
    return {ID_HEADER: cid}


# --------------------------------------------------------------------------------- roles
def guarded(role: str, handler: Callable[[Request], Awaitable[Response]],
            upload: bool = False) -> Callable[[Request], Awaitable[Response]]:
    """``handler`` behind the bearer-token check when ``--tokens`` is in force."""
    async def endpoint(request: Request) -> Response:
        """Check the bearer token's role, then run the handler (whose docstring this takes)."""
        svc = _svc(request)
        if svc.tokens is not None:
            log = _log(request)
            have = svc.tokens.role_of(request.headers.get("authorization"))
            refuse = (_refusal if upload else
                      lambda st, c, m, lg, cfg, headers=None: _error(st, c, m, lg, headers))
            if have is None:
                return refuse(401, "UNAUTHORIZED", "a bearer token is needed (Authorization: "
                              "Bearer TOKEN), or the one given is unknown", log, svc.config,
                              headers={"www-authenticate": "Bearer"})
            log["role"] = have
            if not allows(have, role):
                return refuse(403, "FORBIDDEN", f"a {have} token may not do this (it needs "
                              f"{role} or admin)", log, svc.config)
        return await handler(request)
    functools.update_wrapper(endpoint, handler)   # its docstring describes the route
    return endpoint


# -------------------------------------------------------------------------------- upload
async def create_capture(request: Request) -> Response:
    """Store an upload: the body, a C3D file, is validated as it streams in and kept by
    content when its verdict is accepted.

    The body streams into a temporary file while the reader validates it and sha256
    hashes it; the capture's ``id`` is ``sha256:`` and the hex digest of the exact
    bytes. A new capture is fsynced, renamed into place and its index row committed,
    then answered 201 with ``Location``; bytes already stored are answered 200 with
    ``created: false`` (even in a full store). A verdict the store does not keep
    (``invalid``, or ``warnings`` under ``--accept valid``) is a 422 with the validation
    record, and nothing is kept. 507 when the quota (``--max-store``) would be passed.
    ``name`` is metadata only (at most 1024 characters, no control characters), never
    a path. Needs the ``ingest`` (or ``admin``) role when tokens are in force.
    """
    svc = _svc(request)
    store, cfg, log = svc.store, svc.config, _log(request)
    assert store is not None
    mode = request.query_params.get("mode", "lenient")
    name = request.query_params.get("name", "upload")
    log["mode"] = mode

    async def refuse(status: int, code: str, message: str, **kw: Any) -> Response:
        """Audit the refused upload, then answer the refusal."""
        await _run(svc, lambda: store.audit(None, outcome="refused", code=code, status=status,
                                            name=_printable(name), mode=_printable(mode)))
        return _refusal(status, code, message, log, cfg, **kw)

    if mode not in MODES:
        return await refuse(400, "BAD_MODE", f"mode must be one of {MODES}, not {mode!r:.40}")
    try:
        check_name(name)
    except ValueError as exc:
        return await refuse(400, "BAD_NAME", f"name: {exc}")
    try:
        declared = _declared_length(request)
    except ValueError:
        return await refuse(400, "BAD_CONTENT_LENGTH", "Content-Length is not a number")
    if declared is not None and declared > cfg.max_upload:
        return await refuse(413, "UPLOAD_TOO_LARGE",
                            f"Content-Length {declared} exceeds {cfg.max_upload} bytes",
                            linger_bytes=_declared_linger(declared, cfg))
    if svc.in_flight >= cfg.concurrency:
        return await refuse(503, "BUSY", f"{svc.in_flight} uploads in flight",
                            headers={"retry-after": str(cfg.retry_after)})
    svc.in_flight += 1
    svc.requests += 1
    intake: Intake | None = None
    try:
        intake = await _run(svc, lambda: store.intake(name=name, mode=mode, size=declared))
        assert intake is not None
        if intake.refusal is None:
            cut = await _read_body(request, intake, svc, log)
            if cut is not None:
                await _run(svc, lambda: store.audit(intake, outcome="cut short",
                                                    code=log.get("code"),
                                                    status=cut.status_code))
                return cut
        return await _commit(svc, store, intake, log)
    finally:
        svc.in_flight -= 1
        if intake is not None:
            await _run(svc, intake.discard)


async def _commit(svc: Service, store: Store, intake: Intake, log: dict[str, Any]) -> Response:
    cfg = svc.config
    try:
        stored = await _run(svc, store.commit, intake)
    except Refused as exc:
        log["verdict"] = exc.record["verdict"]
        log["code"] = exc.code
        body = {"error": verdict.error_record(exc.code, str(exc)),
                "record": verdict.jsonable(exc.record)}
        return _answer(body, 422, log, cfg)
    except StoreFull as exc:
        return _refusal(507, "STORE_FULL", str(exc), log, cfg)
    log["id"] = stored.id
    log["verdict"] = stored.record.get("verdict")
    status = 201 if stored.created else 200
    headers = _id_headers(stored.id)
    if stored.created:
        headers["location"] = f"/v1/captures/{stored.id}"
    return _answer({"id": stored.id, "created": stored.created, "record": stored.record},
                   status, log, cfg, headers=headers)


def _printable(text: str) -> str:
    """``text`` for the audit row of a refused upload (its name may be what was refused)."""
    return re.sub(r"[\x00-\x1f\x7f]", "?", text)[:200]


# --------------------------------------------------------------------------------- query
class BadQuery(ValueError):
    """A query parameter that does not parse (answered 400 ``BAD_QUERY``)."""


def _int(request: Request, key: str, default: int | None = None, lo: int = 0,
         hi: int = _INT64) -> int | None:
    text = request.query_params.get(key)
    if text is None or text == "":
        return default
    if not (text.isascii() and text.isdigit() and len(text) <= 19) or not lo <= int(text) <= hi:
        raise BadQuery(f"{key} must be an integer from {lo} to {hi}, not {text!r:.40}")
    return int(text)


def _float(request: Request, key: str) -> float | None:
    text = request.query_params.get(key)
    if text is None or text == "":
        return None
    try:
        value = float(text) if len(text) <= 40 else math.nan
    except ValueError:
        value = math.nan
    if not math.isfinite(value) or value < 0:
        raise BadQuery(f"{key} must be a finite non-negative number, not {text!r:.40}")
    return value


def _when(request: Request, key: str) -> float | None:
    """Unix seconds, or an ISO 8601 date/time (UTC unless it says otherwise)."""
    text = request.query_params.get(key)
    if text is None or text == "":
        return None
    try:
        return _float(request, key)
    except BadQuery:
        pass
    try:
        t = datetime.fromisoformat(text) if len(text) <= 40 else None
    except ValueError:
        t = None
    if t is None:
        raise BadQuery(f"{key} must be Unix seconds or an ISO 8601 time, not {text!r:.40}")
    return (t if t.tzinfo else t.replace(tzinfo=UTC)).timestamp()


async def list_captures(request: Request) -> Response:
    """Find stored captures: one page of summaries, oldest first.

    Filters combine (all must hold): ``label`` (repeatable: every label named, point or
    analog), ``min_frames``/``max_frames``, ``point_rate``/``analog_rate`` (equal to 1e-6 relative),
    ``verdict`` and ``stored_after`` (Unix seconds or ISO 8601). Pages are keyset pages
    of ``limit`` summaries (default 100, at most 1000); ``next`` is the ``cursor`` of
    the next page, null on the last. Needs the ``read`` role when tokens are in force.
    """
    svc, log = _svc(request), _log(request)
    store = svc.store
    assert store is not None
    q = request.query_params
    try:
        v = q.get("verdict") or None
        if v is not None and v not in (verdict.VALID, verdict.WARNINGS, verdict.INVALID):
            raise BadQuery(f"verdict must be valid, warnings or invalid, not {v!r:.40}")
        cursor = q.get("cursor") or None
        if cursor is not None and not (cursor.isascii() and cursor.isdigit()
                                       and len(cursor) <= 19):
            raise BadQuery(f"cursor is not one this service gave: {cursor!r:.40}")
        labels = [lab for lab in q.getlist("label") if lab]
        if any(len(lab) > 1024 for lab in labels) or len(labels) > 64:
            raise BadQuery("at most 64 labels of at most 1024 characters")
        filters = {"label": labels, "min_frames": _int(request, "min_frames"),
                       "max_frames": _int(request, "max_frames"),
                       "point_rate": _float(request, "point_rate"),
                       "analog_rate": _float(request, "analog_rate"), "verdict": v,
                       "stored_after": _when(request, "stored_after"),
                       "limit": _int(request, "limit", 100, 1, 1000), "cursor": cursor}
    except BadQuery as exc:
        return _error(400, "BAD_QUERY", str(exc), log)
    page = await _run(svc, lambda: store.find(**filters))
    summaries = [{k: v for k, v in c.items() if k != "n"} for c in page.captures]
    return JSONResponse({"captures": verdict.jsonable(summaries), "next": page.next})


async def _record_or_404(request: Request) -> tuple[str, dict[str, Any] | None]:
    svc, log = _svc(request), _log(request)
    cid = request.path_params["id"]
    try:
        parse_id(cid)
    except ValueError:
        return cid, None
    log["id"] = cid
    assert svc.store is not None
    return cid, await _run(svc, svc.store.get, cid)


def _not_found(cid: str, log: dict[str, Any]) -> JSONResponse:
    return _error(404, "NOT_FOUND", f"no capture {cid!r:.90}", log)


async def get_capture(request: Request) -> Response:
    """One capture's record: its summary record (as ``POST /v1/summary`` gave it at
    upload) with ``id``, ``size`` in bytes, ``name``, ``stored_at`` (Unix seconds) and
    the ``mode`` it was read in. 404 for an id that is not stored (or not an id).
    """
    cid, record = await _record_or_404(request)
    if record is None:
        return _not_found(cid, _log(request))
    return JSONResponse(record, headers=_id_headers(cid))


# ---------------------------------------------------------------------------------- file
_RANGE = re.compile(r"bytes=(\d{0,19})-(\d{0,19})")


def byte_range(header: str | None, size: int) -> tuple[int, int] | str | None:
    """``[start, stop)`` of a single-range ``Range`` header; None for no (or an ignored)
    range; ``"unsatisfiable"`` for one that selects nothing of ``size`` bytes."""
    if not header:
        return None
    m = _RANGE.fullmatch(header.strip())
    if m is None or m.group(1) == m.group(2) == "":
        return None                       # several ranges, other units, junk: ignored
    first, last = m.group(1), m.group(2)
    if first == "":                       # the last N bytes
        n = int(last)
        return (max(0, size - n), size) if n > 0 and size > 0 else "unsatisfiable"
    start = int(first)
    stop = size if last == "" else min(size, int(last) + 1)
    if last != "" and int(last) < start:
        return None
    if start >= size:
        return "unsatisfiable"
    return start, stop


def disposition(name: str, cid: str) -> str:
    """A ``Content-Disposition`` for a download: the name's last path part, reduced to
    safe ASCII (and percent-encoded UTF-8 in ``filename*``); never a path."""
    base = re.split(r"[\\/]", name)[-1]
    plain = re.sub(r"[^A-Za-z0-9._ -]", "_", base).strip(" .")[:100]
    if not plain:
        plain = cid.removeprefix("sha256:")[:16] + ".c3d"
    return f"attachment; filename=\"{plain}\"; filename*=UTF-8''{quote(base[:200], safe='')}"


async def get_file(request: Request) -> Response:
    """The original bytes of a capture, exactly as uploaded.

    The ``ETag`` is the id, so ``If-None-Match`` answers 304; one ``Range`` of bytes
    answers 206 with ``Content-Range`` (416 past the end; several ranges are ignored:
    200 with the whole file). ``Content-Disposition`` names the file from the last path
    part of its ``name``, reduced to safe ASCII.
    """
    svc, log = _svc(request), _log(request)
    cid, record = await _record_or_404(request)
    if record is None:
        return _not_found(cid, log)
    store = svc.store
    assert store is not None
    size = int(record["size"])
    headers = {**_id_headers(cid), "etag": f'"{cid}"', "accept-ranges": "bytes",
               "content-disposition": disposition(str(record.get("name", "")), cid)}
    if request.headers.get("if-none-match", "").strip() in (f'"{cid}"', "*"):
        return Response(status_code=304, headers=headers)
    want = byte_range(request.headers.get("range"), size)
    if want == "unsatisfiable":
        return _error(416, "RANGE_NOT_SATISFIABLE", f"the capture has {size} bytes", log,
                      headers={**headers, "content-range": f"bytes */{size}"})
    start, stop = want if isinstance(want, tuple) else (0, size)
    try:
        pieces = await _run(svc, store.objects.read_range, cid[7:], start, stop)
    except FileNotFoundError:       # deleted since the record was read
        return _not_found(cid, log)
    status = 200
    if isinstance(want, tuple):
        status = 206
        headers["content-range"] = f"bytes {start}-{stop - 1}/{size}"
    headers["content-length"] = str(stop - start)
    return StreamingResponse(pieces, status_code=status, headers=headers,
                             media_type="application/octet-stream")


# -------------------------------------------------------------------------------- frames
def _labels(request: Request, key: str) -> list[str] | None:
    text = request.query_params.get(key)
    if text is None:
        return None
    return [t for t in text.split(",") if t] if text else []


async def get_frames(request: Request) -> Response:
    """A window of frames decoded from the stored file, without downloading it.

    Frames ``[start, stop)`` (stored frame indices from 0; default all) of the points and
    analog channels named (comma-separated labels; default all): ``points`` (n, P, 3),
    ``residuals`` (n, P) and ``analogs`` (n x samples per frame, C), float32 in the
    file's units and equal to ``f.points[start:stop]`` etc. on the same file. ``format``
    ``npz`` (default: a numpy archive) or ``json`` (NaN as null). 400 ``WINDOW_TOO_LARGE``
    past ``--max-window`` decoded bytes (64 MiB by default), ``UNKNOWN_LABEL`` for a
    label the capture lacks.
    """
    svc, log = _svc(request), _log(request)
    cid, record = await _record_or_404(request)
    if record is None:
        return _not_found(cid, log)
    fmt = request.query_params.get("format", "npz")
    try:
        if fmt not in ("npz", "json"):
            raise BadQuery(f"format must be npz or json, not {fmt!r:.40}")
        start = _int(request, "start", 0)
        stop = _int(request, "stop")
    except BadQuery as exc:
        return _error(400, "BAD_QUERY", str(exc), log)
    points, analogs = _labels(request, "points"), _labels(request, "analogs")
    assert svc.store is not None and svc.config.store is not None
    cap = svc.config.store.max_window
    store = svc.store

    def read() -> bytes:
        """Decode the window from the stored file (on the store's thread pool) and encode it."""
        with store.open(cid) as f:
            w = read_window(f, start or 0, stop, points, analogs, cap)
        return to_json(w, cid) if fmt == "json" else to_npz(w)

    try:
        body = await _run(svc, read)
    except WindowError as exc:
        return _error(400, exc.code, str(exc), log)
    except KeyError:
        return _not_found(cid, log)
    except C3DError as exc:
        return _error(422, exc.code, str(exc), log)
    media = "application/json" if fmt == "json" else "application/octet-stream"
    return Response(body, media_type=media, headers=_id_headers(cid))


# -------------------------------------------------------------------------------- delete
async def delete_capture(request: Request) -> Response:
    """Delete a capture: its index row is removed (and a ``deleted`` change recorded),
    then its object. 204; the same id is then 404. Needs the ``admin`` role when tokens
    are in force.
    """
    svc, log = _svc(request), _log(request)
    cid = request.path_params["id"]
    try:
        parse_id(cid)
    except ValueError:
        return _not_found(cid, log)
    log["id"] = cid
    assert svc.store is not None
    if not await _run(svc, svc.store.delete, cid):
        return _not_found(cid, log)
    return Response(status_code=204, headers=_id_headers(cid))


async def list_changes(request: Request) -> Response:
    """What was added to or deleted from the store after change ``since`` (default 0:
    from the start), in order: ``{"seq", "op", "id", "at"}`` entries, at most ``limit``
    (1000). ``last`` is the ``since`` of the next call, so a follower polls with the
    ``last`` it was given and sees every change once.
    """
    svc, log = _svc(request), _log(request)
    try:
        since = _int(request, "since", 0)
        limit = _int(request, "limit", 1000, 1, 1000)
    except BadQuery as exc:
        return _error(400, "BAD_QUERY", str(exc), log)
    assert svc.store is not None and since is not None and limit is not None
    store = svc.store
    changes = await _run(svc, lambda: store.changes(since, limit))
    return JSONResponse({"changes": changes,
                         "last": changes[-1]["seq"] if changes else since})


# ---------------------------------------------------------------------------- the table
_BAD = refusal("a query parameter, header or the name does not parse")
_NOT_FOUND = refusal("no such capture (or the id is not sha256: and 64 hex digits)")


def store_endpoints() -> list[Endpoint]:
    """The store's routes, for :func:`c3dlazy.server.app.create_app` and ``/openapi.json``."""
    rec = Reply("the capture's record", ref("CaptureRecord"), headers=(ID_HEADER,))
    return [
        Endpoint("POST", "/v1/captures", guarded("ingest", create_capture, upload=True),
                 "store an upload (the raw C3D file as the body)", role="ingest",
                 body="application/octet-stream", tags=("store",),
                 params=(Param("mode", {"enum": list(MODES)}, description="reading mode"),
                         Param("name", {"type": "string", "maxLength": 1024},
                               description="the capture's name (metadata only)")),
                 replies={201: Reply("stored", ref("Stored"), headers=(ID_HEADER, "Location")),
                          200: Reply("these bytes were stored already", ref("Stored"),
                                     headers=(ID_HEADER,)),
                          400: _BAD, 408: refusal("the body arrived too slowly"),
                          413: refusal("the body is over --max-upload"),
                          422: Reply("not kept: its verdict (the validation record)",
                                     ref("Refused")),
                          503: refusal("too many uploads in flight", "Retry-After"),
                          507: refusal("the store's quota (--max-store) would be passed")}),
        Endpoint("GET", "/v1/captures", guarded("read", list_captures),
                 "find captures (keyset pages, oldest first)", role="read", tags=("store",),
                 params=(Param("label", {"type": "string"},
                               description="a point or analog label the capture has"),
                         Param("min_frames", {"type": "integer", "minimum": 0}),
                         Param("max_frames", {"type": "integer", "minimum": 0}),
                         Param("point_rate", {"type": "number", "minimum": 0}),
                         Param("analog_rate", {"type": "number", "minimum": 0}),
                         Param("verdict", {"enum": ["valid", "warnings", "invalid"]}),
                         Param("stored_after", {"type": "string"},
                               description="Unix seconds or an ISO 8601 time"),
                         Param("limit", {"type": "integer", "minimum": 1, "maximum": 1000}),
                         Param("cursor", {"type": "string"},
                               description="the `next` of the previous page")),
                 replies={200: Reply("a page of summaries", ref("CaptureList")), 400: _BAD}),
        Endpoint("GET", "/v1/captures/{id}", guarded("read", get_capture),
                 "one capture's record", role="read", params=(_ID,), tags=("store",),
                 replies={200: rec, 404: _NOT_FOUND}),
        Endpoint("GET", "/v1/captures/{id}/file", guarded("read", get_file),
                 "the original bytes (Range: one byte range)", role="read", tags=("store",),
                 params=(_ID,),
                 replies={200: Reply("the file", {"type": "string", "format": "binary"},
                                     "application/octet-stream",
                                     (ID_HEADER, "ETag", "Content-Disposition")),
                          206: Reply("the range asked for", {"type": "string",
                                                             "format": "binary"},
                                     "application/octet-stream",
                                     (ID_HEADER, "ETag", "Content-Range")),
                          304: Reply("not modified (If-None-Match)"),
                          404: _NOT_FOUND, 416: refusal("the range is past the end")}),
        Endpoint("GET", "/v1/captures/{id}/frames", guarded("read", get_frames),
                 "a window of frames decoded from the stored file", role="read",
                 tags=("store",),
                 params=(_ID, Param("start", {"type": "integer", "minimum": 0}),
                         Param("stop", {"type": "integer", "minimum": 0}),
                         Param("points", {"type": "string"},
                               description="comma-separated point labels (default all)"),
                         Param("analogs", {"type": "string"},
                               description="comma-separated analog labels (default all)"),
                         Param("format", {"enum": ["npz", "json"]})),
                 replies={200: Reply("the window: JSON, or NPZ (points, residuals, analogs)",
                                     ref("Frames"), headers=(ID_HEADER,),
                                     also=(("application/octet-stream",
                                            {"type": "string", "format": "binary"}),)),
                          400: _BAD, 404: _NOT_FOUND,
                          422: refusal("the stored file cannot be read in its mode")}),
        Endpoint("DELETE", "/v1/captures/{id}", guarded("admin", delete_capture),
                 "delete a capture (its row, then its object)", role="admin", params=(_ID,),
                 tags=("store",),
                 replies={204: Reply("deleted", headers=(ID_HEADER,)), 404: _NOT_FOUND}),
        Endpoint("GET", "/v1/changes", guarded("read", list_changes),
                 "what was added or deleted after a change", role="read", tags=("store",),
                 params=(Param("since", {"type": "integer", "minimum": 0}),
                         Param("limit", {"type": "integer", "minimum": 1, "maximum": 1000})),
                 replies={200: Reply("the changes, in order", ref("Changes")), 400: _BAD}),
    ]


__all__ += ["byte_range", "disposition", "guarded"]
