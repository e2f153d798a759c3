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

import contextlib
import json
import sys
import time
from collections.abc import AsyncIterator, Callable
from typing import Any

import anyio
import anyio.to_thread
from starlette.applications import Starlette
from starlette.middleware import Middleware
from starlette.requests import Request
from starlette.responses import JSONResponse, Response
from starlette.routing import Route
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from .. import __version__, verdict
from .config import ServerConfig
from .ingest import Ingest

__all__ = ["AccessLog", "BodyFeeder", "EarlyAnswer", "Service", "create_app",
           "json_line_writer"]

MODES = ("lenient", "strict")
#: scope key under which a request's handler leaves its access-log fields
LOG_KEY = "c3dlazy.access"
_LAG_TICK = 0.05


class Service:
    """The state shared by every request of one app: settings, the in-flight gate,
    the worker pool and the event-loop stall monitor."""

    def __init__(self, config: ServerConfig) -> None:
        self.config = config
        self.in_flight = 0
        self.requests = 0
        self.max_loop_lag = 0.0
        self._limiter: anyio.CapacityLimiter | None = None

    def __repr__(self) -> str:
        return (f"<Service {self.in_flight}/{self.config.concurrency} in flight, "
                f"{self.requests} uploads>")

    @property
    def limiter(self) -> anyio.CapacityLimiter:
        # created on first use: a CapacityLimiter belongs to the running event loop
        if self._limiter is None:
            self._limiter = anyio.CapacityLimiter(self.config.workers)
        return self._limiter

    async def watch_loop(self) -> None:
        """Record the longest time the event loop failed to wake a sleeping task."""
        while True:
            t0 = time.monotonic()
            await anyio.sleep(_LAG_TICK)
            self.max_loop_lag = max(self.max_loop_lag, time.monotonic() - t0 - _LAG_TICK)


class BodyFeeder:
    """Moves one request's body into its :class:`Ingest`, never holding the loop long.

    The first ``inline_bytes`` are parsed on the event loop in slices of at most
    ``slice_bytes`` (a tiny or junk upload pays no thread hop). The rest goes to the
    worker pool as it arrives, one hop per body message (split at ``worker_bytes``):
    while a worker parses one message the server keeps reading the next from the
    socket, which is faster than gathering bigger pieces (measured, bench_server.py).
    """

    def __init__(self, svc: Service, ingest: Ingest) -> None:
        self.svc = svc
        self.ingest = ingest

    def __repr__(self) -> str:
        return f"<BodyFeeder for {self.ingest!r}>"

    async def push(self, body: bytes) -> None:
        """Parse the next body message."""
        cfg, ingest = self.svc.config, self.ingest
        view = memoryview(body)
        while len(view) and not ingest.done:
            if ingest.bytes_fed + min(len(view), cfg.slice_bytes) <= cfg.inline_bytes:
                piece, view = view[:cfg.slice_bytes], view[cfg.slice_bytes:]
                ingest.feed(piece)
            else:
                piece, view = view[:cfg.worker_bytes], view[cfg.worker_bytes:]
                await self._on_worker(ingest.feed, piece)

    async def finish(self) -> None:
        """End of the body: flush the reader (on the worker pool past ``inline_bytes``)."""
        if self.ingest.bytes_fed <= self.svc.config.inline_bytes:
            self.ingest.finish()
        else:
            await self._on_worker(self.ingest.finish)

    async def _on_worker(self, call: Callable[..., None], *args: Any) -> None:
        await anyio.to_thread.run_sync(call, *args, limiter=self.svc.limiter)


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
            headers: dict[str, str] | None = None, linger: float | None = None) -> JSONResponse:
    """``content`` as JSON; an :class:`EarlyAnswer` unless the body was read to its end
    (or the client is gone)."""
    if log.get("complete") or log.get("gone"):
        return JSONResponse(content, status_code=status, headers=headers)
    return EarlyAnswer(content, status, headers or {}, log, cfg.linger_limit,
                       cfg.linger_time if linger is None else linger)


