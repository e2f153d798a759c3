"""VAX F -> IEEE conversion rate (``numbers.vax_to_ieee``) next to plain-numpy copies.

    python benchmarks/bench_vax.py                 # 24M values (96 MB) and 256 KB pieces
    python benchmarks/bench_vax.py --repeat 15
    python -m pytest benchmarks/bench_vax.py       # pytest-benchmark rows (quick in CI)

Rates are GB/s of VAX input; ratios are c3dlazy's time over a plain-numpy reference
on the same bytes in the same run (lower is better), the functions interleaved so that
load drift cancels: ``memcpy`` is ``np.copyto`` of the patterns into the output and
``swap`` ``np.copyto`` of their byte-swapped float32 view (what numpy does for MIPS
reals). ``96 MB`` converts one 24M-value array into a reused output (memory bound);
``256 KB`` converts one 65536-value piece again and again (in cache, per-call cost
included). The machine is shared: the script prints the best and the spread of the
per-round ratios. The quick mode (``C3DLAZY_BENCH_QUICK=1``) uses 1M values and one
round, and skips the ratio limits.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))   # this checkout's c3dlazy, also when run as a script

from c3dlazy.numbers import ieee_to_vax, vax_to_ieee  # noqa: E402

if __name__ != "__main__":
    pytest.importorskip("pytest_benchmark")

QUICK = bool(os.environ.get("C3DLAZY_BENCH_QUICK"))
BIG = (1 << 20) if QUICK else 24 << 20
PIECE = 1 << 16
#: ratio to ``swap`` the conversion must stay under outside quick mode (regression guard,
#: set from measurements on the 2-core VM with room for its noise)
LIMITS = {"96 MB": 3.5, "256 KB": 9.0}


def patterns(n: int, seed: int = 0) -> np.ndarray:
    """``n`` VAX patterns of capture-like values: +-2000 mm, 10 % zeros (no rare ones)."""
    rng = np.random.default_rng(seed)
    v = rng.uniform(-2000, 2000, n).astype(np.float32)
    v[rng.random(n) < 0.1] = 0
    return ieee_to_vax(v)


def tasks(n: int) -> tuple[dict[str, Callable[[], object]], int]:
    """The conversion and the two references on ``n`` values, and the input bytes of a call.

    Below 1M values one call converts the same piece again and again (in cache).
    """
    raw = patterns(n)
    out = np.empty(n, np.float32)
    reps = range(1 if n >= 1 << 20 else max(1, (1 << 24) // n))

    def conv() -> None:
        for _ in reps:
            vax_to_ieee(raw, out=out)

    def memcpy() -> None:
        for _ in reps:
            np.copyto(out.view(np.uint32), raw)

    def swap() -> None:
        for _ in reps:
            np.copyto(out, raw.view(">f4"))

    return {"vax_to_ieee": conv, "memcpy": memcpy, "swap": swap}, 4 * n * len(reps)


def measure(n: int, rounds: int) -> tuple[dict[str, list[float]], int]:
    """Per-round times of every task (interleaved) and the input bytes one call covers."""
    fns, nbytes = tasks(n)
    times: dict[str, list[float]] = {k: [] for k in fns}
    for fn in fns.values():
        fn()                        # warm: pages touched, caches filled
    for _ in range(rounds):
        for name, fn in fns.items():
            t = time.perf_counter()
            fn()
            times[name].append(time.perf_counter() - t)
    return times, nbytes


def report(label: str, times: dict[str, list[float]], nbytes: int) -> dict[str, float]:
    conv = times["vax_to_ieee"]
    ratios = {}
    for ref in ("memcpy", "swap"):
        per_round = sorted(c / r for c, r in zip(conv, times[ref], strict=True))
        ratios[ref] = min(conv) / min(times[ref])
        print(f"{label:>7}  vs {ref:6}: {ratios[ref]:5.2f}x  (per round "
              f"{per_round[0]:.2f}..{per_round[-1]:.2f})")
    rates = "  ".join(f"{k} {nbytes / min(t) / 1e9:5.2f}" for k, t in times.items())
    print(f"{label:>7}  GB/s best: {rates}")
    return ratios


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n", 1)[0])
    ap.add_argument("--repeat", type=int, default=1 if QUICK else 9)
    args = ap.parse_args(argv)
    for label, n in (("96 MB", BIG), ("256 KB", PIECE)):
        report(label, *measure(n, args.repeat))


# ----------------------------------------------------------------------------- pytest-benchmark
def test_vax_to_ieee_big(benchmark):
    raw = patterns(BIG)
    out = np.empty(BIG, np.float32)
    benchmark(vax_to_ieee, raw, out=out)


def test_swap_copy_big(benchmark):
    raw = patterns(BIG)
    out = np.empty(BIG, np.float32)
    benchmark(np.copyto, out, raw.view(">f4"))


def test_vax_ratios(record_property):
    """Conversion over the byte-swapping copy; limits checked outside quick mode."""
    over = {}
    for label, n in (("96 MB", BIG), ("256 KB", PIECE)):
        ratio = report(label, *measure(n, 1 if QUICK else 7))["swap"]
        record_property(label, round(ratio, 3))
        if ratio > LIMITS[label]:
            over[label] = round(ratio, 2)
    if not QUICK:
        assert not over, f"vax_to_ieee over its ratio limits: {over}"


if __name__ == "__main__":
    main()
