"""The body tap: under uvicorn with httptools, a request body goes from the HTTP parser
straight into the app's feeder, without an ASGI ``receive()`` message per piece.

Real servers (uvicorn on 127.0.0.1, a free port, in a thread of this process so the test
can count the app's ``receive()`` calls and the pieces the parser is given) with the
service's protocol on both bases: httptools (the tap) and h11 (no tap: the feeder's
pump reads ``receive()``). Raw sockets as clients. The expected records come from
``verdict.validate`` on the same file, never from the server.
"""

from __future__ import annotations

import json
import socket
import threading
import time
from pathlib import Path

import pytest

pytest.importorskip("starlette")
pytest.importorskip("uvicorn")
pytest.importorskip("httptools")

import uvicorn
from serverkit import HOST, _answer_complete, _parse_response, free_port, record_without_timing
from storekit import make_capture
from uvicorn.protocols.http.h11_impl import H11Protocol

import c3dlazy.server.ingest as ingest_module
from c3dlazy import verdict
from c3dlazy.server import create_app
from c3dlazy.server.config import ServerConfig
from c3dlazy.server.protocol import header_deadline_protocol

MiB = 1 << 20
ASYNCIO_READ = 256 * 1024        # asyncio's own largest socket read


class Served:
    """The app under uvicorn in a thread; ``receives``: the app's ``receive()`` calls
    during HTTP requests."""

    def __init__(self, base: type | None, config: ServerConfig) -> None:
        self.receives = 0
        self.log: list[dict] = []
        app = create_app(config, access_log=self.log.append, watch_loop=False)

        async def counting(scope, receive, send):
            if scope["type"] != "http":
                return await app(scope, receive, send)

            async def counted():
                self.receives += 1
                return await receive()
            return await app(scope, counted, send)

        self.port = free_port()
        self.server = uvicorn.Server(uvicorn.Config(
            counting, host=HOST, port=self.port, lifespan="on", log_level="warning",
            http=header_deadline_protocol(10, base=base)))
        self.thread = threading.Thread(target=self.server.run, daemon=True)

    def __enter__(self) -> Served:
        self.thread.start()
        deadline = time.monotonic() + 30
        while not self.server.started:
            assert time.monotonic() < deadline, "server did not start"
            time.sleep(0.02)
        return self

    def __exit__(self, *exc: object) -> None:
        self.server.should_exit = True
        self.thread.join(30)


def _bases() -> list:
    from uvicorn.protocols.http.httptools_impl import HttpToolsProtocol
    return [pytest.param(HttpToolsProtocol, id="httptools-tap"),
            pytest.param(H11Protocol, id="h11-pump")]


@pytest.fixture(scope="module")
def capture(tmp_path_factory) -> Path:
    """About 13 MB: 40 points, 20,000 frames."""
    path = tmp_path_factory.mktemp("tap") / "large.c3d"
    path.write_bytes(make_capture([f"P{i}" for i in range(40)], frames=20_000, seed=5))
    return path


def _expected(path: Path) -> dict:
    return record_without_timing(json.loads(json.dumps(verdict.jsonable(
        verdict.validate(str(path))))))


def _answers(sock: socket.socket, count: int, deadline: float = 60.0) -> list[tuple]:
    """``count`` responses read from ``sock``: (status, headers, body) each."""
    data, out = b"", []
    stop = time.monotonic() + deadline
    while len(out) < count and time.monotonic() < stop:
        while not _answer_complete(data):
            sock.settimeout(max(0.01, stop - time.monotonic()))
            part = sock.recv(1 << 16)
            if not part:
                break
            data += part
        status, headers, body = _parse_response(data)
        if status is None:
            break
        out.append((status, headers, body))
        head_len = data.index(b"\r\n\r\n") + 4
        data = data[head_len + len(body):]
    return out


