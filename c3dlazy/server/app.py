"""The ASGI ingestion app (Starlette): request bodies stream into a PushReader.

Endpoints
---------
``POST /v1/validate?mode=lenient|strict[&name=...]``
    the raw file as the body; 200 with the ``c3dlazy validate --json`` record.
``POST /v1/summary?mode=...``
    200 with the ``verdict.summarise`` record (``info --json`` plus per-point
    valid-sample counts).
``GET /healthz``
    liveness, uploads in flight and the worst event-loop stall seen.

Refusals carry ``{"error": {"code", "message"}}``: 400 ``BAD_MODE`` /
``BAD_CONTENT_LENGTH`` / ``CLIENT_DISCONNECTED``, 408 ``READ_TIMEOUT``, 413
``UPLOAD_TOO_LARGE``, 503 ``BUSY`` (with ``Retry-After``). An answer given before
the body ended (a refusal, a file refused early, the decode budget spent) is an
:class:`EarlyAnswer`: sent at once with ``Connection: close``, then a bounded
linger discards what is still arriving so the client can read it.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import signal
import sys
import threading
import time
from collections.abc import AsyncIterator, Callable
from typing import Any

import anyio
import anyio.abc
import anyio.to_thread
from starlette.applications import Starlette
from starlette.middleware import Middleware
from starlette.requests import Request
from starlette.responses import JSONResponse, Response
from starlette.routing import Route
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from .. import __version__, verdict
from .body import BodyFeeder
from .config import ServerConfig
from .ingest import Ingest
from .openapi import Endpoint, Param, Reply, document, ref, refusal

__all__ = ["AccessLog", "BodyFeeder", "EarlyAnswer", "Service", "create_app",
           "json_line_writer"]

MODES = ("lenient", "strict")
#: scope key under which a request's handler leaves its access-log fields
LOG_KEY = "c3dlazy.access"
_LAG_TICK = 0.05
#: threads doing the store's blocking work at once
STORE_THREADS = 8


class Service:
    """The state shared by every request of one app: settings, the in-flight gate,
    the worker pool and the event-loop stall monitor."""

    def __init__(self, config: ServerConfig) -> None:
        self.config = config
        self.in_flight = 0
        self.requests = 0
        self.max_loop_lag = 0.0
        self._limiter: anyio.CapacityLimiter | None = None
        self._store_limiter: anyio.CapacityLimiter | None = None
        #: the :class:`c3dlazy.store.Store` of ``--store`` (None without one)
        self.store: Any = None
        #: the :class:`~c3dlazy.server.auth.Tokens` of ``--tokens`` (None: open)
        self.tokens: Any = None

    def __repr__(self) -> str:
        return (f"<Service {self.in_flight}/{self.config.concurrency} in flight, "
                f"{self.requests} uploads>")

    @property
    def limiter(self) -> anyio.CapacityLimiter:
        """The thread pool's limiter (``--workers``), made on first use inside the event loop."""
        # created on first use: a CapacityLimiter belongs to the running event loop
        if self._limiter is None:
            self._limiter = anyio.CapacityLimiter(self.config.workers)
        return self._limiter

    @property
    def store_limiter(self) -> anyio.CapacityLimiter:
        """Threads for the store's blocking work (index, fsync, rename)."""
        if self._store_limiter is None:
            self._store_limiter = anyio.CapacityLimiter(STORE_THREADS)
        return self._store_limiter

    async def watch_loop(self) -> None:
        """Record the longest time the event loop failed to wake a sleeping task."""
        while True:
            t0 = time.monotonic()
            await anyio.sleep(_LAG_TICK)
            self.max_loop_lag = max(self.max_loop_lag, time.monotonic() - t0 - _LAG_TICK)


class EarlyAnswer(JSONResponse):
    """A response sent before the request body has arrived in full.

    The answer goes out at once, complete (``Content-Length``, ``Connection: close``);
    then the rest of the body is read and *discarded* for at most ``linger_bytes`` /
    ``linger_seconds`` before the connection closes. Without that, closing a socket
    with unread input makes the kernel reset the connection, and a client that writes
    its whole body before reading (most HTTP libraries) would lose the answer. Nothing
    lingered over is parsed or kept; the access log reports it as ``discarded``.
    """

    def __init__(self, content: Any, status_code: int, headers: dict[str, str],
                 log: dict[str, Any], linger_bytes: int, linger_seconds: float) -> None:
        super().__init__(content, status_code=status_code,
                         headers={**headers, "connection": "close"})
        self.log = log
        self.linger_bytes = linger_bytes
        self.linger_seconds = linger_seconds

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        await send({"type": "http.response.start", "status": self.status_code,
                    "headers": self.raw_headers})
        await send({"type": "http.response.body", "body": self.body, "more_body": True})
        self.log["discarded"] = await _discard_body(receive, self.linger_bytes,
                                                    self.linger_seconds)
        await send({"type": "http.response.body", "body": b"", "more_body": False})


