#!/usr/bin/env python
"""Mean of every marker over a >1 GB capture: Dask on a 2-worker LocalCluster vs
``iter_chunks`` in one process (issue 11, closing note).

Writes a synthetic capture with :class:`c3dlazy.Writer` in bounded memory (chunks of
frames; every 50th sample of each marker invalid, so the means must skip NaN), then times

* ``iter_chunks`` -- one process: ``f.iter_chunks(frames=N)``, per chunk a float64 NaN-aware
  sum and count per marker and axis (the baseline);
* ``dask`` -- the same float64 NaN-aware sum and count over
  ``c3dlazy.dask.points(path, chunk_frames=M)``, computed on
  ``LocalCluster(n_workers=2, processes=True, threads_per_worker=1)`` (cluster start-up
  excluded and reported apart; the result is checked against ``da.nanmean`` once, untimed:
  dask's nanmean costs about 4x the read itself, so timing it would measure dask, not the
  reader);

alternating the two ``--repeat`` times after one warm-up pass (so both read from the page
cache), checks that the means agree, prints the times and the ratio, and deletes the file.

    python benchmarks/bench_dask_mean.py [--gb 1.1] [--points 64] [--chunk-frames 32768]
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))   # run from a checkout
import c3dlazy

RATE = 200.0


def write_capture(path: str, frames: int, points: int, chunk: int = 16384) -> None:
    """Frames in ``chunk``-frame pieces: memory is one chunk, whatever the file size."""
    rng = np.random.default_rng(11)
    base = rng.normal(0.0, 500.0, size=(points, 3)).astype(np.float32)
    with c3dlazy.Writer(path, n_points=points, point_rate=RATE) as w:
        for lo in range(0, frames, chunk):
            hi = min(frames, lo + chunk)
            t = np.arange(lo, hi, dtype=np.float32)[:, None, None] / RATE
            pts = base[None] + 100.0 * np.sin(t + np.arange(points)[None, :, None])
            i = np.arange(lo, hi)[:, None]
            pts[((i + np.arange(points)[None, :]) % 50) == 0] = np.nan
            w.write_frames(pts)


def mean_iter_chunks(path: str, frames: int) -> np.ndarray:
    with c3dlazy.open(path) as f:
        total = np.zeros((f.point_count, 3))
        count = np.zeros((f.point_count, 3))
        for chunk in f.iter_chunks(frames=frames):
            valid = ~np.isnan(chunk.points)
            total += np.where(valid, chunk.points, 0.0).sum(axis=0, dtype=np.float64)
            count += valid.sum(axis=0)
    return total / count


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--gb", type=float, default=1.1, help="size of the capture (GB, 1e9)")
    ap.add_argument("--points", type=int, default=64)
    ap.add_argument("--chunk-frames", type=int, default=32768, help="frames per Dask task")
    ap.add_argument("--iter-frames", type=int, default=16384, help="frames per iter_chunks")
    ap.add_argument("--repeat", type=int, default=2)
    ap.add_argument("--dir", default=tempfile.gettempdir())
    args = ap.parse_args()

    import dask.array as da
    from distributed import Client, LocalCluster

    import c3dlazy.dask as cdask

    frame_bytes = 16 * args.points
    frames = int(args.gb * 1e9) // frame_bytes + 1
    fd, path = tempfile.mkstemp(suffix=".c3d", dir=args.dir)
    os.close(fd)
    try:
        t0 = time.perf_counter()
        write_capture(path, frames, args.points)
        size = os.path.getsize(path)
        print(f"capture: {frames} frames x {args.points} points, {size / 1e9:.3f} GB, "
              f"written in {time.perf_counter() - t0:.1f} s")
        t0 = time.perf_counter()
        cluster = LocalCluster(n_workers=2, processes=True, threads_per_worker=1,
                               dashboard_address=":0")
        client = Client(cluster)
        print(f"LocalCluster(2 workers, processes) up in {time.perf_counter() - t0:.1f} s")
        try:
            arr = cdask.points(path, chunk_frames=args.chunk_frames)
            print(f"dask array: {arr.numblocks[0]} tasks of {args.chunk_frames} frames")
            valid = ~da.isnan(arr)
            job = (da.where(valid, arr, 0.0).sum(axis=0, dtype=np.float64)
                   / valid.sum(axis=0))
            ref = mean_iter_chunks(path, args.iter_frames)            # warm-up: page cache
            got = client.compute(job).result()
            np.testing.assert_allclose(got, ref, rtol=1e-9, atol=1e-9)
            nanmean = client.compute(da.nanmean(arr, axis=0, dtype=np.float64)).result()
            np.testing.assert_allclose(nanmean, ref, rtol=1e-9, atol=1e-9)
            rows = []
            for _ in range(args.repeat):
                t0 = time.perf_counter()
                mean_iter_chunks(path, args.iter_frames)
                t_iter = time.perf_counter() - t0
                t0 = time.perf_counter()
                client.compute(job).result()
                t_dask = time.perf_counter() - t0
                rows.append((t_iter, t_dask))
                print(f"  iter_chunks {t_iter:6.2f} s ({size / 1e6 / t_iter:6.0f} MB/s)   "
                      f"dask 2 workers {t_dask:6.2f} s ({size / 1e6 / t_dask:6.0f} MB/s)   "
                      f"ratio dask/iter {t_dask / t_iter:.2f}")
            best_iter = min(r[0] for r in rows)
            best_dask = min(r[1] for r in rows)
            print(f"best: iter_chunks {best_iter:.2f} s, dask {best_dask:.2f} s, "
                  f"dask/iter_chunks = {best_dask / best_iter:.2f} "
                  f"(speed-up {best_iter / best_dask:.2f}x); means agree")
        finally:
            client.close()
            cluster.close()
    finally:
        os.unlink(path)


if __name__ == "__main__":
    main()
