"""uvicorn's HTTP protocol with a deadline on the request head (slow loris on headers)
and, on httptools, a body tap (the body handed to the app's parser piece by piece).

The protocol is uvicorn's httptools one when ``httptools`` is installed (a C parser: a
large body is received at about twice the rate of the pure-Python h11, measured in
benchmarks/bench_store.py), else its h11 one; the deadline is the same on both.

The app's own timeouts (``read_timeout``, ``idle_timeout``) start once a request head
has arrived; uvicorn has none before that, so a client could hold a connection open
forever by sending its header lines a byte at a time. Here every connection must
complete a request head within ``header_timeout`` seconds of opening, and again of the
end of each response it keeps alive; otherwise it is answered 408 ``HEADER_TIMEOUT``
(the service's JSON error record) and closed.

The tap: on ASGI, each piece of a request body becomes a ``receive()`` message, the app's
task wakes for it and uvicorn copies the piece twice on the way (into its buffer, out of
it). For a 256 MB upload in 256 KiB pieces that costs the event loop about as much CPU as
the parse. With httptools, each request's scope offers a :class:`BodyTap` under
``extensions["c3dlazy.body_tap"]``; the app attaches its
:class:`~c3dlazy.server.body.BodyFeeder` and the body goes straight into it (the
socket's reading paused while the feeder is full). The rest of a ``Content-Length``
body is then read by a :class:`BodyReceiver` into pieces of ``read_bytes``, past the
HTTP parser (whose own copy of every piece was a third of the loop's work); a chunked
body comes through the parser's callbacks. Detached, the request's body is uvicorn's
again (``receive()``), as for an app that never attached.

Imported by :func:`c3dlazy.server.serve` only (it loads uvicorn).
"""

from __future__ import annotations

import asyncio
import contextlib
import json
from typing import Any

import numpy as np
from uvicorn.protocols.http.h11_impl import H11Protocol

from .. import verdict
from .body import TAP_KEY

__all__ = ["BodyReceiver", "BodyTap", "header_deadline_protocol"]


def _base() -> type[asyncio.Protocol]:
    try:
        from uvicorn.protocols.http.httptools_impl import HttpToolsProtocol
    except ImportError:            # no httptools: the pure-Python parser
        return H11Protocol
    return HttpToolsProtocol


def _answer(seconds: float) -> bytes:
    body = json.dumps({"error": verdict.error_record(
        "HEADER_TIMEOUT", f"request head not received within {seconds:g} s")}).encode()
    return (b"HTTP/1.1 408 Request Timeout\r\ncontent-type: application/json\r\n"
            b"connection: close\r\ncontent-length: %d\r\n\r\n" % len(body)) + body


def _content_length(scope: dict[str, Any]) -> int | None:
    """The request's one ``Content-Length`` (None: chunked, absent, several, or odd)."""
    lengths = [v for k, v in scope.get("headers", ()) if k.lower() == b"content-length"]
    chunked = any(k.lower() == b"transfer-encoding" for k, _ in scope.get("headers", ()))
    if chunked or len(lengths) != 1 or not lengths[0].strip().isdigit():
        return None
    return int(lengths[0])


def _fresh_parser(protocol: Any) -> Any:
    """A new httptools parser for ``protocol``, as uvicorn makes one per connection."""
    import httptools
    parser = httptools.HttpRequestParser(protocol)
    with contextlib.suppress(AttributeError):     # httptools < 0.6.3
        parser.set_dangerous_leniencies(lenient_data_after_close=True)
    return parser