def _post(port: int, data: bytes, expect_continue: bool = False) -> tuple:
    head = (f"POST /v1/validate HTTP/1.1\r\nHost: t\r\nContent-Length: {len(data)}\r\n"
            + ("Expect: 100-continue\r\n" if expect_continue else "") + "\r\n").encode()
    with socket.create_connection((HOST, port), timeout=30) as s:
        s.sendall(head)
        if expect_continue:
            interim = b""
            while b"\r\n\r\n" not in interim:
                part = s.recv(1 << 16)
                assert part, "closed before 100 Continue"
                interim += part
            assert interim.startswith(b"HTTP/1.1 100 "), interim[:60]
        s.sendall(data)
        (answer,) = _answers(s, 1)
        return answer


@pytest.mark.parametrize("base", _bases())
def test_a_large_body_reaches_the_parser_with_or_without_the_tap(base, capture, monkeypatch):
    """Same record either way; with the tap, no ``receive()`` per piece and reads larger
    than asyncio's 256 KiB (``read_bytes``); without it, a message per piece."""
    pieces: list[int] = []
    feed = ingest_module.Ingest.feed

    def counted(self, data):
        pieces.append(len(data))
        return feed(self, data)
    monkeypatch.setattr(ingest_module.Ingest, "feed", counted)
    data = capture.read_bytes()
    with Served(base, ServerConfig(read_bytes=MiB)) as served:
        status, _, body = _post(served.port, data)
    assert status == 200
    got = record_without_timing(json.loads(body))
    assert got == _expected(capture)
    assert sum(pieces) == len(data)
    if base is H11Protocol:
        assert served.receives > 10
    else:
        assert served.receives == 0                    # the whole body through the tap
        assert max(pieces) > ASYNCIO_READ, max(pieces)  # one read past asyncio's size


def test_expect_100_continue_through_the_tap(capture):
    """curl sends ``Expect: 100-continue`` for a large body and waits for the interim
    answer: the tap sends it when it attaches, as ``receive()`` would have."""
    from uvicorn.protocols.http.httptools_impl import HttpToolsProtocol
    data = capture.read_bytes()
    with Served(HttpToolsProtocol, ServerConfig()) as served:
        status, _, body = _post(served.port, data, expect_continue=True)
        assert served.receives == 0
    assert status == 200
    assert record_without_timing(json.loads(body)) == _expected(capture)


@pytest.mark.parametrize("base", _bases())
def test_pipelined_uploads_each_get_their_own_record(base, tmp_path):
    """Three uploads sent back to back on one connection: the tap feeds each body to
    its own request, none to the one before or after."""
    files = []
    for i, frames in enumerate((300, 5000, 40)):
        p = tmp_path / f"f{i}.c3d"
        p.write_bytes(make_capture(["A", "B", "C"], frames=frames, seed=10 + i))
        files.append(p)
    wire = b"".join(
        f"POST /v1/validate HTTP/1.1\r\nHost: t\r\nContent-Length: {p.stat().st_size}\r\n\r\n"
        .encode() + p.read_bytes() for p in files)
    with Served(base, ServerConfig()) as served, \
            socket.create_connection((HOST, served.port), timeout=30) as s:
        s.sendall(wire)
        answers = _answers(s, 3)
    assert [a[0] for a in answers] == [200, 200, 200]
    for (_, _, body), p in zip(answers, files, strict=True):
        assert record_without_timing(json.loads(body)) == _expected(p)


