"""Decoding in parallel threads (c3dlazy.parallel) gives exactly what one thread gives.

Values, residuals, camera masks, analogs, the diagnostics (and their order) and the
all-points-invalid verdict are compared between one thread and a forced split into many
small parts, on every corpus file and on the saved fuzz regressions.
"""

from __future__ import annotations

import multiprocessing
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from conftest import CORPUS, corpus_files, corpus_id
from decodecheck import assert_same, everything, mutants

import c3dlazy
from c3dlazy import decode, parallel

REGRESSIONS = sorted((Path(__file__).resolve().parent.parent / "fuzz" / "regressions").glob("*"))


@pytest.fixture
def threads(monkeypatch):
    """Set the thread count for one test. Parts and blocks are made tiny (4 KiB decode
    blocks, no minimum part) so that every read of every file splits."""
    monkeypatch.setattr(decode.PointDecoder, "BLOCK_BYTES", 4096)
    monkeypatch.setattr(decode, "ANALOG_BLOCK_BYTES", 4096)
    monkeypatch.setattr(parallel, "MIN_PART_BYTES", 1)

    def use(n: int) -> None:
        parallel.set_decode_threads(n)

    yield use
    parallel.set_decode_threads(None)


@pytest.mark.skipif(not CORPUS.is_dir(), reason=f"corpus not found at {CORPUS}")
@pytest.mark.parametrize("path", corpus_files(), ids=corpus_id)
def test_corpus_files_decode_the_same_in_many_threads(path, threads):
    threads(1)
    one = everything(path, "lenient")
    threads(5)
    many = everything(path, "lenient")
    assert_same(one, many)


@pytest.mark.parametrize("path", REGRESSIONS, ids=lambda p: p.name)
@pytest.mark.parametrize("mode", ["strict", "lenient"])
def test_hostile_inputs_decode_the_same_in_many_threads(path, mode, threads):
    data = path.read_bytes()
    threads(1)
    one = everything(data, mode)
    threads(3)
    many = everything(data, mode)
    assert_same(one, many)


def test_a_large_read_is_split_by_default():
    parallel.set_decode_threads(None)
    parts = parallel.split(30000, 2560, threads=2)
    assert parts == [(0, 15000), (15000, 30000)]
    # a part holds at least MIN_PART_BYTES: small reads stay in the calling thread
    assert parallel.split(100, 2560, threads=2) == [(0, 100)]
    assert parallel.split(0, 2560, threads=4) == [(0, 0)]


def test_parts_run_in_other_threads_and_in_order():
    parallel.set_decode_threads(4)
    try:
        seen: list[tuple[int, int, str]] = []

        def work(lo: int, hi: int) -> int:
            seen.append((lo, hi, threading.current_thread().name))
            threading.Event().wait(0.05)     # the workers claim their parts meanwhile
            return lo

        parts = [(0, 1), (1, 2), (2, 3), (3, 4)]
        assert parallel.run_parts(work, parts) == [0, 1, 2, 3]
        names = {name for _lo, _hi, name in seen}
        assert threading.current_thread().name in names
        assert any(name.startswith("c3dlazy-decode") for name in names)
    finally:
        parallel.set_decode_threads(None)


def test_a_busy_pool_never_makes_a_read_wait(threads):
    """Workers are shared by every reader: a part no worker has started is run by the
    caller itself once it is done with its own."""
    threads(3)
    workers = parallel._get_workers()
    busy = workers.ensure(2)                 # the workers run_parts will find
    release = threading.Event()
    started = threading.Semaphore(0)

    def block() -> None:
        started.release()
        release.wait(30)

    for _ in range(busy):                    # every worker busy until released
        workers.hand_over(block)
    for _ in range(busy):
        assert started.acquire(timeout=10)
    try:
        names: list[str] = []

        def work(lo: int, hi: int) -> int:
            names.append(threading.current_thread().name)
            return lo * 10

        t0 = time.monotonic()
        assert parallel.run_parts(work, [(0, 1), (1, 2), (2, 3)]) == [0, 10, 20]
        assert time.monotonic() - t0 < 5
        assert set(names) == {threading.current_thread().name}
    finally:
        release.set()