async def _discard_body(receive: Receive, max_bytes: int, seconds: float) -> int:
    discarded = 0
    if max_bytes <= 0 or seconds <= 0:
        return 0
    with anyio.move_on_after(seconds):
        while discarded < max_bytes:
            message = await receive()
            if message["type"] != "http.request":
                break
            discarded += len(message.get("body", b""))
            if not message.get("more_body", False):
                break
    return discarded


def _answer(content: Any, status: int, log: dict[str, Any], cfg: ServerConfig,
            headers: dict[str, str] | None = None, linger: float | None = None,
            linger_bytes: int | None = None) -> JSONResponse:
    """``content`` as JSON; an :class:`EarlyAnswer` unless the body was read to its end
    (or the client is gone)."""
    if log.get("complete") or log.get("gone"):
        return JSONResponse(content, status_code=status, headers=headers)
    return EarlyAnswer(content, status, headers or {}, log,
                       cfg.linger_limit if linger_bytes is None else linger_bytes,
                       cfg.linger_time if linger is None else linger)


def _refusal(status: int, code: str, message: str, log: dict[str, Any], cfg: ServerConfig,
             headers: dict[str, str] | None = None, linger: float | None = None,
             linger_bytes: int | None = None) -> JSONResponse:
    log["code"] = code
    return _answer({"error": verdict.error_record(code, message)}, status, log, cfg, headers,
                   linger, linger_bytes)


def _declared_linger(declared: int, cfg: ServerConfig) -> int | None:
    """Bytes to linger over after a 413 for ``Content-Length`` ``declared``, given before
    any of the body is read: all of it when within ``max_upload`` plus the linger limit
    (a body up to twice the limit, by default, gets its answer, as one refused half-way
    does); lingering over only ``linger_limit`` bytes closed the connection with the rest
    unread, and the reset lost the answer of a client still sending (2 of 200 uploads of
    1.3 MB over a 4 MB limit). None: the usual limit."""
    return declared if declared <= cfg.max_upload + cfg.linger_limit else None


def _declared_length(request: Request) -> int | None:
    text = request.headers.get("content-length")
    if text is None:
        return None
    text = text.strip()
    if not text.isdigit():
        raise ValueError(text)
    return int(text)


async def _read_body(request: Request, ingest: Any, svc: Service,
                     log: dict[str, Any]) -> Response | None:
    """Stream the body into ``ingest`` until it ends or ``ingest`` is settled; a refusal
    when the client is too slow, too big or gone."""
    feeder = BodyFeeder(svc, ingest)
    await feeder.read(request.scope, request.receive)
    log["bytes"] = feeder.received
    if feeder.ended:
        log["complete"] = True
    if feeder.gone:
        log["gone"] = True
        return _refusal(400, "CLIENT_DISCONNECTED",
                        f"client went away after {feeder.received} bytes", log, svc.config)
    cut = feeder.refusal
    if cut is not None:
        return _refusal(cut.status, cut.code, cut.message, log, svc.config, linger=cut.linger)
    return None


async def _upload(request: Request, summary: bool) -> Response:
    svc: Service = request.app.state.service
    cfg = svc.config
    log = request.scope.setdefault(LOG_KEY, {})
    mode = request.query_params.get("mode", "lenient")
    log["mode"] = mode
    if mode not in MODES:
        return _refusal(400, "BAD_MODE", f"mode must be one of {MODES}, not {mode!r}", log,
                        cfg)
    try:
        declared = _declared_length(request)
    except ValueError:
        return _refusal(400, "BAD_CONTENT_LENGTH", "Content-Length is not a number", log, cfg)
    if declared is not None and declared > cfg.max_upload:
        return _refusal(413, "UPLOAD_TOO_LARGE",
                        f"Content-Length {declared} exceeds {cfg.max_upload} bytes", log, cfg,
                        linger_bytes=_declared_linger(declared, cfg))
    if svc.in_flight >= cfg.concurrency:
        return _refusal(503, "BUSY", f"{svc.in_flight} uploads in flight", log, cfg,
                        headers={"retry-after": str(cfg.retry_after)})
    svc.in_flight += 1
    svc.requests += 1
    try:
        ingest = Ingest(mode, name=request.query_params.get("name", "upload"),
                        chunk_frames=cfg.chunk_frames, limits=cfg.limits,
                        max_seconds=cfg.max_seconds, count_samples=summary, size=declared)
        refused = await _read_body(request, ingest, svc, log)
    finally:
        svc.in_flight -= 1
    if refused is not None:
        return refused
    record = ingest.summary_record() if summary else ingest.validation_record()
    log["verdict"] = record["verdict"]
    log["code"] = _log_code(record)
    return _answer(verdict.jsonable(record), 200, log, cfg)


