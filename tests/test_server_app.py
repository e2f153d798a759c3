"""The ingestion app in-process (httpx's ASGI transport, direct ASGI calls) and its parts:
settings, options, where decoding runs, the decode budget, early stops."""

from __future__ import annotations

import argparse
import subprocess
import sys
import threading
import time

import anyio
import anyio.lowlevel
import httpx
import pytest

pytest.importorskip("starlette")

from conftest import corpus_files, requires_corpus

from c3dlazy import verdict
from c3dlazy.server import ServerConfig, add_arguments, config_from_args, create_app
from c3dlazy.server.app import BodyFeeder, Service

MiB = 1024 * 1024


def run_app(config: ServerConfig, body_chunks: list[bytes], path: str = "/v1/validate",
            headers: dict[str, str] | None = None):
    """POST the chunks through httpx's ASGI transport; (response, access-log entries)."""
    log: list[dict] = []
    app = create_app(config, access_log=log.append, watch_loop=False)

    async def go():
        async def body():
            for c in body_chunks:
                yield c
        transport = httpx.ASGITransport(app=app)
        async with httpx.AsyncClient(transport=transport, base_url="http://t") as client:
            return await client.post(path, content=body(), headers=headers or {})

    return anyio.run(go), log


# ----------------------------------------------------------------------------- settings
@pytest.mark.parametrize("field,value", [("max_upload", 0), ("concurrency", 0),
                                         ("read_timeout", 0), ("max_seconds", -1.0),
                                         ("workers", True), ("idle_timeout", 0.0),
                                         ("inline_bytes", -1), ("linger_bytes", -1)])
def test_config_refuses_bad_values(field, value):
    with pytest.raises(ValueError, match=field):
        ServerConfig(**{field: value})


def test_gap_timeout_defaults_to_and_never_exceeds_the_read_timeout():
    assert ServerConfig(read_timeout=7).gap_timeout == 7
    assert ServerConfig(read_timeout=7, idle_timeout=2).gap_timeout == 2
    assert ServerConfig(read_timeout=7, idle_timeout=20).gap_timeout == 7


def test_linger_defaults_to_the_upload_limit_and_the_read_timeout():
    cfg = ServerConfig(max_upload=5 * MiB, read_timeout=9)
    assert (cfg.linger_limit, cfg.linger_time) == (5 * MiB, 9)
    cfg = ServerConfig(max_upload=5 * MiB, linger_bytes=0, linger_seconds=0.5)
    assert (cfg.linger_limit, cfg.linger_time) == (0, 0.5)


def test_command_line_options():
    parser = argparse.ArgumentParser()
    add_arguments(parser)
    args = parser.parse_args(["--max-upload", "2.5", "--read-timeout", "4", "--concurrency",
                              "3", "--max-seconds", "0.5", "--idle-timeout", "1"])
    cfg = config_from_args(args)
    assert cfg.max_upload == int(2.5 * MiB) and cfg.concurrency == 3
    assert (cfg.read_timeout, cfg.idle_timeout, cfg.max_seconds) == (4, 1, 0.5)
    assert (args.host, args.port) == ("127.0.0.1", 8000)
    with pytest.raises(SystemExit):
        parser.parse_args(["--max-upload", "0"])