def test_a_failing_part_raises_after_every_part_finished():
    finished: list[int] = []

    def work(lo: int, hi: int) -> int:
        if lo == 1:
            raise ValueError("part 1")
        threading.Event().wait(0.05)
        finished.append(lo)
        return lo

    with pytest.raises(ValueError, match="part 1"):
        parallel.run_parts(work, [(0, 1), (1, 2), (2, 3)])
    assert sorted(finished) == [0, 2]


def test_reads_decode_in_the_calling_thread_when_no_thread_can_start(monkeypatch, tmp_path,
                                                                     threads):
    """An address-space limit (``validate --max-memory``) can make thread starts fail:
    the parts then run in the calling thread, with the same result."""
    path = tmp_path / "f.c3d"
    rng = np.random.default_rng(1)
    pts = rng.uniform(-100, 100, (3000, 6, 3)).astype(np.float32)
    pts[rng.random((3000, 6)) < 0.1] = np.nan
    c3dlazy.write(path, points=pts, point_rate=100.0)
    threads(1)
    expected = everything(path, "strict")
    monkeypatch.setattr(parallel, "_workers", None)       # no worker started yet

    def refuse(self):
        raise RuntimeError("can't start new thread")

    monkeypatch.setattr(threading.Thread, "start", refuse)
    threads(4)
    assert_same(expected, everything(path, "strict"))
    np.testing.assert_array_equal(np.asarray(c3dlazy.open(path).points), pts)


def test_parts_follow_the_callers_floating_point_error_state():
    def work(lo: int, hi: int) -> None:
        np.float32(1e30) * np.float32(1e30)   # overflow

    with np.errstate(over="raise"), pytest.raises(FloatingPointError):
        parallel.run_parts(work, [(0, 1), (1, 2)])
    with np.errstate(over="ignore"):
        parallel.run_parts(work, [(0, 1), (1, 2)])


def _decode_in_child(path: str, queue) -> None:
    with c3dlazy.open(path) as f:
        queue.put(float(np.nansum(np.asarray(f.points))))


@pytest.mark.skipif("fork" not in multiprocessing.get_all_start_methods(),
                    reason="no fork on this platform")
def test_a_forked_child_decodes_in_parallel_too(tmp_path, threads):
    """The pool of the parent has no threads in a forked child: a new one is made."""
    threads(2)
    path = tmp_path / "f.c3d"
    rng = np.random.default_rng(0)
    pts = rng.uniform(-100, 100, (2000, 8, 3)).astype(np.float32)
    c3dlazy.write(path, points=pts, point_rate=100.0)
    with c3dlazy.open(path) as f:
        expected = float(np.nansum(np.asarray(f.points)))    # the parent's pool is busy now
    ctx = multiprocessing.get_context("fork")
    queue = ctx.Queue()
    child = ctx.Process(target=_decode_in_child, args=(str(path), queue))
    child.start()
    child.join(timeout=60)
    assert child.exitcode == 0, "the forked child hung or failed"
    assert queue.get(timeout=5) == expected


def test_thread_setting_is_checked(monkeypatch):
    for bad in (0, -1, 65, 1.5, True, "2"):
        with pytest.raises(ValueError):
            parallel.set_decode_threads(bad)     # type: ignore[arg-type]
    monkeypatch.setenv("C3DLAZY_THREADS", "3")
    assert parallel.decode_threads() == 3
    monkeypatch.setenv("C3DLAZY_THREADS", "1")
    assert parallel.decode_threads() == 1
    monkeypatch.setenv("C3DLAZY_THREADS", "lots")
    assert 1 <= parallel.decode_threads() <= parallel.MAX_THREADS
    parallel.set_decode_threads(2)
    assert parallel.decode_threads() == 2       # the call wins over the environment
    parallel.set_decode_threads(None)


def test_mutants_decode_the_same_in_many_threads(threads):
    """300 mutation chains of the fuzz seeds (both modes): a split decode equals one thread,
    values, diagnostics, verdict and error alike."""
    with_points = 0
    for data, mode in mutants(300, seed=14):
        threads(1)
        one = everything(data, mode)
        threads(4)
        assert_same(one, everything(data, mode))
        with_points += one[0] != "error" and one[0][0].size > 0
    assert with_points >= 100, with_points       # most mutants still decode frames
