#!/usr/bin/env python
"""The ingestion store: service figures as ratios to in-process baselines, same run.

* small-capture ingest: uploads/s of ``POST /v1/captures`` (SQLite, fsync, ``--clients``
  in flight, distinct files so every one is stored) against in-process ``Store.put``
  of the same files (a fresh store) and against ``POST /v1/validate`` of the same files;
* one large upload (``--mb`` MB written with ``c3dlazy.Writer``): MB/s of
  ``POST /v1/validate`` and of ``POST /v1/captures`` against in-process ``PushReader``
  fed the same bytes in 1 MiB pieces (and 64 KiB pieces, the figure of
  bench_server.py), each a memoryview of the bytes in memory (the parse alone: a
  ``bytes`` slice per piece would add a copy, and page faults whose cost depends on the
  process's allocation history, 800-1700 MB/s for the same parse here), and of
  ``POST /v1/captures`` against in-process ``Store.put`` of the file (the same parse,
  hash, write and fsync: the disk's part is in both); the client streams the file with
  ``socket.sendfile`` (the body's bytes cost the client no Python work);
* the frames window: latency of ``GET /v1/captures/{id}/frames?start=&stop=`` (NPZ)
  against ``f.points[a:b]`` (+ residuals and analogs) on the mapped local file.

Rounds alternate baseline and service runs, so a change in the machine's load hits
both; medians are reported. Every answer is checked (status, id, array equality).

    python benchmarks/bench_store.py [--rounds 3] [--mb 256] [--small 200] [--clients 8]
"""

from __future__ import annotations

import argparse
import asyncio
import hashlib
import io
import shutil
import socket
import sys
import tempfile
import time
from pathlib import Path

import httpx
import numpy as np

REPO = Path(__file__).resolve().parent.parent
sys.path[:0] = [str(REPO), str(REPO / "tests"), str(REPO / "benchmarks")]

from bench_server import write_large  # noqa: E402
from serverkit import ServiceProcess  # noqa: E402
from storekit import make_capture  # noqa: E402

import c3dlazy  # noqa: E402
from c3dlazy.store import Store  # noqa: E402

MiB = 1024 * 1024


