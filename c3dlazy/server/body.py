"""A request body moved into its parser without holding the event loop.

One :class:`BodyFeeder` per upload, between a *producer* and a *consumer*:

- the producer offers the body as it arrives, on the event loop. Under
  :func:`c3dlazy.server.serve` that is the protocol's
  :class:`~c3dlazy.server.protocol.BodyTap`: each piece goes from uvicorn's HTTP parser
  straight into the feeder's queue, with no ASGI message, task wake-up or copy per piece
  (at 256 KiB a piece, those cost the loop as much CPU as the parsing itself). Under any
  other ASGI server, :meth:`BodyFeeder.read` runs a pump task that reads ``receive()``
  messages instead; the two behave alike.
- the consumer, :meth:`BodyFeeder.run`, parses: the first ``inline_bytes`` on the loop in
  slices, the rest in thread hops on the worker pool while the loop receives the next
  pieces. It alone keeps the time-outs (one wait per idle spell of the client, not a
  cancel scope per message).

Past ``pending_bytes`` queued, the producer is held (the tap pauses reading the socket);
a hop that brings the queue back down resumes it.
"""

from __future__ import annotations

import asyncio
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import anyio
import anyio.lowlevel
import anyio.to_thread

if TYPE_CHECKING:
    from .app import Service

__all__ = ["TAP_KEY", "BodyFeeder", "Refusal"]

#: the scope's ``extensions`` key under which the protocol offers its body tap
TAP_KEY = "c3dlazy.body_tap"


@dataclass(frozen=True)
class Refusal:
    """Why a body was not read to its end: the answer's status and error code."""

    status: int
    code: str
    message: str
    #: seconds to linger over the rest of the body (None: the configured time)
    linger: float | None = None


