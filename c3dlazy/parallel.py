"""Decoding on more than one core.

numpy releases the GIL inside its kernels (copies, ufunc loops), so the frame ranges of
one large read decode in parallel threads; each range is one contiguous run of frames
written to its own part of the output. Measured on the 2-core machine of issue 14 (96 MB
Intel float file, points): one thread 27 ms, two threads 16 ms.

The caller's thread always decodes the first range itself and the pool only ever runs
leaf work (a range decode never submits to the pool), so nested or concurrent reads
cannot deadlock. The pool is recreated after ``fork`` (a forked child has none of the
parent's threads).

``C3DLAZY_THREADS`` (environment) or :func:`set_decode_threads` sets the number of
threads; 1 decodes in the calling thread only.
"""

from __future__ import annotations

import itertools
import os
import threading
from collections.abc import Callable, Sequence
from concurrent.futures import Future, ThreadPoolExecutor
from typing import TypeVar

import numpy as np

__all__ = ["MIN_PART_BYTES", "decode_threads", "run_parts", "set_decode_threads", "split"]

T = TypeVar("T")

#: raw bytes a range must hold before a read is split: below, a thread costs more
#: (tens of microseconds to hand over) than the part it would take
MIN_PART_BYTES = 1 << 20
#: more threads than this gain nothing on memory-bound decoding
MAX_THREADS = 4

_setting: int | None = None
_pool: ThreadPoolExecutor | None = None
_pool_lock = threading.Lock()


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


def _get_pool() -> ThreadPoolExecutor:
    global _pool
    with _pool_lock:
        if _pool is None:
            # threads are started on demand, as many as parts wait at once
            _pool = ThreadPoolExecutor(max_workers=63, thread_name_prefix="c3dlazy-decode")
        return _pool


def _forget_pool() -> None:
    global _pool
    _pool = None


if hasattr(os, "register_at_fork"):
    os.register_at_fork(after_in_child=_forget_pool)


def run_parts(work: Callable[[int, int], T], parts: Sequence[tuple[int, int]]) -> list[T]:
    """``work(lo, hi)`` for every part, the first in this thread; results in part order.

    Every part runs to its end even when another fails; the first failure (in part
    order) is raised after all have finished, so no thread is still writing into the
    output when the caller sees the error.
    """
    if len(parts) == 1:
        return [work(*parts[0])]
    # numpy's floating-point error handling is per thread: the parts follow the caller's
    err = np.geterr()

    def in_callers_errstate(lo: int, hi: int) -> T:
        with np.errstate(**err):
            return work(lo, hi)

    pool = _get_pool()
    futures: list[Future[T]] = [pool.submit(in_callers_errstate, lo, hi)
                                for lo, hi in parts[1:]]
    first: list[T] = []
    error: BaseException | None = None
    try:
        first.append(work(*parts[0]))
    except BaseException as exc:       # re-raised below, after the other parts finish
        error = exc
    results: list[T] = first
    for fut in futures:
        try:
            results.append(fut.result())
        except BaseException as exc:
            error = error or exc
    if error is not None:
        raise error
    return results
