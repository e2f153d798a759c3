"""Decoding on more than one core.

numpy releases the GIL inside its kernels (copies, ufunc loops), so the frame ranges of
one large read decode in parallel threads; each range is one contiguous run of frames
written to its own part of the output. Measured on the 2-core machine of issue 14 (96 MB
Intel float file, points): one thread 27 ms, two threads 16 ms.

The caller's thread always decodes the first range itself and the worker threads only
ever run leaf work (a range decode never hands parts over), so nested or concurrent
reads cannot deadlock. Workers are started before parts are handed to them: where a
thread cannot start (an address-space limit such as ``validate --max-memory``), its
parts run in the calling thread. The workers are forgotten after ``fork`` (a forked
child has none of the parent's threads).

``C3DLAZY_THREADS`` (environment) or :func:`set_decode_threads` sets the number of
threads; 1 decodes in the calling thread only.
"""

from __future__ import annotations

import itertools
import os
import queue
import threading
from collections.abc import Callable, Sequence
from concurrent.futures import Future
from typing import TypeVar

import numpy as np

__all__ = ["MIN_PART_BYTES", "decode_threads", "run_parts", "set_decode_threads", "split"]

T = TypeVar("T")

#: raw bytes a range must hold before a read is split: below, a thread costs more
#: (tens of microseconds to hand over) than the part it would take
MIN_PART_BYTES = 1 << 20
#: more threads than this gain nothing on memory-bound decoding
MAX_THREADS = 4

#: worker threads at most (beyond, parts run in the calling thread)
MAX_WORKERS = 63

_setting: int | None = None
_workers_lock = threading.Lock()


def _usable_cpus() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        return os.cpu_count() or 1


def decode_threads() -> int:
    """Threads one read may use: :func:`set_decode_threads`, else ``C3DLAZY_THREADS``,
    else the usable CPUs (at most 4)."""
    if _setting is not None:
        return _setting
    env = os.environ.get("C3DLAZY_THREADS", "").strip()
    if env.isdigit() and int(env) >= 1:
        return min(int(env), 64)
    return max(1, min(MAX_THREADS, _usable_cpus()))


def set_decode_threads(n: int | None) -> None:
    """Use ``n`` threads per read (1: the calling thread only); ``None`` restores the
    default (``C3DLAZY_THREADS``, else the usable CPUs, at most 4)."""
    global _setting
    if n is not None and (not isinstance(n, int) or isinstance(n, bool) or not 1 <= n <= 64):
        raise ValueError("decode threads must be an int from 1 to 64, or None")
    _setting = n


def split(n: int, bytes_per_item: int, threads: int | None = None, align: int = 1
          ) -> list[tuple[int, int]]:
    """``[0, n)`` cut into at most ``threads`` contiguous ranges of >= MIN_PART_BYTES,
    every cut a multiple of ``align`` (a decoder's block: the blocks, and so everything
    a block reports, are then those of a single-threaded decode)."""
    k = decode_threads() if threads is None else threads
    k = max(1, min(k, (n * max(0, bytes_per_item)) // MIN_PART_BYTES))
    align = max(1, align)
    cuts = sorted({0, n, *(min(n, (n * i // k) // align * align) for i in range(1, k))})
    return list(itertools.pairwise(cuts)) or [(0, n)]


class _Workers:
    """Daemon threads that run handed-over parts. Threads are started before any part is
    handed to them, so a thread that cannot start (an address-space limit, a thread cap)
    only means fewer workers: its parts then run in the calling thread."""

    def __init__(self) -> None:
        self._jobs: queue.SimpleQueue[Callable[[], None]] = queue.SimpleQueue()
        self._threads: list[threading.Thread] = []
        self._lock = threading.Lock()

    def ensure(self, k: int) -> int:
        """Start workers up to ``k``; returns how many there are."""
        with self._lock:
            while len(self._threads) < k:
                t = threading.Thread(target=self._serve, name="c3dlazy-decode", daemon=True)
                try:
                    t.start()
                except RuntimeError:        # "can't start new thread"
                    break
                self._threads.append(t)
            return len(self._threads)

    def hand_over(self, job: Callable[[], None]) -> None:
        self._jobs.put(job)

    def _serve(self) -> None:
        while True:
            self._jobs.get()()


_workers: _Workers | None = None


def _get_workers() -> _Workers:
    global _workers
    with _workers_lock:
        if _workers is None:
            _workers = _Workers()
        return _workers


def _forget_workers() -> None:
    global _workers
    _workers = None


if hasattr(os, "register_at_fork"):
    os.register_at_fork(after_in_child=_forget_workers)


def run_parts(work: Callable[[int, int], T], parts: Sequence[tuple[int, int]]) -> list[T]:
    """``work(lo, hi)`` for every part, the first in this thread; results in part order.

    Every part runs to its end even when another fails; a failure is raised only after
    all have finished, so no thread is still writing into the output when the caller
    sees the error.
    """
    if len(parts) == 1:
        return [work(*parts[0])]
    # numpy's floating-point error handling is per thread: the parts follow the caller's
    err = np.geterr()
    workers = _get_workers()
    handed = parts[1:1 + workers.ensure(min(MAX_WORKERS, len(parts) - 1))]
    futures: list[Future[T]] = []
    for lo, hi in handed:
        fut: Future[T] = Future()

        def job(lo: int = lo, hi: int = hi, fut: Future[T] = fut) -> None:
            try:
                with np.errstate(**err):
                    fut.set_result(work(lo, hi))
            except BaseException as exc:     # handed back to the caller
                fut.set_exception(exc)

        workers.hand_over(job)
        futures.append(fut)
    inline = [parts[0], *parts[1 + len(handed):]]
    results: dict[int, T] = {}
    error: BaseException | None = None
    for i, (lo, hi) in zip([0, *range(1 + len(handed), len(parts))], inline, strict=True):
        try:
            results[i] = work(lo, hi)
        except BaseException as exc:       # re-raised below, after the other parts finish
            error = error or exc
    for i, fut in enumerate(futures, start=1):
        try:
            results[i] = fut.result()
        except BaseException as exc:
            error = error or exc
    if error is not None:
        raise error
    return [results[i] for i in range(len(parts))]
