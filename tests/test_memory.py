"""Issue 6, promise 3: memory bounded by the input size plus the configured Limits.

* tracemalloc on small hostile inputs whose header and parameters claim huge
  counts (the 1 KB file with 65535 points x 4e9 frames, 65535 analog channels x
  65535 samples, frames that hold no bytes, a long stream that claims 4e9 frames);
* the same inputs in a subprocess under RLIMIT_AS (a huge allocation attempt
  would show up as MemoryError -> LIMIT_RESOURCES, which must never happen);
* a mapped file that shrinks after open() gives a C3DError on the next read,
  not SIGBUS (run in a subprocess so a SIGBUS fails the test instead of pytest);
  ``backend="pread"`` follows a file that changes.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import tracemalloc
import warnings
from pathlib import Path

import numpy as np
import pytest

import c3dlazy

REPO = Path(__file__).resolve().parent.parent
try:
    from fuzz import promise
    from fuzz.seeds import group, i16, param, raw_c3d, real
except ImportError:  # pytest started without the repo root on sys.path
    sys.path.insert(0, str(REPO))
    from fuzz import promise
    from fuzz.seeds import group, i16, param, raw_c3d, real

MB = 1024 * 1024


def claim(P: int = 65535, frames: float = 4e9, A: int = 0, S: int = 0, *,
          size: int = 1024) -> bytes:
    """A small file whose header and parameters claim P points, A x S analog, ``frames`` frames
    through every frame-count source (POINT:FRAMES and LONG_FRAMES real, TRIAL 32-bit)."""
    recs = (group("POINT", 1) + param("USED", 1, 2, (), i16(P))
            + param("FRAMES", 1, 4, (), real(frames)) + param("LONG_FRAMES", 1, 4, (), real(frames))
            + param("SCALE", 1, 4, (), real(-1.0)) + param("RATE", 1, 4, (), real(100.0))
            + group("TRIAL", 2) + param("ACTUAL_START_FIELD", 2, 2, (2,), i16(1) + i16(0))
            + param("ACTUAL_END_FIELD", 2, 2, (2,), i16(0xFFFF) + i16(0xFFFF)))
    if A:
        recs += (group("ANALOG", 3) + param("USED", 3, 2, (), i16(A))
                 + param("RATE", 3, 4, (), real(100.0 * S)))
    d = raw_c3d(recs, points=P, last=65535, analog=min(A * S, 65535), samples=S)
    return d.ljust(size, b"\0")


def long_stream_claim(size: int = 256 * 1024) -> bytes:
    """Bigger than the 255-block parameter window, so a stream's size is unknown at open():
    the 4e9 declared frames cannot be checked against the size."""
    recs = (group("POINT", 1) + param("USED", 1, 2, (), i16(1))
            + param("FRAMES", 1, 4, (), real(4e9)) + param("SCALE", 1, 4, (), real(-1.0))
            + param("RATE", 1, 4, (), real(100.0)))
    return raw_c3d(recs, points=1, last=65535, data=bytes(16) * (size // 16))


CASES = {
    "65535-points-x-4e9-frames": (claim(), 8),
    "65535-analog-x-65535-samples": (claim(P=0, A=65535, S=65535), 12),
    "points-and-analog": (claim(P=65535, A=65535, S=1), 16),
    "frames-without-data-4e9": (claim(P=0), 4),
}


def _no_exhaustion(outcomes) -> None:
    for o in outcomes:
        codes = [o.open_error, *o.step_errors.values()]
        assert "LIMIT_RESOURCES" not in codes, f"{o.source}/{o.mode}: an allocation failed: {o}"


@pytest.mark.parametrize("name", list(CASES))
@pytest.mark.parametrize("source", ["bytes", "stream"])
def test_small_hostile_claim_allocates_little(name: str, source: str) -> None:
    data, budget_mb = CASES[name]
    assert len(data) == 1024
    warnings.simplefilter("ignore")
    tracemalloc.start()
    try:
        outcomes = promise.check(data, sources=(source,))
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    _no_exhaustion(outcomes)
    # synthesised labels for 65535 points (or channels) are the largest item: ~4 MB each,
    # bounded by Limits.max_points / max_analog_channels, not by anything the file says
    assert peak < budget_mb * MB, f"{name}: peak {peak / MB:.1f} MB from a 1 KB file"


def test_the_1kb_claim_is_refused_strict_and_empty_lenient() -> None:
    data = claim()
    with pytest.raises(c3dlazy.C3DError):
        c3dlazy.open(data)
    with c3dlazy.open(data, mode="lenient") as f:
        assert f.frame_count == 0            # no frame fits: nothing is fabricated
        assert np.asarray(f.points).shape == (0, f.point_count, 3)
        assert f.diagnostics


def test_long_stream_claim_is_bounded() -> None:
    data = long_stream_claim()
    warnings.simplefilter("ignore")
    tracemalloc.start()
    try:
        outcomes = promise.check(data, sources=("stream",), chunk_frames=1024)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    _no_exhaustion(outcomes)
    assert peak < 4 * len(data) + 8 * MB
    for o in outcomes:
        if o.opened:
            assert o.frames <= len(data) // 16
    f = c3dlazy.open(promise.NonSeekable(data), mode="lenient")
    with pytest.raises(c3dlazy.LimitExceededError):
        _ = f.frame_numbers                   # 4e9 int64s: refused by max_read_bytes
    with pytest.raises(c3dlazy.LimitExceededError):
        f.point_times[:]


def test_frames_without_data_are_capped() -> None:
    data = claim(P=0)
    with pytest.raises(c3dlazy.LimitExceededError):
        c3dlazy.open(data)
    with c3dlazy.open(data, mode="lenient") as f:
        assert f.frame_count == c3dlazy.Limits().max_frames_without_data
        assert "LIMIT_FRAMES_WITHOUT_DATA" in [d.code for d in f.diagnostics]
    lim = c3dlazy.Limits(max_frames_without_data=10)
    with c3dlazy.open(data, mode="lenient", limits=lim) as f:
        assert f.frame_count == 10 and len(list(f.iter_chunks(frames=3))) == 4


_RLIMIT_SCRIPT = textwrap.dedent("""
    import resource, sys, warnings
    sys.path.insert(0, {repo!r})
    warnings.simplefilter("ignore")
    import numpy, c3dlazy
    from fuzz import promise
    from tests.test_memory import CASES, long_stream_claim
    inputs = [d for d, _ in CASES.values()] + [long_stream_claim()]
    promise.check(inputs[0], sources=("bytes",))      # warm up imports and caches
    def vm_kb():
        for line in open("/proc/self/status"):
            if line.startswith("VmSize:"):
                return int(line.split()[1])
    limit = (vm_kb() + 256 * 1024) * 1024
    resource.setrlimit(resource.RLIMIT_AS, (limit, limit))
    for data in inputs:
        outs = promise.check(data, sources=("bytes", "mmap", "stream"))
        for o in outs:
            codes = [o.open_error, *o.step_errors.values()]
            assert "LIMIT_RESOURCES" not in codes, o
    print("OK", len(inputs))
