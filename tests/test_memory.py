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


# --------------------------------------------------------------------------- issue 9 item 1
def _amplification():
    import importlib.util
    spec = importlib.util.spec_from_file_location("amplification",
                                                  REPO / "benchmarks" / "amplification.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture(scope="module")
def issue_example(tmp_path_factory):
    amp = _amplification()
    data = amp.build_input()
    path = tmp_path_factory.mktemp("amp") / "claim.c3d"
    path.write_bytes(data)
    return amp, data, str(path)


def test_issue_example_is_the_reported_input(issue_example) -> None:
    """~295 KB, ANALOG:USED 65535 channels, 17 samples per frame, 574 frames declared:
    a frame would be 4.5 MB, so not one frame is present."""
    _, data, _ = issue_example
    assert 290_000 <= len(data) <= 300_000
    with c3dlazy.open(data, mode="lenient") as f:
        assert (f.analog_channel_count, f.analog_samples_per_frame) == (65535, 17)
        assert f.layout.declared_frame_count == 574 and f.frame_count == 0
        assert f.layout.frame_bytes == 65535 * 17 * 4            # float storage
    with c3dlazy.open(promise.NonSeekable(data), mode="lenient") as f:
        assert f.frame_count == 574            # a stream cannot check the claim


@pytest.mark.parametrize("backend", ["bytes", "mmap", "pread", "fileobj", "pipe", "push"])
def test_issue_example_memory_per_backend(issue_example, backend: str) -> None:
    """Issue 9 item 1: ``iter_chunks(frames=512)`` (the PushReader: 64 KiB feeds) in a fresh
    process; peak traced allocation and RSS growth <= 64 MiB + 4 x input. Before the fix
    the pipe peaked at ~1 GB (read_forward allocated 240 declared 4.5 MB frames)."""
    amp, data, path = issue_example
    row = amp.run(REPO, backend, path)
    bound = 64 * MB + 4 * len(data)
    assert "tracemalloc_peak_mb" in row, row
    assert row["frames"] == 0 and row["error"] is None
    assert row["tracemalloc_peak_mb"] * MB <= bound, row
    assert row["rss_growth_mb"] * MB <= bound, row
    assert row["seconds"] < 2.0, row


def test_issue_example_keeps_the_promise_on_every_source(issue_example) -> None:
    _, data, _ = issue_example
    warnings.simplefilter("ignore")
    outcomes = promise.check(data, sources=promise.SOURCES, memory=True)
    assert {o.source for o in outcomes} == set(promise.SOURCES)
    for o in outcomes:
        assert o.peak_bytes <= promise.MEM_BUDGET + 4 * len(data), o


def test_frame_larger_than_the_chunk_budget_is_read_one_at_a_time() -> None:
    """Chunks are sized in bytes: frames of 64 KiB with a 100 KB budget come one per chunk,
    and a stream never holds more than about one chunk (not the declared frames)."""
    P, F = 4096, 40                         # 4096 int16 points: 32 KiB a frame
    recs = (group("POINT", 1) + param("USED", 1, 2, (), i16(P))
            + param("FRAMES", 1, 2, (), i16(F)) + param("SCALE", 1, 4, (), real(1.0))
            + param("RATE", 1, 4, (), real(100.0)))
    frame = np.arange(4 * P, dtype="<i2")
    frame[3::4] = 0
    data = raw_c3d(recs, points=P, last=F, scale=1.0, data=frame.tobytes() * F)
    lim = c3dlazy.Limits(max_chunk_bytes=100_000)
    for src in (data, promise.NonSeekable(data, piece=5000)):
        with c3dlazy.open(src, mode="strict", limits=lim) as f:
            bounds = [(c.start, c.stop) for c in f.iter_chunks(frames=512)]
        assert bounds == [(i, i + 3) for i in range(0, 39, 3)] + [(39, 40)]
    r = c3dlazy.PushReader(mode="strict", limits=lim, chunk_frames=512)
    sizes = [len(c) for piece in range(0, len(data), 7000)
             for c in r.feed(data[piece:piece + 7000])] + [len(c) for c in r.close()]
    assert sizes == [3] * 13 + [1]


def test_stream_times_of_a_claimed_count_are_bounded() -> None:
    """A stream's frame count is a claim until the frames arrive: times and frame numbers of
    it are capped by a fixed budget plus the frame bytes received (before: the 1 GiB read
    cap, so 32767 declared frames x 2000 analog samples allocated 524 MB)."""
    recs = (group("POINT", 1) + param("USED", 1, 2, (), i16(0))
            + param("FRAMES", 1, 2, (), i16(32767)) + param("SCALE", 1, 4, (), real(-1.0))
            + param("RATE", 1, 4, (), real(10.0))
            + group("ANALOG", 2) + param("USED", 2, 2, (), i16(1))
            + param("RATE", 2, 4, (), real(20000.0)))
    data = raw_c3d(recs, points=0, analog=2000, samples=2000, last=32767,
                   data=bytes(200_000))           # past the parameter window
    warnings.simplefilter("ignore")
    tracemalloc.start()
    try:
        with c3dlazy.open(promise.NonSeekable(data), mode="lenient") as f:
            assert f.frame_count == 32767 and f.analog_samples_per_frame == 2000
            with pytest.raises(c3dlazy.LimitExceededError):
                f.analog_times[:]
            assert f.point_times[:].shape == (32767,)       # 256 KB: within the budget
            frames = sum(len(c) for c in f.iter_chunks())
            assert frames == 200_000 // 8000 and f.frame_count == frames   # the frames held
            assert f.analog_times[:].shape == (frames * 2000,)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert peak < 64 * MB, peak / MB


_OPS = ("header_word", "record_field", "param_byte", "processor", "bitflip", "data",
        "truncate", "insert", "duplicate_record")


def test_mutants_keep_the_allocation_bound_on_every_source() -> None:
    """Promise 3 as a property: mutation chains of generated files, every source (bytes,
    mmap, pread, stream, push) in both modes, with the 255-block and a 6-block parameter
    window (a stream of unknown size): peak traced allocation <= 64 MiB + 4 x input."""
    from hypothesis import HealthCheck, given, settings
    from hypothesis import strategies as st

    from fuzz import mutate, seeds
    bases = seeds.generated()
    small = c3dlazy.Limits(max_parameter_blocks=6)

    @settings(max_examples=25, deadline=None, derandomize=True,
              suppress_health_check=list(HealthCheck))
    @given(st.sampled_from(sorted(bases)), st.lists(st.sampled_from(_OPS), min_size=1,
                                                    max_size=3),
           st.integers(0, 2 ** 32 - 1), st.booleans())
    def prop(base: str, ops: list[str], seed: int, small_window: bool) -> None:
        import random
        rng = random.Random(seed)
        data = bases[base]
        for op in ops:
            data, _ = mutate.mutate(data, rng, op=op)
        outcomes = promise.check(data, sources=promise.SOURCES, memory=True,
                                 limits=small if small_window else None)
        for o in outcomes:
            assert o.peak_bytes <= promise.MEM_BUDGET + 4 * len(data)

    warnings.simplefilter("ignore")
    prop()
