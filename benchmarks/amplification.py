#!/usr/bin/env python
"""Memory amplification of a small hostile input, per backend (issue 9 item 1).

The input (built here from C3D-FORMAT.md 2-3 with ``fuzz/rawc3d.py``, not with c3dlazy):
~295 KB whose ``ANALOG:USED`` claims 65535 channels, 17 samples per frame
(``ANALOG:RATE`` = 17 x ``POINT:RATE``), 574 frames declared; one frame (float
storage) would be 65535 x 17 x 4 bytes = 4.5 MB, so not one frame is present. Each
backend runs in a fresh subprocess that opens the input in lenient mode and runs
``iter_chunks(frames=512)`` to the end, and reports the tracemalloc peak (Python and
numpy allocations) and the peak RSS (``ru_maxrss``) above the interpreter's RSS before the read:

``bytes`` ``mmap`` ``pread`` ``fileobj`` (seekable ``BytesIO``) ``pipe`` (a real
``os.pipe`` fed by a thread: the non-seekable stream backend) ``push`` (``PushReader``
fed 64 KiB pieces; skipped when the library has none).

    python benchmarks/amplification.py [--repo PATH] [--json]

``--repo`` selects the library checkout to measure (e.g. an older commit exported with
``git archive``), default this one.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent.parent
BACKENDS = ("bytes", "mmap", "pread", "fileobj", "pipe", "push")
MiB = 1024 * 1024


def build_input(size: int = 295_000) -> bytes:
    """The issue's example: 65535 declared channels x 17 samples, 574 frames, ~295 KB."""
    sys.path.insert(0, str(HERE))
    from fuzz.rawc3d import build_c3d, group_record, int_param, real_param
    recs = [group_record("POINT", 1), int_param("USED", 1, 0), real_param("SCALE", 1, -1.0),
            real_param("RATE", 1, 100.0), int_param("FRAMES", 1, 574),
            group_record("ANALOG", 2), int_param("USED", 2, -1),     # 0xFFFF: 65535
            real_param("RATE", 2, 1700.0)]
    head = build_c3d(recs, points=0, analog=17, samples=17, last=574, scale=-1.0, rate=100.0)
    body = bytes((i * 7919) % 251 for i in range(size - len(head)))
    return head + body


CHILD = r"""
import json, os, resource, sys, threading, tracemalloc, warnings
sys.path.insert(0, sys.argv[1])
warnings.simplefilter("ignore")
import numpy as np
import c3dlazy
kind, path = sys.argv[2], sys.argv[3]
data = open(path, "rb").read()

def rss_kb():
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss

def pipe_reader(data):
    r, w = os.pipe()
    def feed():
        with os.fdopen(w, "wb", buffering=0) as fw:
            try:
                for i in range(0, len(data), 65536):
                    fw.write(data[i:i + 65536])
            except OSError:
                pass
    t = threading.Thread(target=feed, daemon=True)
    t.start()
    return os.fdopen(r, "rb")

import io, time
base_rss = rss_kb()
tracemalloc.start()
t0 = time.perf_counter()
frames = 0
error = None
try:
    if kind == "push":
        reader = c3dlazy.PushReader(mode="lenient", chunk_frames=512)
        for i in range(0, len(data), 65536):
            for ch in reader.feed(data[i:i + 65536]):
                frames = ch.stop
        for ch in reader.close():
            frames = ch.stop
    else:
        src = {"bytes": lambda: data, "mmap": lambda: path, "pread": lambda: path,
               "fileobj": lambda: io.BytesIO(data), "pipe": lambda: pipe_reader(data)}[kind]()
        kw = {"backend": "pread"} if kind == "pread" else {}
        with c3dlazy.open(src, mode="lenient", **kw) as f:
            for ch in f.iter_chunks(frames=512):
                frames = ch.stop
except c3dlazy.C3DError as exc:
    error = exc.code
seconds = time.perf_counter() - t0
_, peak = tracemalloc.get_traced_memory()
tracemalloc.stop()
print(json.dumps({"backend": kind, "tracemalloc_peak_mb": peak / 2**20,
                  "rss_growth_mb": (rss_kb() - base_rss) / 1024, "seconds": seconds,
                  "frames": frames, "error": error}))
"""


def run(repo: Path, kind: str, path: str) -> dict:
    if kind == "push":
        probe = subprocess.run([sys.executable, "-c", "import sys; sys.path.insert(0, sys.argv[1]);"
                                " import c3dlazy; c3dlazy.PushReader", str(repo)],
                               capture_output=True)
        if probe.returncode:
            return {"backend": kind, "skipped": "no PushReader in this checkout"}
    out = subprocess.run([sys.executable, "-c", CHILD, str(repo), kind, path],
                         capture_output=True, text=True, timeout=300)
    if out.returncode:
        return {"backend": kind, "failed": out.stderr.strip().splitlines()[-1:]}
    return json.loads(out.stdout.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repo", default=str(HERE))
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    data = build_input()
    with tempfile.NamedTemporaryFile(suffix=".c3d", delete=False) as fh:
        fh.write(data)
        path = fh.name
    try:
        rows = [run(Path(args.repo), kind, path) for kind in BACKENDS]
    finally:
        os.unlink(path)
    bound = (64 * MiB + 4 * len(data)) / MiB
    if args.json:
        print(json.dumps({"input_bytes": len(data), "bound_mb": bound, "rows": rows}))
        return
    print(f"input {len(data)} bytes; bound 64 MiB + 4 x input = {bound:.1f} MiB; repo {args.repo}")
    print(f"{'backend':8} {'tracemalloc peak MiB':>21} {'RSS growth MiB':>15} {'seconds':>8} "
          f"{'frames':>6}  error")
    for r in rows:
        if "tracemalloc_peak_mb" not in r:
            print(f"{r['backend']:8} {r.get('skipped') or r.get('failed')}")
            continue
        print(f"{r['backend']:8} {r['tracemalloc_peak_mb']:21.1f} {r['rss_growth_mb']:15.1f} "
              f"{r['seconds']:8.2f} {r['frames']:6}  {r['error'] or ''}")


if __name__ == "__main__":
    main()