def median(values: list[float]) -> float:
    return sorted(values)[len(values) // 2]


def small_files(n: int, seed: int) -> list[bytes]:
    """``n`` distinct small captures (about 20-60 KB: 10 markers, 100-300 frames)."""
    labels = [f"M{i}" for i in range(10)]
    return [make_capture(labels, frames=100 + (i * 7) % 200, seed=seed * 100_000 + i,
                         analog_labels=("FZ",), samples=5) for i in range(n)]


def in_process_put(files: list[bytes], root: Path) -> float:
    with Store(root) as s:
        start = time.perf_counter()
        for d in files:
            assert s.put(d).created
        return len(files) / (time.perf_counter() - start)


def service_rate(url: str, path: str, files: list[bytes], clients: int, status: int) -> float:
    async def run() -> None:
        limits = httpx.Limits(max_connections=clients, max_keepalive_connections=clients)
        async with httpx.AsyncClient(base_url=url, timeout=120, limits=limits) as client:
            queue = list(enumerate(files))

            async def worker() -> None:
                while queue:
                    _, body = queue.pop()
                    r = await client.post(path, content=body)
                    if r.status_code != status:
                        raise AssertionError(f"{path}: {r.status_code} {r.text[:200]}")
            await asyncio.gather(*(worker() for _ in range(clients)))

    start = time.perf_counter()
    asyncio.run(run())
    return len(files) / (time.perf_counter() - start)


def push_rate(data: bytes, piece: int) -> float:
    view = memoryview(data)
    start = time.perf_counter()
    r = c3dlazy.PushReader(mode="lenient", size=len(data))
    for i in range(0, len(data), piece):
        r.feed(view[i:i + piece])
    r.close()
    return len(data) / MiB / (time.perf_counter() - start)


def event_loop() -> str:
    """The loop uvicorn's ``loop="auto"`` picks here (uvloop when installed)."""
    try:
        import uvloop  # noqa: F401
    except ImportError:
        return "asyncio"
    return "uvloop"


def large_put(big: Path, root: Path) -> float:
    """MB/s of in-process ``Store.put`` of the file (read, parse, sha256, write, fsync,
    rename, commit): what ``POST /v1/captures`` does, without HTTP."""
    with Store(root) as s, open(big, "rb") as fh:
        start = time.perf_counter()
        assert s.put(fh).created
        rate = big.stat().st_size / MiB / (time.perf_counter() - start)
    shutil.rmtree(root)
    return rate


def sendfile_upload(port: int, path: str, big: Path) -> tuple[float, bytes]:
    """MB/s of one upload streamed with ``socket.sendfile``; the answer's body."""
    size = big.stat().st_size
    with socket.create_connection(("127.0.0.1", port)) as s, open(big, "rb") as fh:
        start = time.perf_counter()
        s.sendall(f"POST {path} HTTP/1.1\r\nHost: bench\r\nContent-Length: {size}\r\n"
                  "Connection: close\r\n\r\n".encode())
        s.sendfile(fh)
        answer = b""
        while data := s.recv(1 << 16):
            answer += data
        elapsed = time.perf_counter() - start
    head, _, body = answer.partition(b"\r\n\r\n")
    if not head.startswith((b"HTTP/1.1 200", b"HTTP/1.1 201")):
        raise AssertionError(f"{path}: {head[:80]!r} {body[:200]!r}")
    return size / MiB / elapsed, body


def frames_latency(url: str, cid: str, local: object, windows: list[tuple[int, int]]) -> float:
    with httpx.Client(base_url=url, timeout=60) as c:
        start = time.perf_counter()
        for a, b in windows:
            r = c.get(f"/v1/captures/{cid}/frames", params={"start": a, "stop": b})
            z = np.load(io.BytesIO(r.content))
            if r.status_code != 200 or z["points"].shape[0] != b - a:
                raise AssertionError(f"frames {a}:{b}: {r.status_code}")
        return (time.perf_counter() - start) / len(windows)


def local_latency(f: object, windows: list[tuple[int, int]]) -> float:
    s = f.analog_samples_per_frame  # type: ignore[attr-defined]
    start = time.perf_counter()
    for a, b in windows:
        np.asarray(f.points[a:b])          # type: ignore[attr-defined]
        np.asarray(f.residuals[a:b])       # type: ignore[attr-defined]
        np.asarray(f.analogs[a * s:b * s])  # type: ignore[attr-defined]
    return (time.perf_counter() - start) / len(windows)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--mb", type=int, default=256, help="size of the large upload")
    ap.add_argument("--small", type=int, default=200, help="small captures per round")
    ap.add_argument("--clients", type=int, default=8, help="uploads in flight")
    ap.add_argument("--window", type=int, default=1000, help="frames per window")
    ap.add_argument("--dir", default=None, help="where the stores and the large file go")
    args = ap.parse_args(argv)

    work = Path(tempfile.mkdtemp(prefix="bench_store_", dir=args.dir))
    big = work / "large.c3d"
    svc = ServiceProcess(work, "--store", str(work / "served"), "--max-upload",
                         str(args.mb * 2), "--concurrency", str(max(16, args.clients)),
                         "--read-timeout", "600", "--max-seconds", "600")
    rows: dict[str, list[float]] = {k: [] for k in (
        "put", "post", "validate", "push1m", "push64k", "big_put", "big_validate", "big_store",
        "local", "frames")}
    try:
        svc.start()
        write_large(big, args.mb)
        data = big.read_bytes()
        size = len(data) / MiB
        push_rate(data, MiB)                     # warm-up: first-touch costs out of round 1
        for r in range(args.rounds):
            files = small_files(args.small, seed=r)
            rows["put"].append(in_process_put(files, work / f"inproc{r}"))
            rows["post"].append(service_rate(svc.url, "/v1/captures", files, args.clients, 201))
            rows["validate"].append(service_rate(svc.url, "/v1/validate", files,
                                                 args.clients, 200))
            shutil.rmtree(work / f"inproc{r}")
            rows["push1m"].append(push_rate(data, MiB))
            rows["push64k"].append(push_rate(data, 65536))
            rows["big_put"].append(large_put(big, work / f"inproc{r}"))
            rows["big_validate"].append(sendfile_upload(svc.port, "/v1/validate", big)[0])
            rate, body = sendfile_upload(svc.port, "/v1/captures", big)
            rows["big_store"].append(rate)
            cid = "sha256:" + hashlib.sha256(data).hexdigest()
            assert cid.encode() in body
            with httpx.Client(base_url=svc.url) as c:     # the next round stores it anew
                assert c.delete(f"/v1/captures/{cid}").status_code == 204
        # the frames window, on a stored copy of the large file
        rate, body = sendfile_upload(svc.port, "/v1/captures", big)
        cid = "sha256:" + hashlib.sha256(data).hexdigest()
        with c3dlazy.open(str(big), mode="lenient") as f:
            rng = np.random.default_rng(3)
            n = f.frame_count
            windows = [(int(a), int(a) + args.window)
                       for a in rng.integers(0, n - args.window, 20)]
            with httpx.Client(base_url=svc.url) as c:
                r = c.get(f"/v1/captures/{cid}/frames", params={"start": 5, "stop": 9})
                z = np.load(io.BytesIO(r.content))
                np.testing.assert_array_equal(z["points"], f.points[5:9])
            for _ in range(args.rounds):
                rows["local"].append(local_latency(f, windows))
                rows["frames"].append(frames_latency(svc.url, cid, f, windows))
        m = {k: median(v) for k, v in rows.items()}
        print(f"small captures: {args.small} distinct files per round (10 markers, 100-300 "
              f"frames), {args.clients} in flight; medians of {args.rounds} rounds")
        print(f"  in-process Store.put (SQLite, fsync) : {m['put']:8.1f} captures/s")
        print(f"  POST /v1/captures                     : {m['post']:8.1f} uploads/s  "
              f"ratio to Store.put {m['post'] / m['put']:.2f}, to /v1/validate "
              f"{m['post'] / m['validate']:.2f}")
        print(f"  POST /v1/validate                     : {m['validate']:8.1f} uploads/s")
        print(f"large upload: {size:.0f} MB (sendfile client; server event loop: "
              f"{event_loop()})")
        print(f"  in-process PushReader, 1 MiB pieces   : {m['push1m']:8.1f} MB/s")
        print(f"  in-process PushReader, 64 KiB pieces  : {m['push64k']:8.1f} MB/s")
        print(f"  in-process Store.put (file, fsync)    : {m['big_put']:8.1f} MB/s")
        for key, label in (("big_validate", "POST /v1/validate"),
                           ("big_store", "POST /v1/captures")):
            print(f"  {label:<38}: {m[key]:8.1f} MB/s  ratio to PushReader 1 MiB "
                  f"{m[key] / m['push1m']:.2f}, 64 KiB {m[key] / m['push64k']:.2f}")
        print(f"  POST /v1/captures to in-process Store.put: ratio "
              f"{m['big_store'] / m['big_put']:.2f}")
        print(f"frames window: {args.window} frames x {f.point_count} points, NPZ")
        print(f"  local f.points/residuals/analogs[a:b] : {m['local'] * 1000:8.2f} ms")
        print(f"  GET /v1/captures/{{id}}/frames         : {m['frames'] * 1000:8.2f} ms  "
              f"ratio {m['frames'] / m['local']:.1f}")
    finally:
        svc.stop()
        shutil.rmtree(work, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