class BodyReceiver(asyncio.BufferedProtocol):
    """The rest of a ``Content-Length`` body read from the socket straight into pieces
    of ``piece`` bytes, each filled by successive reads and offered as it fills.

    The transport's protocol while it lasts (``transport.set_protocol``): no per-read
    ``bytes`` object and no copy by the HTTP parser, which never sees these bytes; the
    reads never go past the body (the buffer offered ends there), and at its end the
    connection gets a fresh parser and the request its ``on_message_complete``. Each
    piece goes through the protocol's ``on_body``, as the parser's pieces do: to the tap's
    sink, or (the tap detached) where uvicorn puts them, for ``receive()``.
    """

    def __init__(self, protocol: Any, tap: BodyTap, left: int, piece: int) -> None:
        self._protocol = protocol
        self._tap = tap
        self.left = left
        self._piece = max(1, piece)
        self._buf: memoryview | None = None
        self._filled = 0
        self._offered = 0

    def __repr__(self) -> str:
        return f"<BodyReceiver {self.left} body bytes to come>"

    def get_buffer(self, sizehint: int) -> memoryview:
        """The unfilled rest of the current piece (a new one of at most the body's rest)."""
        if self._buf is None:
            self._buf = np.empty(min(self._piece, self.left), np.uint8).data
            self._filled = self._offered = 0
        return self._buf[self._filled:]

    def buffer_updated(self, nbytes: int) -> None:
        """``nbytes`` more of the body arrived: offer them; at the body's end, hand the
        connection back."""
        assert self._buf is not None
        self._filled += nbytes
        self.left -= nbytes
        piece = self._buf[self._offered:self._filled]
        self._offered = self._filled
        if self._filled == len(self._buf):
            self._buf = None
        # as if the HTTP parser had handed it over: to the tap's sink while attached,
        # else into uvicorn's buffer for receive()
        self._protocol.on_body(piece)
        if self.left == 0:
            self._end()

    def _end(self) -> None:
        p = self._protocol
        p.body_receiver = None
        p.transport.set_protocol(p)
        p.parser = _fresh_parser(p)
        p.on_message_complete()

    def eof_received(self) -> bool | None:
        """The client half-closed mid-body: as uvicorn's protocol does."""
        return self._protocol.eof_received()

    def connection_lost(self, exc: Exception | None) -> None:
        """The connection is gone mid-body: uvicorn's protocol (and the tap) learn it."""
        self._protocol.body_receiver = None
        self._protocol.connection_lost(exc)

    def pause_writing(self) -> None:
        """Flow control of the answer: uvicorn's protocol keeps it."""
        self._protocol.pause_writing()

    def resume_writing(self) -> None:
        """Flow control of the answer: uvicorn's protocol keeps it."""
        self._protocol.resume_writing()


class BodyTap:
    """One request's body, offered by the protocol to a consumer instead of as ASGI
    messages.

    The consumer (a :class:`~c3dlazy.server.body.BodyFeeder`) has ``offer(piece) ->
    hold``, ``end()``, ``lost()`` and a ``resume`` attribute, all used on the event loop.
    """

    __slots__ = ("_cycle", "_protocol", "seen", "sink")

    def __init__(self, protocol: Any, cycle: Any) -> None:
        self._protocol = protocol
        self._cycle = cycle
        self.sink: Any = None
        self.seen = 0           # body bytes the HTTP parser has delivered

    def __repr__(self) -> str:
        return f"<BodyTap {'attached' if self.sink is not None else 'idle'}>"

    def attach(self, sink: Any) -> bool:
        """Send the body to ``sink`` from now on (what arrived already first); False (and
        nothing done) when the request is no longer the connection's current one."""
        p, cycle = self._protocol, self._cycle
        if p.cycle is not cycle or cycle.disconnected or cycle.response_complete \
                or p.transport.is_closing():
            return False
        if cycle.waiting_for_100_continue:       # what receive() would have sent
            p.transport.write(b"HTTP/1.1 100 Continue\r\n\r\n")
            cycle.waiting_for_100_continue = False
        self.sink = sink
        sink.resume = self.resume
        p.body_tap = self
        early, cycle.body = bytes(cycle.body), bytearray()
        hold = sink.offer(early) if early else False
        if not cycle.more_body:
            sink.end()
            return True
        length = _content_length(cycle.scope)
        if length is not None and length > self.seen and p.body_receiver is None \
                and p.transport.get_extra_info("sslcontext") is None:
            p.body_receiver = BodyReceiver(p, self, length - self.seen,
                                           getattr(sink, "read_bytes", 1 << 20))
            p.transport.set_protocol(p.body_receiver)
        if hold:
            p.flow.pause_reading()
        else:
            p.flow.resume_reading()               # uvicorn pauses at 64 KiB buffered
        return True

    def detach(self) -> None:
        """The body is uvicorn's again (``receive()``)."""
        if self._protocol.body_tap is self:
            self._protocol.body_tap = None
        self.sink = None

    def resume(self) -> None:
        """Read the socket again (the sink took what it held)."""
        p = self._protocol
        if p.body_tap is self and p.cycle is self._cycle:
            p.flow.resume_reading()