def test_a_client_gone_mid_body_through_the_tap_frees_the_upload(capture):
    """Half a body, then the connection closes: logged 400 ``CLIENT_DISCONNECTED`` with
    the bytes that came, nothing in flight after; the next upload is served."""
    from uvicorn.protocols.http.httptools_impl import HttpToolsProtocol
    data = capture.read_bytes()
    with Served(HttpToolsProtocol, ServerConfig()) as served:
        with socket.create_connection((HOST, served.port), timeout=30) as s:
            s.sendall(f"POST /v1/validate HTTP/1.1\r\nHost: t\r\nContent-Length: "
                      f"{len(data)}\r\n\r\n".encode() + data[:len(data) // 2])
            time.sleep(0.3)
        deadline = time.monotonic() + 10
        while not served.log and time.monotonic() < deadline:
            time.sleep(0.05)
        gone = served.log[0]
        status, _, body = _post(served.port, data)
        with socket.create_connection((HOST, served.port), timeout=10) as s:
            s.sendall(b"GET /healthz HTTP/1.1\r\nHost: t\r\n\r\n")
            (_, _, health) = _answers(s, 1)[0]
    assert gone["status"] == 400 and gone["code"] == "CLIENT_DISCONNECTED"
    assert 0 < gone["bytes"] <= len(data) // 2
    assert status == 200
    assert record_without_timing(json.loads(body)) == _expected(capture)
    assert json.loads(health)["in_flight"] == 0


def _httptools():
    from uvicorn.protocols.http.httptools_impl import HttpToolsProtocol
    return HttpToolsProtocol


def test_a_kept_alive_connection_serves_the_next_request_after_a_received_body(capture):
    """The rest of a Content-Length body is read past the HTTP parser; the connection's
    next request (after the answer, on the same socket) is parsed afresh."""
    data = capture.read_bytes()
    head = f"POST /v1/validate HTTP/1.1\r\nHost: t\r\nContent-Length: {len(data)}\r\n\r\n"
    with Served(_httptools(), ServerConfig(read_bytes=MiB)) as served, \
            socket.create_connection((HOST, served.port), timeout=30) as s:
        answers = []
        for _ in range(2):
            s.sendall(head.encode() + data)
            answers += _answers(s, 1)
        s.sendall(b"GET /healthz HTTP/1.1\r\nHost: t\r\n\r\n")
        answers += _answers(s, 1)
    assert [a[0] for a in answers] == [200, 200, 200]
    for _, _, body in answers[:2]:
        assert record_without_timing(json.loads(body)) == _expected(capture)


def test_a_slow_body_within_the_gap_is_read_to_its_end(capture):
    """Small reads into a large piece are offered as they come (a piece is not held
    until full): a client sending 64 KiB every 50 ms never runs into the 0.5 s gap."""
    data = capture.read_bytes()[:2 * MiB]       # cut short: the record says so
    cfg = ServerConfig(read_bytes=4 * MiB, idle_timeout=0.5, read_timeout=20)
    with Served(_httptools(), cfg) as served, \
            socket.create_connection((HOST, served.port), timeout=30) as s:
        s.sendall(f"POST /v1/validate HTTP/1.1\r\nHost: t\r\nContent-Length: {len(data)}"
                  "\r\n\r\n".encode())
        for at in range(0, len(data), 64 * 1024):
            s.sendall(data[at:at + 64 * 1024])
            time.sleep(0.05)
        ((status, _, body),) = _answers(s, 1)
    assert status == 200
    assert record_without_timing(json.loads(body)) == _expected_bytes(data)


def test_an_early_answer_mid_body_closes_once_the_body_is_in(capture):
    """The parse settles early (the decode budget spent): the answer goes out at once, the
    rest of the body, read past the parser, is discarded, and the connection closes when
    the body has arrived, not at the end of the 30 s linger."""
    data = capture.read_bytes()
    cfg = ServerConfig(max_seconds=1e-9, inline_bytes=0, pending_bytes=256 * 1024)
    with Served(_httptools(), cfg) as served, \
            socket.create_connection((HOST, served.port), timeout=30) as s:
        s.sendall(f"POST /v1/validate HTTP/1.1\r\nHost: t\r\nContent-Length: {len(data)}"
                  "\r\n\r\n".encode() + data)
        sent = time.monotonic()
        ((status, headers, body),) = _answers(s, 1)
        s.settimeout(20)
        rest = b""
        while part := s.recv(1 << 16):
            rest += part
        closed_after = time.monotonic() - sent
        log = list(served.log)
    assert status == 200 and headers.get("connection") == "close"
    assert json.loads(body)["error"]["code"] == "TIME_LIMIT"
    assert closed_after < 5, closed_after
    assert log and log[-1]["discarded"] > 0
    assert log[-1]["bytes"] + log[-1]["discarded"] == len(data)


def _expected_bytes(data: bytes) -> dict:
    import io
    return record_without_timing(json.loads(json.dumps(verdict.jsonable(
        verdict.validate(io.BytesIO(data), name="upload")))))
