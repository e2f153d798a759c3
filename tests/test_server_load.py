"""Load: 1000 uploads, 32 in flight, against the real service (uvicorn subprocess).

The mix: real corpus files, structure-aware mutants of them (``fuzz.mutate``),
truncated copies, a few oversized bodies, and some of the small ones sent in tiny
pieces (1-64 bytes). Shown: every request is answered (200, 4xx or 503 only), the
service's RSS stays under ``RSS_BOUND`` for the whole run, ``/healthz`` answers
afterwards with nothing left in flight, the access log has one line per request, every
503 carries ``Retry-After`` (the client honours it, at most 3 attempts), and
the records of a sample equal the CLI's (``verdict.validate``) on the same bytes.
"""

from __future__ import annotations

import asyncio
import json
import random
import threading
import time

import httpx
import pytest

pytest.importorskip("starlette")
pytest.importorskip("uvicorn")

from conftest import corpus_files, requires_corpus
from serverkit import OneWayStream, ServiceProcess, record_without_timing, same_record

from c3dlazy import verdict
from fuzz.mutate import mutate

pytestmark = [pytest.mark.load, requires_corpus]

MiB = 1024 * 1024
UPLOADS = 1000
IN_FLIGHT = 32
KEEPALIVE_S = 2.0          # below `c3dlazy serve`'s keep-alive time-out of 5 s
CONCURRENCY = 24          # below IN_FLIGHT on purpose: the 503 path is part of the load
MAX_UPLOAD_MB = 4
#: Stated bound on the service's RSS during the run, from the inputs: the largest body it
#: parses is 1.3 MB (oversized ones are refused by their Content-Length); per upload it
#: holds at most that raw, its decoded chunk (float32 points, residuals, masks and
#: analogs: <= 17/8 of the raw bytes) and uvicorn's ~0.3 MB body buffer, so <= 4.5 MB;
#: times CONCURRENCY = 24 uploads: 108 MB, plus ~60 MB of interpreter, numpy, Starlette
#: and uvicorn: 168 MB, rounded up to 200 MB for allocator slack.
RSS_BOUND = 200 * MiB
SAMPLE = 150
ATTEMPTS = 3
WALL_LIMIT = 150.0


def plain(record: dict) -> dict:
    return record_without_timing(json.loads(json.dumps(verdict.jsonable(record))))


def build_inputs(rng: random.Random) -> list[tuple[str, bytes]]:
    """(kind, bytes) for every upload, in sending order."""
    real = [p.read_bytes() for p in corpus_files() if p.stat().st_size <= 1_300_000]
    small = [d for d in real if len(d) <= 200_000]
    tiny = [d for d in real if len(d) <= 48_000]
    assert real and small and tiny
    uploads: list[tuple[str, bytes]] = []
    for _ in range(UPLOADS):
        roll = rng.random()
        if roll < 0.45:
            uploads.append(("real", rng.choice(real)))
        elif roll < 0.70:
            uploads.append(("mutant", mutate(rng.choice(small), rng)[0]))
        elif roll < 0.90:
            d = rng.choice(real)
            uploads.append(("truncated", d[:rng.randrange(1, len(d))]))
        elif roll < 0.99:
            d = rng.choice(tiny)
            if rng.random() < 0.5:
                d = d[:rng.randrange(1, len(d))]
            uploads.append(("pieces", d))
        else:
            uploads.append(("oversize", rng.choice(small) + bytes(MAX_UPLOAD_MB * MiB)))
    return uploads


async def tiny_pieces(data: bytes, seed: int):
    rng = random.Random(seed)
    i = 0
    while i < len(data):
        n = rng.randint(1, 64)
        yield data[i:i + n]
        i += n


class RssWatch(threading.Thread):
    """Samples the service's RSS every 20 ms until stopped; keeps the maximum."""

    def __init__(self, service: ServiceProcess) -> None:
        super().__init__(daemon=True)
        self.service = service
        self.peak = service.rss()
        self.samples = 0
        self.halt = threading.Event()

    def run(self) -> None:
        while not self.halt.wait(0.02):
            self.peak = max(self.peak, self.service.rss())
            self.samples += 1


@pytest.fixture(scope="module")
def service(tmp_path_factory):
    svc = ServiceProcess(tmp_path_factory.mktemp("load"), "--max-upload", str(MAX_UPLOAD_MB),
                         "--read-timeout", "30", "--concurrency", str(CONCURRENCY),
                         "--max-seconds", "20", "--workers", "2").start()
    yield svc
    svc.stop()


class Outcome:
    """What the client saw for one upload: the status of every attempt, the last answer."""

    def __init__(self) -> None:
        self.statuses: list[int] = []
        self.record: dict | None = None
        self.error: BaseException | None = None
        self.retry_after_missing = 0


