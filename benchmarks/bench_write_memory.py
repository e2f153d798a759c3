"""Peak memory of streaming ~1 GB of frames through :class:`c3dlazy.Writer`.

A script, not a test::

    python benchmarks/bench_write_memory.py            # 1 GB, float storage, Intel
    python benchmarks/bench_write_memory.py --gb 0.2 --storage int --processor dec

The measurement runs in a fresh child process (so the parent's imports do not
count) which writes the file from a frame generator, chunk by chunk, then
prints its peak resident set size (``resource.getrusage(RUSAGE_SELF).ru_maxrss``)
and the RSS right after the imports. The file is written to a temporary
directory and deleted afterwards (``--keep PATH`` keeps it).
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time


def child(args: argparse.Namespace) -> None:
    import resource

    import numpy as np

    import c3dlazy
    from c3dlazy.writer import Writer

    base_kb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    P, A, S = args.points, args.analog, args.samples
    word = 2 if args.storage == "int" else 4
    frame_bytes = (4 * P + A * S) * word
    frames = int(args.gb * 1e9) // frame_bytes
    chunk = args.chunk

    def generator():
        """Frames as they would arrive from a capture: chunk by chunk, never all at once."""
        t0 = np.arange(chunk, dtype=np.float64)[:, None, None]
        shape = np.arange(P * 3, dtype=np.float64).reshape(1, P, 3)
        a0 = np.arange(A, dtype=np.float64)[None, :]
        for lo in range(0, frames, chunk):
            n = min(chunk, frames - lo)
            pts = (np.sin((t0[:n] + lo) * 0.01) * 1000.0 + shape)
            pts[::97, 0] = np.nan                                # some gaps
            an = np.cos(np.arange(n * S, dtype=np.float64)[:, None] * 0.001 + a0) * 1000.0
            yield pts, an

    t = time.perf_counter()
    with Writer(args.out, n_points=P, n_analog=A, analog_samples_per_frame=S,
                point_rate=100.0, storage=args.storage, scale=0.1 if args.storage == "int"
                else None, processor=args.processor,
                analog_scale=1000.0 / 32000 if args.storage == "int" else None) as w:
        for pts, an in generator():
            w.write_frames(pts, analogs=an)
    elapsed = time.perf_counter() - t
    peak_kb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    size = os.path.getsize(args.out)
    with c3dlazy.open(args.out) as f:               # spot check (mapped, touches 2 chunks)
        assert f.frame_count == frames, (f.frame_count, frames)
        last = np.asarray(f.points[frames - 3:frames])
        assert last.shape == (3, P, 3)
    print(f"wrote {size / 1e9:.3f} GB ({frames} frames x {frame_bytes} bytes, "
          f"{args.storage}/{args.processor}, chunk {chunk} frames) in {elapsed:.1f} s "
          f"({size / 1e6 / elapsed:.0f} MB/s)")
    print(f"RSS after imports: {base_kb / 1024:.1f} MB")
    print(f"peak RSS while writing: {peak_kb / 1024:.1f} MB")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--gb", type=float, default=1.0)
    ap.add_argument("--points", type=int, default=50)
    ap.add_argument("--analog", type=int, default=16)
    ap.add_argument("--samples", type=int, default=10)
    ap.add_argument("--chunk", type=int, default=2000, help="frames per write_frames call")
    ap.add_argument("--storage", choices=["float", "int"], default="float")
    ap.add_argument("--processor", choices=["intel", "dec", "mips"], default="intel")
    ap.add_argument("--keep", metavar="PATH", help="write here and keep the file")
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--out", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        child(args)
        return
    with tempfile.TemporaryDirectory() as tmp:
        out = args.keep or os.path.join(tmp, "bench.c3d")
        cmd = [sys.executable, os.path.abspath(__file__), "--child", "--out", out,
               "--gb", str(args.gb), "--points", str(args.points), "--analog", str(args.analog),
               "--samples", str(args.samples), "--chunk", str(args.chunk),
               "--storage", args.storage, "--processor", args.processor]
        subprocess.run(cmd, check=True)


if __name__ == "__main__":
    main()
