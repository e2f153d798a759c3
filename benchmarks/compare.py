"""Read speed of c3dlazy as ratios against a plain-numpy baseline measured in the same run.

The baseline is what a reader cannot beat without skipping work: ``np.memmap`` over the
data section of the same file plus one ``astype(np.float32)`` of every stored value
(points, fourth words and analog samples alike; for DEC reals the baseline uses the
bit patterns as IEEE, i.e. skips the VAX conversion). A ratio of 1.0 means c3dlazy
decodes (scale, NaN masking, residual/camera words, analog calibration) as fast as numpy
copies the raw values; below 1.0 is faster.

    python benchmarks/compare.py                 # ~400 MB per file, all processors
    python benchmarks/compare.py --mb 100 --repeat 5 --kinds intel-float,intel-int

Machines here are shared and noisy: the best of ``--repeat`` runs is reported, and only
ratios are meaningful.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

import numpy as np

import c3dlazy

KINDS = ("intel-float", "intel-int", "mips-float", "dec-float", "dec-int")


def make_file(path: Path, kind: str, mb: int, points: int = 50, channels: int = 16,
              samples: int = 10) -> None:
    proc, storage = kind.split("-")
    word = 4 if storage == "float" else 2
    fb = (4 * points + channels * samples) * word
    frames = max(1, mb * 1024 * 1024 // fb)
    rng = np.random.default_rng(0)
    chunk = 20_000
    with c3dlazy.Writer(path, n_points=points, n_analog=channels,
                        analog_samples_per_frame=samples, point_rate=100.0, storage=storage,
                        scale=0.1 if storage == "int" else -1.0, processor=proc,
                        raw_analogs=True) as w:           # ADC-like codes, as stored
        for lo in range(0, frames, chunk):
            n = min(chunk, frames - lo)
            pts = rng.uniform(-2000, 2000, (n, points, 3)).astype(np.float32)
            pts[rng.random((n, points)) < 0.05] = np.nan
            ana = rng.integers(-2000, 2000, (n * samples, channels)).astype(np.float32)
            w.write_frames(pts, analogs=ana)


def best(fn, repeat: int) -> float:
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return min(times)


def baseline(path: Path, f: c3dlazy.C3DFile) -> np.ndarray:
    lay = f.layout
    fmt = lay.number_format
    word = fmt.int16 if lay.storage == "int" else (np.dtype("<f4") if fmt.vax else fmt.float32)
    mm = np.memmap(path, dtype=word, mode="r", offset=lay.data_offset,
                   shape=(lay.frame_count, lay.values_per_frame))
    return mm.astype(np.float32)


def run(kind: str, path: Path, repeat: int) -> dict[str, float]:
    with c3dlazy.open(path) as f:
        t_base = best(lambda: baseline(path, f), repeat)
        t_points = best(lambda: np.asarray(f.points), repeat)
        t_analogs = best(lambda: np.asarray(f.analogs), repeat)
        t_all = best(lambda: (np.asarray(f.points), np.asarray(f.residuals),
                              np.asarray(f.analogs)), repeat)
        t_chunks = best(lambda: [None for _ in f.iter_chunks(frames=8192)], repeat)
        mid = f.frame_count // 2
        t_slice = best(lambda: f.points[mid:mid + 1000], repeat)
        t_slice_base = best(lambda: baseline_slice(path, f, mid, 1000), repeat)
    t_open = best(lambda: c3dlazy.open(path).close(), repeat)
    return {"baseline_s": t_base, "points": t_points / t_base, "analogs": t_analogs / t_base,
            "points+residuals+analogs": t_all / t_base, "iter_chunks": t_chunks / t_base,
            "slice_1000": t_slice / t_slice_base, "open_ms": t_open * 1e3}


def baseline_slice(path: Path, f: c3dlazy.C3DFile, lo: int, n: int) -> np.ndarray:
    lay = f.layout
    word = lay.number_format.int16 if lay.storage == "int" else np.dtype("<f4")
    mm = np.memmap(path, dtype=word, mode="r", offset=lay.frame_offset(lo),
                   shape=(n, lay.values_per_frame))
    return mm.astype(np.float32)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--mb", type=int, default=400, help="size of each generated file")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--kinds", default=",".join(KINDS))
    ap.add_argument("--dir", default=None, help="where to keep the generated files")
    args = ap.parse_args()
    folder = Path(args.dir or tempfile.mkdtemp(prefix="c3dlazy-bench-"))
    folder.mkdir(parents=True, exist_ok=True)
    print(f"files in {folder}, {args.mb} MB each, best of {args.repeat}; ratios = c3dlazy / "
          "numpy memmap+astype of the same file (lower is better)")
    header = f"{'kind':<12} {'points':>7} {'analogs':>8} {'all3':>6} {'chunks':>7} " \
             f"{'slice':>6} {'open ms':>8} {'baseline s':>10}"
    print(header)
    for kind in args.kinds.split(","):
        path = folder / f"{kind}-{args.mb}mb.c3d"
        if not path.exists():
            make_file(path, kind, args.mb)
        r = run(kind, path, args.repeat)
        print(f"{kind:<12} {r['points']:>7.2f} {r['analogs']:>8.2f} "
              f"{r['points+residuals+analogs']:>6.2f} {r['iter_chunks']:>7.2f} "
              f"{r['slice_1000']:>6.2f} {r['open_ms']:>8.2f} {r['baseline_s']:>10.3f}")
        if not args.dir:
            os.unlink(path)
    if not args.dir:
        os.rmdir(folder)


if __name__ == "__main__":
    main()