async def send_all(url: str, uploads: list[tuple[str, bytes]]) -> list[Outcome]:
    """Every upload, IN_FLIGHT at a time; a 503 is retried (at most ATTEMPTS in all) after
    the Retry-After it carries, outside the in-flight slot, as a polite client does."""
    outcomes = [Outcome() for _ in uploads]
    gate = asyncio.Semaphore(IN_FLIGHT)
    # an idle connection is dropped by the client before the server's keep-alive time-out
    # (5 s) can close it under a request just sent on it: httpx's default expiry is the
    # same 5 s, and that race ends a POST in a ReadError no server could have answered
    limits = httpx.Limits(max_connections=IN_FLIGHT, max_keepalive_connections=IN_FLIGHT,
                          keepalive_expiry=KEEPALIVE_S)
    async with httpx.AsyncClient(base_url=url, timeout=60.0, limits=limits) as client:
        async def one(i: int, kind: str, data: bytes) -> None:
            out = outcomes[i]
            for _ in range(ATTEMPTS):
                async with gate:
                    content = tiny_pieces(data, i) if kind == "pieces" else data
                    try:
                        r = await client.post("/v1/validate", params={"name": f"u{i}"},
                                              content=content)
                    except httpx.HTTPError as exc:
                        out.error = exc
                        return
                out.statuses.append(r.status_code)
                if r.status_code != 503:
                    out.record = r.json() if r.status_code == 200 else None
                    return
                wait = r.headers.get("retry-after", "")
                if not wait.isdigit():
                    out.retry_after_missing += 1
                    return
                await asyncio.sleep(int(wait))
        await asyncio.wait_for(asyncio.gather(*(one(i, k, d)
                                                for i, (k, d) in enumerate(uploads))),
                               WALL_LIMIT)
    return outcomes


def test_thousand_uploads_32_in_flight(service):
    rng = random.Random(20261215)
    uploads = build_inputs(rng)
    logged = len(service.access_log())
    watch = RssWatch(service)
    watch.start()
    started = time.monotonic()
    try:
        outcomes = asyncio.run(send_all(service.url, uploads))
    finally:
        watch.halt.set()
        watch.join(5)
    elapsed = time.monotonic() - started

    failures = [(i, uploads[i][0], o.error) for i, o in enumerate(outcomes) if o.error]
    assert failures == [], failures[:5]
    assert sum(o.retry_after_missing for o in outcomes) == 0
    every = [s for o in outcomes for s in o.statuses]
    assert all(s == 200 or 400 <= s < 500 or s == 503 for s in every), set(every)
    final = [o.statuses[-1] for o in outcomes]
    by_status = {s: final.count(s) for s in set(final)}
    busy = every.count(503)
    # retried politely, nearly every upload gets through; each failure is a real refusal
    assert by_status.get(200, 0) >= UPLOADS * 3 // 4, by_status
    for (kind, _), s in zip(uploads, final, strict=True):
        if kind == "oversize":
            assert s in (413, 503)

    assert watch.peak < RSS_BOUND, (watch.peak / MiB, watch.samples)
    health = service.health()
    assert health["status"] == "ok" and health["in_flight"] == 0

    entries = [e for e in service.wait_log(logged + len(every) + 1)[logged:]
               if e["method"] == "POST"]
    assert len(entries) == len(every)       # one access-log line per request
    assert sorted(e["status"] for e in entries) == sorted(every)

    # a sample of the answered uploads: the record equals the CLI's on the same bytes. An
    # upload with a Content-Length (or one that ends inside the parameter window) is read
    # with its size known, as a file is; one without is a stream: the record must equal
    # `c3dlazy validate FILE` or `c3dlazy validate - < FILE` (it differs from both if wrong)
    answered = [i for i, s in enumerate(final) if s == 200]
    sample = random.Random(7).sample(answered, min(SAMPLE, len(answered)))
    mismatched, as_file = [], 0
    for i in sample:
        got = record_without_timing(outcomes[i].record)
        data = uploads[i][1]
        if same_record(got, plain(verdict.validate(OneWayStream(data), mode="lenient"))):
            continue
        if same_record(got, plain(verdict.validate(data, mode="lenient"))):
            as_file += 1
            continue
        mismatched.append((i, uploads[i][0]))
    assert mismatched == []
    print(f"\n{UPLOADS} uploads ({len(every)} requests, {busy} answered 503 and retried) in "
          f"{elapsed:.1f} s, final statuses {by_status}, "
          f"peak RSS {watch.peak / MiB:.0f} MB ({watch.samples} samples), "
          f"max loop lag {health['max_loop_lag_ms']:.0f} ms; sample of {len(sample)}: "
          f"{len(sample) - as_file} equal the stream record, {as_file} the file record")


def test_declared_oversize_bodies_sent_whole_all_get_their_answer(service):
    """400 uploads whose ``Content-Length`` is a 1.3 MB file over the limit, 32 in flight,
    each written whole before its answer is read (as httpx does): all answered 413 (or
    503). The service, refusing before it reads, lingers over the whole declared body;
    lingering over only ``--max-upload`` bytes closed with up to 1.3 MB unread, and the
    reset lost about 1 answer in 100."""
    body = bytes(range(256)) * (1300 * 1000 // 256) + bytes(MAX_UPLOAD_MB * MiB)

    async def run() -> list:
        limits = httpx.Limits(max_connections=IN_FLIGHT, max_keepalive_connections=IN_FLIGHT,
                              keepalive_expiry=KEEPALIVE_S)
        async with httpx.AsyncClient(base_url=service.url, timeout=60.0, limits=limits) as c:
            gate = asyncio.Semaphore(IN_FLIGHT)

            async def one() -> object:
                async with gate:
                    try:
                        return (await c.post("/v1/validate", content=body)).status_code
                    except httpx.HTTPError as exc:
                        return exc
            return await asyncio.wait_for(asyncio.gather(*(one() for _ in range(400))), 120)

    answers = asyncio.run(run())
    lost = [a for a in answers if not isinstance(a, int)]
    assert lost == [], (len(lost), lost[:3])
    assert set(answers) <= {413, 503}