""")


@pytest.mark.skipif(not Path("/proc/self/status").exists(), reason="needs /proc")
def test_hostile_claims_under_rlimit_as() -> None:
    r = subprocess.run([sys.executable, "-c", _RLIMIT_SCRIPT.format(repo=str(REPO))],
                       capture_output=True, text=True, timeout=120, cwd=REPO)
    assert r.returncode == 0 and r.stdout.startswith("OK"), r.stdout + r.stderr


# --------------------------------------------------------------------------- mmap shrink
_SHRINK_SCRIPT = textwrap.dedent("""
    import os, sys, warnings
    import numpy as np
    import c3dlazy
    path, what = sys.argv[1], sys.argv[2]
    pts = np.random.default_rng(1).normal(0, 100, (400, 8, 3)).astype(np.float32)
    ana = np.random.default_rng(2).normal(0, 1, (800, 4)).astype(np.float32)
    c3dlazy.write(path, pts, analogs=ana, point_rate=100.0, analog_rate=200.0)
    f = c3dlazy.open(path)                      # memory-mapped
    assert f.frame_count == 400
    chunks = f.iter_chunks(frames=16)
    next(chunks)                                # touch the mapping before it shrinks
    np.asarray(f.points[:4])
    with open(path, "r+b") as fh:
        fh.truncate(600 if what == "header" else f.layout.data_offset + 5 * f.layout.frame_bytes)
    reads = {
        "points": lambda: np.asarray(f.points),
        "points_tail": lambda: f.points[-1],
        "residuals": lambda: np.asarray(f.residuals),
        "camera_masks": lambda: np.asarray(f.camera_masks),
        "analogs": lambda: np.asarray(f.analogs),
        "raw_analogs": lambda: np.asarray(f.raw_analogs),
        "iter_chunks": lambda: list(chunks),
        "iter_chunks_new": lambda: list(f.iter_chunks(frames=64)),
    }
    for name, read in reads.items():
        try:
            read()
        except c3dlazy.TruncatedError:
            continue
        except c3dlazy.C3DError as exc:
            print("C3DError but not TruncatedError", name, exc)
            continue
        raise SystemExit(f"{name}: read past the end of the shrunk file without an error")
    # metadata was copied at open() and stays readable
    for p in f.parameters.values():
        p.value, p.description
    f.close()
    print("OK")
""")


@pytest.mark.parametrize("what", ["header", "data"])
def test_mmap_shrink_gives_c3derror_not_sigbus(tmp_path: Path, what: str) -> None:
    path = tmp_path / "shrink.c3d"
    r = subprocess.run([sys.executable, "-c", _SHRINK_SCRIPT, str(path), what],
                       capture_output=True, text=True, timeout=120, cwd=REPO)
    assert r.returncode != -signal.SIGBUS, "SIGBUS: a shrunk mapping was touched"
    assert r.returncode == 0 and r.stdout.strip().endswith("OK"), r.stdout + r.stderr


def test_pread_backend_follows_a_changing_file(tmp_path: Path) -> None:
    path = tmp_path / "change.c3d"
    pts = np.arange(50 * 2 * 3, dtype=np.float32).reshape(50, 2, 3)
    c3dlazy.write(path, pts, point_rate=50.0)
    full = path.read_bytes()
    with c3dlazy.open(path, backend="pread") as f:
        assert np.array_equal(np.asarray(f.points), pts)
        os.truncate(path, f.layout.data_offset + 3 * f.layout.frame_bytes)
        with pytest.raises(c3dlazy.TruncatedError):
            np.asarray(f.points)
        with pytest.raises(c3dlazy.TruncatedError):
            list(f.iter_chunks(frames=8))
        assert np.array_equal(f.points[:3], pts[:3])     # what still exists is read
        path.write_bytes(full)                           # restored: readable again
        assert np.array_equal(np.asarray(f.points), pts)