def _log_code(record: dict[str, Any]) -> str | None:
    """The code the access log gives a record: its refusal's, else (an input read with
    declared content lost: ``invalid``) its first diagnostic of severity error."""
    if record["error"]:
        return str(record["error"]["code"])
    lost = (d["code"] for d in record.get("diagnostics", ()) if d["severity"] == "error")
    return next(lost, None)


async def validate_endpoint(request: Request) -> Response:
    """Validate the body, a C3D file, as it streams in; nothing is kept.

    The body is parsed piece by piece through a ``PushReader`` (never buffered whole) and
    every frame is decoded. The answer is the validation record, the one
    ``c3dlazy validate FILE --json`` prints for the same bytes (for a chunked upload,
    ``c3dlazy validate - --json``): a ``verdict`` of ``valid``, ``warnings`` or
    ``invalid``, the diagnostics with their byte offsets, and ``error`` when the file was
    refused. An invalid file is still a 200 (its record says so); refusals of the request
    itself (a bad ``mode``, a body too large, too slow or cut off, too many uploads in
    flight) are 4xx/503 answers with an error record. An upload that spends more than
    ``--max-seconds`` of CPU decoding is a 200 whose ``error.code`` is ``TIME_LIMIT``.
    """
    return await _upload(request, summary=False)


async def summary_endpoint(request: Request) -> Response:
    """Summarise the body, a C3D file, as it streams in; nothing is kept.

    The answer is the summary record of ``c3dlazy.verdict.summarise``: what
    ``c3dlazy info --json`` shows (counts, rates, labels, parameters, events,
    interpretation, diagnostics) plus ``frames_read``, ``valid_samples`` (per point: the
    frames where it is valid), ``verdict`` and ``error``. A refused file gives only
    ``file``, ``verdict`` and ``error``. Limits and refusals as for ``POST /v1/validate``.
    """
    return await _upload(request, summary=True)


async def healthz_endpoint(request: Request) -> Response:
    """Liveness and load: ``status`` (``ok``), the ``version``, the uploads ``in_flight``
    against the ``concurrency`` allowed, the ``uploads`` taken since start, and
    ``max_loop_lag_ms``, the longest time the event loop failed to wake a sleeping task
    (a 50 ms ticker; large values mean parsing held the loop). Never needs a token.
    """
    svc: Service = request.app.state.service
    return JSONResponse({"status": "ok", "version": __version__, "in_flight": svc.in_flight,
                         "concurrency": svc.config.concurrency, "uploads": svc.requests,
                         "max_loop_lag_ms": round(svc.max_loop_lag * 1000, 3)})


# ---------------------------------------------------------------------------- access log
def json_line_writer(stream: Any = None) -> Callable[[dict[str, Any]], None]:
    """An access-log sink writing one JSON object per line to ``stream`` (stderr)."""
    def write(entry: dict[str, Any]) -> None:
        out = stream if stream is not None else sys.stderr
        out.write(json.dumps(entry, separators=(",", ":")) + "\n")
        out.flush()
    return write


class AccessLog:
    """ASGI middleware: one structured entry per HTTP request (method, path, status,
    body bytes read, seconds, verdict, error code, mode, the capture's id, the token's
    role; never a header's value)."""

    def __init__(self, app: ASGIApp, sink: Callable[[dict[str, Any]], None]) -> None:
        self.app = app
        self.sink = sink

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        start = time.perf_counter()
        fields: dict[str, Any] = scope.setdefault(LOG_KEY, {})
        status = 500

        async def send_and_note(message: Message) -> None:
            nonlocal status
            if message["type"] == "http.response.start":
                status = message["status"]
            await send(message)

        try:
            await self.app(scope, receive, send_and_note)
        finally:
            self.sink({"ts": round(time.time(), 3), "method": scope["method"],
                       "path": scope["path"], "status": status,
                       "bytes": fields.get("bytes", 0),
                       "discarded": fields.get("discarded", 0),
                       "seconds": round(time.perf_counter() - start, 6),
                       "verdict": fields.get("verdict"), "code": fields.get("code"),
                       "mode": fields.get("mode"), "id": fields.get("id"),
                       "role": fields.get("role")})