def _refusal(status: int, code: str, message: str, log: dict[str, Any], cfg: ServerConfig,
             headers: dict[str, str] | None = None, linger: float | None = None) -> JSONResponse:
    log["code"] = code
    return _answer({"error": verdict.error_record(code, message)}, status, log, cfg, headers,
                   linger)


def _declared_length(request: Request) -> int | None:
    text = request.headers.get("content-length")
    if text is None:
        return None
    text = text.strip()
    if not text.isdigit():
        raise ValueError(text)
    return int(text)


async def _read_body(request: Request, ingest: Ingest, svc: Service,
                     log: dict[str, Any]) -> Response | None:
    """Stream the body into ``ingest`` until it ends or ``ingest`` is settled; a refusal
    when the client is too slow, too big or gone."""
    cfg = svc.config
    feeder = BodyFeeder(svc, ingest)
    waited = 0.0
    received = 0
    while not ingest.done:
        budget = min(cfg.gap_timeout, cfg.read_timeout - waited)
        message: Message | None = None
        t0 = time.monotonic()
        if budget > 0:
            with anyio.move_on_after(budget):
                message = await request.receive()
        waited += time.monotonic() - t0
        if message is None:
            return _refusal(408, "READ_TIMEOUT",
                            f"body not received within {cfg.read_timeout:g} s "
                            f"(or a gap over {cfg.gap_timeout:g} s) after {received} bytes",
                            log, cfg, linger=min(1.0, cfg.linger_time))  # a slow client: briefly
        if message["type"] == "http.disconnect":
            log["gone"] = True
            return _refusal(400, "CLIENT_DISCONNECTED",
                            f"client went away after {received} bytes", log, cfg)
        body = message.get("body", b"")
        received += len(body)
        log["bytes"] = received
        if received > cfg.max_upload:
            return _refusal(413, "UPLOAD_TOO_LARGE",
                            f"body exceeds {cfg.max_upload} bytes", log, cfg)
        await feeder.push(body)
        if not message.get("more_body", False):
            log["complete"] = True
            await feeder.finish()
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
                        f"Content-Length {declared} exceeds {cfg.max_upload} bytes", log, cfg)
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
    log["code"] = record["error"]["code"] if record["error"] else None
    return _answer(verdict.jsonable(record), 200, log, cfg)


async def validate_endpoint(request: Request) -> Response:
    return await _upload(request, summary=False)


async def summary_endpoint(request: Request) -> Response:
    return await _upload(request, summary=True)


async def healthz_endpoint(request: Request) -> Response:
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
    body bytes read, seconds, verdict, error code, mode)."""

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
                       "mode": fields.get("mode")})


def create_app(config: ServerConfig | None = None, *,
               access_log: Callable[[dict[str, Any]], None] | None = None,
               watch_loop: bool = True) -> Starlette:
    """The ingestion app for ``config`` (defaults: :class:`ServerConfig`).

    ``access_log`` receives one dict per request (default: JSON lines on stderr);
    ``watch_loop`` runs the event-loop stall monitor reported by ``/healthz``.
    """
    svc = Service(config or ServerConfig())

    @contextlib.asynccontextmanager
    async def lifespan(app: Starlette) -> AsyncIterator[None]:
        async with anyio.create_task_group() as tg:
            if watch_loop:
                tg.start_soon(svc.watch_loop)
            yield
            tg.cancel_scope.cancel()

    app = Starlette(routes=[
        Route("/v1/validate", validate_endpoint, methods=["POST"]),
        Route("/v1/summary", summary_endpoint, methods=["POST"]),
        Route("/healthz", healthz_endpoint, methods=["GET"]),
    ], middleware=[Middleware(AccessLog, sink=access_log or json_line_writer())],
        lifespan=lifespan)
    app.state.service = svc
    return app