def _tapped(parent: Any) -> Any:
    """``parent`` (an httptools protocol) with the :class:`BodyTap`."""

    class TappedProtocol(parent):
        body_tap: BodyTap | None = None            # attached
        body_receiver: BodyReceiver | None = None  # reading the rest of a body
        _newest: BodyTap | None = None             # the current request's

        def on_headers_complete(self) -> None:
            before = self.cycle
            super().on_headers_complete()
            if self.cycle is not before:
                self._newest = BodyTap(self, self.cycle)
                self.scope.setdefault("extensions", {})[TAP_KEY] = self._newest

        def on_body(self, body: bytes) -> None:
            if self._newest is not None and self._newest._cycle is self.cycle:
                self._newest.seen += len(body)
            tap = self.body_tap
            if tap is None or tap._cycle is not self.cycle or self.cycle.response_complete:
                super().on_body(body)
            elif tap.sink.offer(body):
                self.flow.pause_reading()

        def on_message_complete(self) -> None:
            super().on_message_complete()
            tap = self.body_tap
            if tap is not None and tap._cycle is self.cycle:
                tap.sink.end()

        def connection_lost(self, exc: Exception | None) -> None:
            tap = self.body_tap
            super().connection_lost(exc)
            if tap is not None and tap.sink is not None:
                tap.sink.lost()

    return TappedProtocol


def header_deadline_protocol(seconds: float,
                             base: type[asyncio.Protocol] | None = None) -> type[asyncio.Protocol]:
    """A subclass of uvicorn's protocol (``base``: httptools' if installed, else h11's)
    that gives each request head ``seconds``; on httptools, with the :class:`BodyTap`."""
    answer = _answer(seconds)
    parent: Any = base or _base()
    if hasattr(parent, "on_body"):          # httptools (h11 has no such callback)
        parent = _tapped(parent)

    class HeaderDeadlineProtocol(parent):
        _head_timer: asyncio.TimerHandle | None = None

        def connection_made(self, transport: asyncio.Transport) -> None:
            super().connection_made(transport)
            self._arm(None)

        def _arm(self, served: Any) -> None:
            """Start the deadline for the head after ``served`` (None: the first one)."""
            self._disarm()
            self._head_timer = self.loop.call_later(seconds, self._head_late, served)

        def _disarm(self) -> None:
            if self._head_timer is not None:
                self._head_timer.cancel()
                self._head_timer = None

        def _head_late(self, served: Any) -> None:
            self._head_timer = None
            # a head that arrived in time made a new cycle (request) object
            if self.cycle is served and not self.transport.is_closing():
                self.transport.write(answer)
                self.transport.close()

        def on_response_complete(self) -> None:
            served = self.cycle       # a pipelined next request may start in super()'s call
            super().on_response_complete()
            if not self.transport.is_closing():
                self._arm(served)

        def connection_lost(self, exc: Exception | None) -> None:
            self._disarm()
            super().connection_lost(exc)

    return HeaderDeadlineProtocol
