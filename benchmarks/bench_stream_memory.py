#!/usr/bin/env python
"""Peak memory and throughput of ``iter_chunks`` on a ~1 GB C3D file (issue 3, "Must show" 6).

Builds a synthetic Intel float C3D file on disk (header + parameter section written here
from C3D-FORMAT.md 2-3, frames generated with numpy in chunks; it does not use c3dlazy's
writer), then, each in a fresh subprocess so that its ``VmHWM`` is the peak of that run
alone:

* ``c3dlazy`` -- ``iter_chunks(frames=N)`` with each backend (mmap, pread, stream), decoding
  points, residuals, camera masks and calibrated analogs of every frame;
* ``numpy`` -- the baseline: ``np.memmap`` over the same data section and, per chunk of N
  frames, ``astype(float32)`` copies of the coordinates, the fourth words and the analog
  samples (no validity or calibration logic: the floor for "touch and convert every byte").

It prints peak RSS and throughput (MB/s of frame data) and the ratio of each c3dlazy run to
the baseline, then deletes the file.

    python benchmarks/bench_stream_memory.py [--size-mb 1024] [--frames 4096] [--dir /tmp]
"""

from __future__ import annotations

import argparse
import json
import os
import struct
import subprocess
import sys
import tempfile
import time

import numpy as np

P, A, S = 250, 64, 10                 # points, analog channels, samples per frame
RATE = 100.0
WORDS = 4 * P + A * S                 # float32 values per frame
FB = WORDS * 4                        # bytes per frame


# --------------------------------------------------------------------------- file builder
def _group(name: str, gid: int) -> bytes:
    n = name.encode()
    return bytes([len(n), (-gid) & 0xFF]) + n + struct.pack("<h", 3) + b"\0"


def _param(name: str, gid: int, typ: int, dims: tuple[int, ...], data: bytes) -> bytes:
    n = name.encode()
    body = bytes([typ & 0xFF, len(dims)]) + bytes(dims) + data + b"\0"
    return bytes([len(n), gid]) + n + struct.pack("<h", 2 + len(body)) + body


def _chars(strings: list[str], width: int) -> bytes:
    return b"".join(s.encode().ljust(width) for s in strings)