def core_endpoints() -> list[Endpoint]:
    """The routes every service has (validate, summary, health, this document)."""
    bad = refusal("a query parameter or header does not parse, or the client went away")
    upload = {"body": "application/octet-stream", "tags": ("validate",),
              "params": (Param("mode", {"enum": list(MODES)}, description="reading mode"),
                         Param("name", {"type": "string"},
                               description="what the record's `file` says"))}
    slow = refusal("the body arrived too slowly")
    big = refusal("the body is over --max-upload")
    busy = refusal("too many uploads in flight", "Retry-After")
    return [
        Endpoint("POST", "/v1/validate", validate_endpoint, "the validation record of the body",
                 replies={200: Reply("the record", ref("ValidationRecord")), 400: bad,
                          408: slow, 413: big, 503: busy}, **upload),  # type: ignore[arg-type]
        Endpoint("POST", "/v1/summary", summary_endpoint, "the summary record of the body",
                 replies={200: Reply("the record", ref("SummaryRecord")), 400: bad,
                          408: slow, 413: big, 503: busy}, **upload),  # type: ignore[arg-type]
        Endpoint("GET", "/healthz", healthz_endpoint, "liveness and load",
                 replies={200: Reply("ok", ref("Health"))}),
        Endpoint("GET", "/openapi.json", openapi_endpoint, "this document",
                 replies={200: Reply("the OpenAPI 3.1 document", {"type": "object"})}),
    ]


async def openapi_endpoint(request: Request) -> Response:
    """This service's OpenAPI 3.1 document, generated from the route table the app is built
    from: a route is served exactly when it is documented here. With ``--tokens`` the
    store's routes carry the bearer security scheme and their 401/403 answers.
    """
    return JSONResponse(request.app.state.openapi)


async def _not_found(request: Request, exc: Exception) -> Response:
    status = getattr(exc, "status_code", 404)
    code = {404: "NOT_FOUND", 405: "METHOD_NOT_ALLOWED"}.get(status, "HTTP_ERROR")
    request.scope.setdefault(LOG_KEY, {})["code"] = code
    headers = getattr(exc, "headers", None)
    return JSONResponse({"error": verdict.error_record(code, str(getattr(exc, "detail", "")))},
                        status_code=status, headers=headers)


def _open_store(svc: Service) -> None:
    """The ``--store`` and ``--tokens`` of the configuration, opened (the store's start
    recovery runs here: temporaries removed, orphans swept)."""
    settings = svc.config.store
    if settings is None:
        return
    from ..store import Store
    from .auth import Tokens
    cfg = svc.config
    svc.store = Store(settings.root, settings.database, max_bytes=settings.max_bytes,
                      accept=settings.accept, limits=cfg.limits, chunk_frames=cfg.chunk_frames,
                      max_seconds=cfg.max_seconds, storage_options=settings.storage_options)
    if settings.tokens is not None:
        svc.tokens = Tokens(settings.tokens)


def _reload_tokens(svc: Service) -> None:
    try:
        svc.tokens.reload()
    except (OSError, ValueError) as exc:   # keep the tokens in force; never print one
        print(f"c3dlazy serve: tokens not reloaded: {exc}", file=sys.stderr, flush=True)
    else:
        print(f"c3dlazy serve: {len(svc.tokens)} tokens loaded", file=sys.stderr, flush=True)


def create_app(config: ServerConfig | None = None, *,
               access_log: Callable[[dict[str, Any]], None] | None = None,
               watch_loop: bool = True) -> Starlette:
    """The ingestion app for ``config`` (defaults: :class:`ServerConfig`).

    ``access_log`` receives one dict per request (default: JSON lines on stderr);
    ``watch_loop`` runs the event-loop stall monitor reported by ``/healthz``. With
    ``config.store`` the store is opened (and recovered) here, and closed at shutdown.
    """
    svc = Service(config or ServerConfig())
    _open_store(svc)
    endpoints = core_endpoints()
    if svc.store is not None:
        from .captures import store_endpoints
        endpoints += store_endpoints()

    @contextlib.asynccontextmanager
    async def lifespan(app: Starlette) -> AsyncIterator[None]:
        """Start-up and shut-down: SIGHUP rereads the tokens (main thread only), the loop-lag
        watcher runs, and the store is closed at the end.
        """
        if svc.tokens is not None and threading.current_thread() is threading.main_thread():
            loop = asyncio.get_running_loop()
            loop.add_signal_handler(signal.SIGHUP, _reload_tokens, svc)
        try:
            async with anyio.create_task_group() as tg:
                if watch_loop:
                    tg.start_soon(svc.watch_loop)
                yield
                tg.cancel_scope.cancel()
        finally:
            if svc.store is not None:
                svc.store.close()

    app = Starlette(routes=[Route(e.path, e.handler, methods=[e.method]) for e in endpoints],
                    middleware=[Middleware(AccessLog, sink=access_log or json_line_writer())],
                    exception_handlers={404: _not_found, 405: _not_found},
                    lifespan=lifespan)
    app.state.service = svc
    app.state.endpoints = endpoints
    app.state.openapi = document(endpoints, version=__version__,
                                 secured=svc.tokens is not None)
    return app
