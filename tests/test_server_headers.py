"""The request-head deadline of the service (``--header-timeout``): slow loris on headers.

The real server (``c3dlazy serve``, uvicorn) on 127.0.0.1, raw sockets as clients: a
connection that does not complete a request head in time is answered 408
``HEADER_TIMEOUT`` and closed; the deadline covers the head only (a slow body still has
``--read-timeout``), and starts again after each response of a kept-alive connection.
"""

from __future__ import annotations

import json
import socket
import time

import pytest

pytest.importorskip("starlette")
pytest.importorskip("uvicorn")

from serverkit import HOST, ServiceProcess, _answer_complete, _parse_response

HEADER_TIMEOUT = 1.5


@pytest.fixture(scope="module")
def service(tmp_path_factory):
    svc = ServiceProcess(tmp_path_factory.mktemp("heads"), "--header-timeout",
                         str(HEADER_TIMEOUT), "--read-timeout", "20").start()
    yield svc
    svc.stop()


def _read_answer(sock: socket.socket, deadline: float) -> tuple[int | None, dict, bool]:
    """(status, JSON body, closed after it) of one response read from ``sock``."""
    data = b""
    while not _answer_complete(data) and time.monotonic() < deadline:
        part = sock.recv(65536)
        if not part:
            break
        data += part
    status, headers, body = _parse_response(data)
    closed = False
    if headers.get("connection") == "close":
        sock.settimeout(max(0.1, deadline - time.monotonic()))
        closed = sock.recv(1) == b""
    return status, (json.loads(body) if body else {}), closed


def _trickle(sock: socket.socket, data: bytes, gap: float, until: float) -> None:
    """Send ``data`` a byte every ``gap`` seconds until the server answers or closes."""
    for i in range(len(data)):
        if time.monotonic() > until:
            return
        sock.settimeout(gap)
        try:
            sock.recv(1, socket.MSG_PEEK)
            return                          # an answer is waiting, or the server closed
        except TimeoutError:
            pass
        try:
            sock.sendall(data[i:i + 1])
        except OSError:
            return


def _connect(service) -> socket.socket:
    return socket.create_connection((HOST, service.port), timeout=10)


def test_a_slowly_sent_request_head_is_answered_408_and_closed(service):
    head = (f"POST /v1/validate HTTP/1.1\r\nHost: {HOST}\r\nX-Pad: {'a' * 200}\r\n"
            "Content-Length: 10\r\n\r\n").encode()
    with _connect(service) as sock:
        t0 = time.monotonic()
        _trickle(sock, head, 0.2, t0 + HEADER_TIMEOUT + 10)
        status, body, closed = _read_answer(sock, t0 + HEADER_TIMEOUT + 10)
        took = time.monotonic() - t0
    assert status == 408
    assert body["error"]["code"] == "HEADER_TIMEOUT"
    assert closed
    assert HEADER_TIMEOUT - 0.2 <= took <= HEADER_TIMEOUT + 4


def test_a_silent_connection_is_closed_at_the_deadline(service):
    with _connect(service) as sock:
        t0 = time.monotonic()
        status, body, closed = _read_answer(sock, t0 + HEADER_TIMEOUT + 10)
        took = time.monotonic() - t0
    assert (status, body["error"]["code"], closed) == (408, "HEADER_TIMEOUT", True)
    assert HEADER_TIMEOUT - 0.2 <= took <= HEADER_TIMEOUT + 4


def test_the_deadline_is_on_the_head_only(service):
    """A head sent in time, then a body slower than the head deadline: answered as usual."""
    body = b"0123456789" * 3
    head = (f"POST /v1/validate HTTP/1.1\r\nHost: {HOST}\r\n"
            f"Content-Length: {len(body)}\r\n\r\n").encode()
    with _connect(service) as sock:
        time.sleep(HEADER_TIMEOUT / 2)
        sock.sendall(head)
        t0 = time.monotonic()
        for i in range(len(body)):            # 30 bytes over ~3 s: twice the head deadline
            sock.sendall(body[i:i + 1])
            time.sleep(0.1)
        status, answer, _closed = _read_answer(sock, time.monotonic() + 20)
    assert time.monotonic() - t0 > 2 * HEADER_TIMEOUT
    assert status == 200
    assert answer["verdict"] == "invalid"          # 30 bytes are no C3D file
    assert answer["error"]["code"] != "HEADER_TIMEOUT"


def test_each_kept_alive_request_gets_its_own_deadline(service):
    get = f"GET /healthz HTTP/1.1\r\nHost: {HOST}\r\n\r\n".encode()
    with _connect(service) as sock:
        for _ in range(3):                   # prompt requests on one connection: answered
            time.sleep(HEADER_TIMEOUT * 0.6)   # 3 x 0.9 s: past one deadline in total
            sock.sendall(get)
            status, _body, closed = _read_answer(sock, time.monotonic() + 10)
            assert (status, closed) == (200, False)
        t0 = time.monotonic()                # then a slow next head: cut
        _trickle(sock, get.replace(b"\r\n\r\n", b"\r\nX-Pad: " + b"a" * 100 + b"\r\n\r\n"),
                 0.2, t0 + HEADER_TIMEOUT + 10)
        status, body, closed = _read_answer(sock, t0 + HEADER_TIMEOUT + 10)
        took = time.monotonic() - t0
    assert (status, body["error"]["code"], closed) == (408, "HEADER_TIMEOUT", True)
    assert took <= HEADER_TIMEOUT + 4