def header_and_parameters(frames: int) -> bytes:
    """Block 1 + parameter section; POINT:FRAMES as a real (6.1: lifts the 65535 limit)."""
    recs = [
        _group("POINT", 1),
        _param("USED", 1, 2, (), struct.pack("<h", P)),
        _param("SCALE", 1, 4, (), struct.pack("<f", -1.0)),
        _param("RATE", 1, 4, (), struct.pack("<f", RATE)),
        _param("FRAMES", 1, 4, (), struct.pack("<f", float(frames))),
        _param("UNITS", 1, -1, (2,), b"mm"),
        _param("LABELS", 1, -1, (8, P), _chars([f"M{i:03d}" for i in range(P)], 8)),
        _group("ANALOG", 2),
        _param("USED", 2, 2, (), struct.pack("<h", A)),
        _param("RATE", 2, 4, (), struct.pack("<f", RATE * S)),
        _param("GEN_SCALE", 2, 4, (), struct.pack("<f", 1.0)),
        _param("SCALE", 2, 4, (A,), struct.pack(f"<{A}f", *([0.01] * A))),
        _param("OFFSET", 2, 2, (A,), struct.pack(f"<{A}h", *([100] * A))),
        _param("LABELS", 2, -1, (8, A), _chars([f"CH{i:02d}" for i in range(A)], 8)),
    ]
    section = bytes([0, 0x50, 0, 84]) + b"".join(recs) + b"\0\0"
    nblocks = -(-len(section) // 512)
    section = bytearray(section.ljust(nblocks * 512, b"\0"))
    section[2] = nblocks
    data_start = 2 + nblocks
    head = bytearray(512)
    head[0], head[1] = 2, 0x50
    for word, v in ((2, P), (3, A * S), (4, 1), (5, min(frames, 65535)), (9, data_start),
                    (10, S)):
        struct.pack_into("<H", head, 2 * (word - 1), v)
    struct.pack_into("<f", head, 12, -1.0)
    struct.pack_into("<f", head, 20, RATE)
    return bytes(head) + bytes(section)


def build(path: str, size_mb: int) -> int:
    head = header_and_parameters(0)
    frames = max(1, (size_mb * 1024 * 1024 - len(head)) // FB)
    head = header_and_parameters(frames)
    rng = np.random.default_rng(1)
    step = 4096
    with open(path, "wb") as fh:
        fh.write(head)
        base = rng.normal(0, 500, size=(1, P, 3)).astype(np.float32)
        for lo in range(0, frames, step):
            n = min(step, frames - lo)
            fr = np.empty((n, WORDS), dtype="<f4")
            pts = fr[:, :4 * P].reshape(n, P, 4)
            t = (np.arange(lo, lo + n, dtype=np.float32) / RATE)[:, None, None]
            pts[..., :3] = base + 100 * np.sin(t + base / 300)
            w4 = np.full((n, P), float(0x0305), dtype=np.float32)    # cameras 1,2; residual 5
            w4[rng.random((n, P)) < 0.05] = -1.0                     # 5 % invalid
            pts[..., 3] = w4
            fr[:, 4 * P:] = rng.integers(-2000, 2000, size=(n, A * S)).astype(np.float32)
            fh.write(fr.tobytes())
    return frames


# --------------------------------------------------------------------------- child runs
CHILD = r"""
import json, resource, sys, time
import numpy as np

def hwm_mb():
    # VmHWM belongs to this process image: unlike ru_maxrss it is not inherited from the
    # (large) parent through fork + exec
    for line in open("/proc/self/status"):
        if line.startswith("VmHWM:"):
            return int(line.split()[1]) / 1024
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
path, kind, frames, D, F, P, A, S = sys.argv[1], sys.argv[2], int(sys.argv[3]), \
    int(sys.argv[4]), int(sys.argv[5]), int(sys.argv[6]), int(sys.argv[7]), int(sys.argv[8])
W = 4 * P + A * S
t0 = time.perf_counter()
check = 0.0
if kind == "numpy":
    mm = np.memmap(path, dtype="<f4", mode="r", offset=D, shape=(F, W))
    for lo in range(0, F, frames):
        blk = mm[lo:lo + frames]
        pts = blk[:, :4 * P].reshape(-1, P, 4)
        xyz = pts[..., :3].astype(np.float32)
        w4 = pts[..., 3].astype(np.float32)
        ana = blk[:, 4 * P:].reshape(-1, A).astype(np.float32)
        check += float(xyz[-1, 0, 0]) + float(w4[-1, 0]) + float(ana[-1, 0])
    n = F
else:
    import c3dlazy
    backend = {"mmap": None, "pread": "pread", "stream": "stream"}[kind]
    n = 0
    with c3dlazy.open(path, backend=backend) as f:
        assert f.frame_count == F, (f.frame_count, F)
        for ch in f.iter_chunks(frames=frames):
            n += len(ch)
            check += float(ch.points[-1, 0, 0]) + float(ch.residuals[-1, 0]) + \
                float(ch.camera_masks[-1, 0]) + float(ch.analogs[-1, 0])
    assert n == F
dt = time.perf_counter() - t0
print(json.dumps({"kind": kind, "seconds": dt, "frames": n,
                  "maxrss_mb": hwm_mb(),
                  "check": check}))
"""


def run_child(path: str, kind: str, frames: int, D: int, F: int) -> dict:
    out = subprocess.run([sys.executable, "-c", CHILD, path, kind, str(frames), str(D), str(F),
                          str(P), str(A), str(S)], check=True, capture_output=True, text=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def idle_rss_mb() -> float:
    code = ("import numpy, c3dlazy; print(next(int(l.split()[1]) / 1024 for l in "
            "open('/proc/self/status') if l.startswith('VmHWM:')))")
    return float(subprocess.run([sys.executable, "-c", code], check=True, capture_output=True,
                                text=True).stdout)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--size-mb", type=int, default=1024)
    ap.add_argument("--frames", type=int, default=4096, help="frames per chunk")
    ap.add_argument("--dir", default=tempfile.gettempdir())
    ap.add_argument("--repeat", type=int, default=2, help="runs per kind (best is reported)")
    ap.add_argument("--keep", action="store_true", help="do not delete the file")
    args = ap.parse_args()

    path = os.path.join(args.dir, f"c3dlazy_bench_{os.getpid()}.c3d")
    try:
        t0 = time.perf_counter()
        F = build(path, args.size_mb)
        size = os.path.getsize(path)
        D = size - F * FB
        print(f"built {path}: {size / 2**20:.0f} MiB, {F} frames x {FB} B "
              f"(P={P}, A={A}x{S}, float) in {time.perf_counter() - t0:.1f} s")
        data_mb = F * FB / 1e6
        chunk_mb = args.frames * FB / 2**20
        print(f"chunk = {args.frames} frames = {chunk_mb:.1f} MiB of frame data; "
              f"idle interpreter + numpy + c3dlazy: {idle_rss_mb():.0f} MiB peak RSS\n")
        kinds = ["numpy", "mmap", "pread", "stream"]
        best: dict[str, dict] = {}
        for _ in range(args.repeat):
            for kind in kinds:          # interleaved, so cache state is the same for all
                r = run_child(path, kind, args.frames, D, F)
                if kind not in best or r["seconds"] < best[kind]["seconds"]:
                    best[kind] = r
        base = best["numpy"]
        print(f"{'run':<28}{'seconds':>9}{'MB/s':>9}{'peak RSS MiB':>14}{'time/numpy':>12}"
              f"{'RSS/numpy':>11}")
        for kind in kinds:
            r = best[kind]
            label = "numpy memmap+astype" if kind == "numpy" else f"c3dlazy iter_chunks/{kind}"
            print(f"{label:<28}{r['seconds']:9.2f}{data_mb / r['seconds']:9.0f}"
                  f"{r['maxrss_mb']:14.0f}{r['seconds'] / base['seconds']:12.2f}"
                  f"{r['maxrss_mb'] / base['maxrss_mb']:11.2f}")
        print(f"\nthroughput ratio c3dlazy(mmap)/numpy = "
              f"{base['seconds'] / best['mmap']['seconds']:.2f} (1.0 = as fast as the baseline)")
    finally:
        if not args.keep and os.path.exists(path):
            os.remove(path)
            print(f"deleted {path}")


if __name__ == "__main__":
    main()