def test_importing_the_server_package_loads_no_web_framework():
    code = ("import sys, c3dlazy.server; "
            "print(sorted(m for m in ('starlette', 'uvicorn') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout.strip()
    assert out == "[]"


# ------------------------------------------------------------------ where decoding runs
class RecordingIngest:
    """Stands in for an Ingest: records each piece it is fed and on which thread."""

    def __init__(self) -> None:
        self.bytes_fed = 0
        self.done = False
        self.pieces: list[tuple[int, int, int]] = []   # (offset, size, thread id)
        self.received = bytearray()
        self.finished_on: int | None = None

    def feed(self, data: bytes) -> None:
        self.pieces.append((self.bytes_fed, len(data), threading.get_ident()))
        self.received += data
        self.bytes_fed += len(data)

    def finish(self) -> None:
        self.finished_on = threading.get_ident()


def _produce(feeder: BodyFeeder, body: bytes, sizes, held: list[int] | None = None):
    """A producer on the loop: ``body`` offered in pieces of the given sizes (cycled),
    waiting whenever the feeder says hold until it calls ``resume``."""
    async def go():
        go_on = anyio.Event()

        def resume():
            go_on.set()
        feeder.resume = resume
        at, k = 0, 0
        while at < len(body):
            n = sizes[k % len(sizes)]
            k += 1
            hold = feeder.offer(body[at:at + n])
            at += n
            if held is not None:
                held.append(feeder._queued)
            if hold:
                await go_on.wait()
                go_on = anyio.Event()
            await anyio.lowlevel.checkpoint()
        feeder.end()
    return go


async def _feed(feeder: BodyFeeder, producer) -> None:
    async with anyio.create_task_group() as tg:
        tg.start_soon(producer)
        await feeder.run()


@pytest.mark.parametrize("total", [10_000, 3 * MiB + 17])
def test_large_bodies_are_sliced_and_decoded_off_the_event_loop(total):
    cfg = ServerConfig(slice_bytes=64 * 1024, inline_bytes=256 * 1024, worker_bytes=300_000,
                       workers=2)
    ingest = RecordingIngest()
    feeder = BodyFeeder(Service(cfg), ingest)
    loop_thread: list[int] = []
    body = bytes(i % 251 for i in range(total))

    async def go():
        loop_thread.append(threading.get_ident())
        # pieces as a server hands them over
        await _feed(feeder, _produce(feeder, body, [100_000, 70_000, 1, MiB + 5]))

    anyio.run(go)
    assert ingest.received == body        # in order, nothing lost or repeated
    for offset, size, thread in ingest.pieces:
        on_loop = thread == loop_thread[0]
        assert on_loop == (offset + size <= cfg.inline_bytes), (offset, size)
        # bounded steps: a slice on the loop, a bounded piece on a worker
        assert size <= (cfg.slice_bytes if on_loop else cfg.worker_bytes)
    if total > cfg.inline_bytes:
        assert any(t != loop_thread[0] for _, _, t in ingest.pieces)
    assert (ingest.finished_on == loop_thread[0]) == (total <= cfg.inline_bytes)
    assert feeder.ended and feeder.refusal is None and feeder.received == total


class SlowIngest(RecordingIngest):
    """Parsing that takes its time: 0.5 ms a piece."""

    def feed(self, data: bytes) -> None:
        time.sleep(0.0005)
        super().feed(data)


def test_a_hop_takes_the_pieces_that_arrive_and_resumes_the_producer_it_holds_back():
    """One hop lingers for the next piece (``hop_linger``) instead of ending at every empty
    queue; the producer, held back at ``pending_bytes``, is resumed as soon as the queue
    goes down (not when the hop ends), and the end of the body ends the hop at once. With
    a linger of 0.2 s, a missed resume or a hop that waits out its linger at the end would
    cost 0.2 s each time: the whole body must take well under that many."""
    cfg = ServerConfig(inline_bytes=0, worker_bytes=32 * 1024, pending_bytes=128 * 1024,
                       hop_linger=0.2, workers=1)
    ingest = SlowIngest()
    feeder = BodyFeeder(Service(cfg), ingest)
    body = bytes(i % 253 for i in range(2 * MiB))
    queued: list[int] = []
    took: dict[str, float] = {}

    async def go():
        t0 = time.monotonic()
        await _feed(feeder, _produce(feeder, body, [32 * 1024], queued))
        took["all"] = time.monotonic() - t0

    anyio.run(go)
    assert ingest.received == body
    assert max(queued) <= cfg.pending_bytes + 32 * 1024
    assert took["all"] < 1.5, took         # 64 pieces of 0.5 ms, not 0.2 s per wait (16)


def test_the_time_outs_are_kept_by_the_consumer_alone():
    """No piece within the gap time-out: 408 READ_TIMEOUT, what arrived parsed, nothing
    more taken; a producer that keeps sending within the gap is never cut."""
    cfg = ServerConfig(inline_bytes=0, read_timeout=5, idle_timeout=0.3)
    ingest = RecordingIngest()
    feeder = BodyFeeder(Service(cfg), ingest)

    async def stalls():
        feeder.offer(b"x" * 1000)
        await anyio.sleep(1.0)              # past the gap
        feeder.offer(b"y" * 1000)

    async def go():
        t0 = time.monotonic()
        await _feed(feeder, stalls)
        return time.monotonic() - t0

    took = anyio.run(go)
    assert feeder.refusal is not None and feeder.refusal.status == 408
    assert feeder.refusal.code == "READ_TIMEOUT"
    assert 0.3 <= took < 1.5 and ingest.received == b"x" * 1000

    ingest = RecordingIngest()
    feeder = BodyFeeder(Service(cfg), ingest)
    body = b"z" * 20_000

    async def steady():
        for at in range(0, len(body), 2000):
            feeder.offer(body[at:at + 2000])
            await anyio.sleep(0.1)          # 1 s in all, each gap well within 0.3 s
        feeder.end()

    anyio.run(_feed, feeder, steady)
    assert feeder.refusal is None and ingest.received == body


def test_a_body_past_the_upload_limit_is_refused_and_no_more_is_taken():
    cfg = ServerConfig(max_upload=MiB, inline_bytes=0)
    ingest = RecordingIngest()
    feeder = BodyFeeder(Service(cfg), ingest)
    holds = [feeder.offer(b"a" * (512 * 1024)), feeder.offer(b"b" * (600 * 1024)),
             feeder.offer(b"c" * 10)]
    anyio.run(feeder.run)
    assert holds == [False, True, True]     # refused: the producer holds for good
    assert feeder.refusal is not None and feeder.refusal.code == "UPLOAD_TOO_LARGE"
    assert set(ingest.received) <= {ord("a")}      # nothing past the limit is parsed
    assert feeder.received == 512 * 1024 + 600 * 1024 + 10


# ----------------------------------------------------------------------- early stops
@requires_corpus
def test_decode_budget_ends_the_upload_with_time_limit():
    p = max(corpus_files(), key=lambda q: q.stat().st_size)
    data = p.read_bytes()
    chunks = [data[i:i + 65536] for i in range(0, len(data), 65536)]
    # at most pending_bytes are received ahead of the parse: far less than the file
    r, log = run_app(ServerConfig(max_seconds=1e-9, inline_bytes=0,
                                  pending_bytes=256 * 1024), chunks)
    assert r.status_code == 200
    rec = r.json()
    assert rec["verdict"] == "invalid" and rec["error"]["code"] == "TIME_LIMIT"
    assert r.headers["connection"] == "close"       # the rest was never read
    assert log[-1]["bytes"] < len(data)
    assert log[-1]["code"] == "TIME_LIMIT"


def test_a_refused_file_stops_the_reading():
    junk = b"\x00" * 4096
    r, log = run_app(ServerConfig(), [junk] * 100)
    rec = r.json()
    assert rec["verdict"] == "invalid"
    assert rec["error"]["code"] == verdict.validate(junk * 100)["error"]["code"]
    assert log[-1]["bytes"] < 100 * len(junk)
    assert r.headers["connection"] == "close"


def test_summary_of_a_refused_file_is_the_summarise_record():
    junk = b"MZ" + b"\xff" * 1000
    r, _ = run_app(ServerConfig(), [junk], path="/v1/summary")
    expected = verdict.summarise(junk)
    got = r.json()
    assert got["verdict"] == expected["verdict"] == "invalid"
    assert got["error"] == expected["error"]
    assert set(got) == set(expected)


def test_unknown_mode_is_400():
    r, log = run_app(ServerConfig(), [b"x"], path="/v1/validate?mode=sloppy")
    assert r.status_code == 400 and r.json()["error"]["code"] == "BAD_MODE"
    assert log[-1]["status"] == 400 and log[-1]["code"] == "BAD_MODE"


def asgi_post(app, headers: list[tuple[bytes, bytes]], messages: list[dict]) -> list[dict]:
    """Call the ASGI app directly with the given receive messages; what it sent."""
    sent: list[dict] = []
    queue = list(messages)

    async def receive():
        return queue.pop(0) if queue else {"type": "http.disconnect"}

    async def send(message):
        sent.append(message)

    scope = {"type": "http", "asgi": {"version": "3.0"}, "http_version": "1.1",
             "method": "POST", "scheme": "http", "path": "/v1/validate", "raw_path":
             b"/v1/validate", "query_string": b"", "headers": headers, "client": ("t", 1),
             "server": ("t", 80), "root_path": ""}
    anyio.run(app, scope, receive, send)
    return sent


def test_bad_content_length_is_400():
    log: list[dict] = []
    app = create_app(ServerConfig(), access_log=log.append, watch_loop=False)
    sent = asgi_post(app, [(b"content-length", b"12x")], [])
    assert sent[0]["status"] == 400
    assert log[-1]["code"] == "BAD_CONTENT_LENGTH"


def test_disconnect_is_logged_and_frees_the_slot():
    log: list[dict] = []
    app = create_app(ServerConfig(concurrency=1), access_log=log.append, watch_loop=False)
    body = {"type": "http.request", "body": b"\x02\x50" + bytes(1000), "more_body": True}
    asgi_post(app, [], [body, {"type": "http.disconnect"}])
    assert log[-1]["status"] == 400 and log[-1]["code"] == "CLIENT_DISCONNECTED"
    assert log[-1]["bytes"] == 1002
    assert app.state.service.in_flight == 0
    sent = asgi_post(app, [], [{"type": "http.request", "body": b"", "more_body": False}])
    assert sent[0]["status"] == 200       # the single slot is free again


# ------------------------------------------------------------------------ entry points
def test_serve_command_without_the_server_extra_is_one_line_error(monkeypatch, capsys):
    import importlib.util

    from c3dlazy import cli
    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec",
                        lambda name, *a: None if name == "uvicorn" else real(name, *a))
    assert cli.main(["serve", "--port", "1"]) == 2
    err = capsys.readouterr().err.strip()
    assert err == "c3dlazy: serve: needs uvicorn: pip install 'c3dlazy[server]'"


@pytest.mark.parametrize("entry", [["-m", "c3dlazy.server"], ["-m", "c3dlazy.cli", "serve"]])
def test_entry_points_take_the_serve_options(entry):
    out = subprocess.run([sys.executable, *entry, "--help"], capture_output=True, text=True,
                         check=True).stdout
    for option in ("--max-upload", "--read-timeout", "--concurrency", "--max-seconds",
                   "--idle-timeout", "--linger", "--access-log"):
        assert option in out
    bad = subprocess.run([sys.executable, *entry, "--max-upload", "-1"], capture_output=True,
                         text=True)
    assert bad.returncode == 2 and "--max-upload" in bad.stderr
