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
:class:`~c3dlazy.server.body.BodyFeeder` and the parser's pieces go straight into it (the
socket's reading paused while the feeder is full). Detached, the request's body is
uvicorn's again (``receive()``), as for an app that never attached.

Imported by :func:`c3dlazy.server.serve` only (it loads uvicorn).
"""

from __future__ import annotations

import asyncio
import json
from typing import Any

from uvicorn.protocols.http.h11_impl import H11Protocol

from .. import verdict
from .body import TAP_KEY

__all__ = ["BodyTap", "header_deadline_protocol"]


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


class BodyTap:
    """One request's body, offered by the protocol to a consumer instead of as ASGI
    messages.

    The consumer (a :class:`~c3dlazy.server.body.BodyFeeder`) has ``offer(piece) ->
    hold``, ``end()``, ``lost()`` and a ``resume`` attribute, all used on the event loop.
    """

    __slots__ = ("_cycle", "_protocol", "sink")

    def __init__(self, protocol: Any, cycle: Any) -> None:
        self._protocol = protocol
        self._cycle = cycle
        self.sink: Any = None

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
        size = getattr(sink, "read_bytes", None)
        if size and isinstance(getattr(p.transport, "max_size", None), int):
            # asyncio's selector transport reads at most max_size (256 KiB) per call:
            # an instance attribute where it exists, else (uvloop) nothing changes
            p.transport.max_size = size
        p.body_tap = self
        early, cycle.body = bytes(cycle.body), bytearray()
        hold = sink.offer(early) if early else False
        if not cycle.more_body:
            sink.end()
        elif not hold:
            p.flow.resume_reading()               # uvicorn pauses at 64 KiB buffered
        else:
            p.flow.pause_reading()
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
        body_tap: BodyTap | None = None

        def on_headers_complete(self) -> None:
            before = self.cycle
            super().on_headers_complete()
            if self.cycle is not before:
                self.scope.setdefault("extensions", {})[TAP_KEY] = BodyTap(self, self.cycle)

        def on_body(self, body: bytes) -> None:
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