class BodyFeeder:
    """Moves one request's body into its :class:`~c3dlazy.server.ingest.Ingest` (or a
    store's intake), never holding the loop long.

    Producer side (event loop, synchronous): :meth:`offer`, :meth:`end`, :meth:`lost`,
    and the ``resume`` callback the producer installs. Consumer side: :meth:`run`, or
    :meth:`read`, which also picks the producer. Afterwards ``received``, ``ended``,
    ``gone`` and ``refusal`` say how the body went.
    """

    def __init__(self, svc: Service, ingest: Any) -> None:
        self.svc = svc
        self.ingest = ingest
        self.received = 0                 # body bytes offered so far
        self.ended = False                # the whole body has arrived
        self.gone = False                 # the client went away
        self.refusal: Refusal | None = None
        #: called on the loop to let a held producer go on (set by the producer)
        self.resume: Callable[[], None] | None = None
        self.last_arrival = time.monotonic()
        self._waited = 0.0                # seconds spent waiting for the client
        self._taken = 0                   # bytes handed to the parser
        self._queue: deque[memoryview] = deque()
        self._queued = 0
        self._held = False                # the producer was told to hold
        self._closed = False              # the consumer has finished: nothing more parsed
        self._guard = threading.Lock()
        self._arrived = threading.Condition(self._guard)   # a hop waiting for a piece
        self._changed: anyio.Event | None = None           # the consumer waiting
        self._loop: asyncio.AbstractEventLoop | None = None

    @property
    def read_bytes(self) -> int:
        """The largest socket read the producer should make (``ServerConfig.read_bytes``)."""
        return int(self.svc.config.read_bytes)

    def __repr__(self) -> str:
        state = ("refused" if self.refusal else "gone" if self.gone
                 else "ended" if self.ended else "open")
        return (f"<BodyFeeder for {self.ingest!r}: {self.received} bytes received, "
                f"{self._queued} queued, {state}>")

    # -- the producer's side (on the event loop) -----------------------------------
    def offer(self, body: bytes | memoryview) -> bool:
        """The next piece of the body; True: hold off until ``resume`` is called (for
        good once the body is refused or the parser settled)."""
        self.received += len(body)
        self.last_arrival = time.monotonic()
        if self._stopped():
            return True             # settled or refused: nothing more is read
        cfg = self.svc.config
        if self.received > cfg.max_upload:
            self.refusal = Refusal(413, "UPLOAD_TOO_LARGE",
                                   f"body exceeds {cfg.max_upload} bytes")
            self._poke()
            return True
        if not len(body):
            return False
        with self._guard:
            self._queue.append(memoryview(body))
            self._queued += len(body)
            hold = self._held = self._queued > cfg.pending_bytes
            self._arrived.notify()
        self._poke()
        return hold

    def end(self) -> None:
        """The body has ended."""
        self.ended = True
        self._notify_all()

    def lost(self) -> None:
        """The client has gone before the body ended."""
        if not self.ended:
            self.gone = True
            self._notify_all()

    # -- the consumer's side ----------------------------------------------------------
    async def read(self, scope: Any, receive: Callable[[], Any]) -> None:
        """:meth:`run` fed by the protocol's tap if the scope offers one, else by a pump
        task reading ASGI ``receive()`` messages."""
        tap = scope.get("extensions", {}).get(TAP_KEY)
        if tap is not None and tap.attach(self):
            try:
                await self.run()
            finally:
                tap.detach()
            return
        async with anyio.create_task_group() as tg:
            tg.start_soon(self._pump, receive)
            try:
                await self.run()
            finally:
                tg.cancel_scope.cancel()    # receive() is the answer's again

    async def run(self) -> None:
        """Parse the body as it is offered until it has ended and been parsed (the
        parser flushed), the parser settles early, the client goes, or the body is
        refused (``refusal``: too large, too slow)."""
        self._loop = asyncio.get_running_loop()
        try:
            while not self._stopped():
                if self._queued:
                    if not self._parse_inline():
                        await self._on_worker(self._hop)
                elif self.ended:
                    break
                else:
                    await self._wait_for_client()
        finally:
            self._close()
        if self.ended and not self._stopped():
            if self._taken <= self.svc.config.inline_bytes:
                self.ingest.finish()
            else:
                await self._on_worker(self.ingest.finish)

    # -- inside ---------------------------------------------------------------------
    def _stopped(self) -> bool:
        return self.refusal is not None or self.gone or self.ingest.done

    def _poke(self) -> None:
        if self._changed is not None:
            self._changed.set()

    def _notify_all(self) -> None:
        with self._guard:
            self._arrived.notify_all()
        self._poke()

    async def _wait_for_client(self) -> None:
        """Wait for the next piece, the end or the client's going; a refusal (408) when
        the gap or the total wait runs out."""
        cfg = self.svc.config
        now = time.monotonic()
        left = min(cfg.gap_timeout - (now - self.last_arrival), cfg.read_timeout - self._waited)
        if left <= 0:
            self.refusal = Refusal(
                408, "READ_TIMEOUT",
                f"body not received within {cfg.read_timeout:g} s (or a gap over "
                f"{cfg.gap_timeout:g} s) after {self.received} bytes",
                linger=min(1.0, cfg.linger_time))    # a slow client: briefly
            return
        self._changed = anyio.Event()
        with anyio.move_on_after(left):
            await self._changed.wait()
        self._changed = None
        self._waited += time.monotonic() - now

    def _parse_inline(self) -> bool:
        """Parse on the loop, in slices, what falls within ``inline_bytes``; whether any
        was (no: the queue is the worker pool's)."""
        cfg, ingest = self.svc.config, self.ingest
        parsed = False
        while self._queue and not ingest.done:
            head = self._queue[0]
            part = head[:cfg.slice_bytes]
            if self._taken + len(part) > cfg.inline_bytes:
                break
            with self._guard:
                if len(part) == len(head):
                    self._queue.popleft()
                else:
                    self._queue[0] = head[len(part):]
                self._queued -= len(part)
            self._taken += len(part)
            ingest.feed(part)
            parsed = True
        return parsed

    def _hop(self) -> None:
        """Parse up to ``hop_bytes`` of the queue (on a worker).

        A queue found empty is waited on for ``hop_linger`` seconds first (a fast upload's
        next piece is on its way: one hop then takes many pieces instead of a hop each).
        Bringing the queue down to ``pending_bytes`` resumes a held producer at once."""
        cfg, ingest = self.svc.config, self.ingest
        budget = cfg.hop_bytes
        while budget > 0:
            with self._guard:
                if not self._queue and not (self.ended or self._closed or self._stopped()):
                    self._arrived.wait(cfg.hop_linger)
                if not self._queue or self._closed or self._stopped():
                    return
                piece = self._queue.popleft()
                self._queued -= len(piece)
                if self._held and self._queued <= cfg.pending_bytes:
                    self._held = False
                    assert self._loop is not None
                    self._loop.call_soon_threadsafe(self._resume_producer)
            while len(piece) and not ingest.done:
                part, piece = piece[:cfg.worker_bytes], piece[cfg.worker_bytes:]
                self._taken += len(part)
                ingest.feed(part)
                budget -= len(part)

    def _resume_producer(self) -> None:
        self.last_arrival = time.monotonic()    # held by us: no gap of the client's
        if self.resume is not None and not self._closed:
            self.resume()

    def _close(self) -> None:
        with self._guard:           # a body cut short: drop what is still queued
            self._closed = True
            self._queue.clear()
            self._queued = 0
            self._arrived.notify_all()

    async def _on_worker(self, call: Callable[[], None]) -> None:
        await anyio.to_thread.run_sync(call, limiter=self.svc.limiter)

    async def _pump(self, receive: Callable[[], Any]) -> None:
        """The producer under a server without the tap: ASGI messages into :meth:`offer`."""
        go = anyio.Event()

        def release() -> None:
            go.set()
        self.resume = release
        while True:
            message = await receive()
            if message["type"] == "http.disconnect":
                self.lost()
                return
            hold = self.offer(message.get("body", b""))
            if not message.get("more_body", False):
                self.end()
                return
            if self._stopped():
                return
            if hold:
                await go.wait()
                go = anyio.Event()
            elif self._changed is not None:   # the consumer was waiting: let it parse
                await anyio.lowlevel.checkpoint()   # before more is received
