"""PendingBytes: the push parser's buffer of frame bytes not yet handed out.

Checked against a plain ``bytearray`` model under random operations; a chunk handed out
never changes afterwards, whatever is added later; a small input never makes the
buffer reserve a whole chunk.
"""

from __future__ import annotations

import threading
import time

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from c3dlazy.pending import PendingBytes

ops = st.lists(st.one_of(
    st.tuples(st.just("extend"), st.binary(max_size=3000)),
    st.tuples(st.just("take"), st.integers(0, 4000)),
    st.tuples(st.just("truncate"), st.integers(0, 4000)),
    st.tuples(st.just("head"), st.integers(0, 4000)),
), max_size=60)


@settings(max_examples=300, deadline=None)
@given(ops, st.integers(0, 5000))
def test_behaves_as_a_bytearray_and_keeps_what_it_handed_out(steps, reserve):
    p, model = PendingBytes(reserve), bytearray()
    handed: list[tuple[np.ndarray, bytes]] = []
    for op, arg in steps:
        if op == "extend":
            p.extend(arg)
            model += arg
        elif op == "take":
            n = min(arg, len(model))
            out = p.take(n)
            assert out.tobytes() == bytes(model[:n])
            handed.append((out, bytes(model[:n])))
            del model[:n]
        elif op == "truncate":
            p.truncate(arg)
            del model[arg:]
        else:
            assert p.head(arg) == bytes(model[:arg])
        assert len(p) == len(model)
        assert bytes(p.view()) == bytes(model)
    for out, was in handed:          # nothing written over a chunk once handed out
        assert out.tobytes() == was


def test_take_refuses_more_than_held():
    p = PendingBytes()
    p.extend(b"abc")
    try:
        p.take(4)
    except ValueError as exc:
        assert "3 bytes held" in str(exc)
    else:
        raise AssertionError("take(4) of 3 bytes")


def test_a_small_input_reserves_no_chunk():
    p = PendingBytes(reserve=32 << 20)
    p.extend(b"x" * 1000)
    assert p._buf.size < 1 << 20          # not the 32 MiB a chunk would take
    p.extend(b"y" * (40 << 20))           # past the reserve: doubling, bounded by 2x held
    assert p._buf.size <= 2 * len(p) + (64 << 10)


def test_after_a_chunk_each_new_buffer_is_one_chunk():
    """Once a chunk's worth has arrived, a new buffer is sized for a chunk (no doubling
    past it): the feed's steady state, a chunk taken as each one fills."""
    chunk = 4 << 20
    p = PendingBytes(reserve=chunk)
    piece = bytes(range(256)) * 4096     # 1 MiB
    sizes = set()
    for i in range(40):
        p.extend(piece)
        if len(p) >= chunk:
            p.take(chunk)
        if i >= 8:
            sizes.add(p._buf.size)
    assert sizes == {chunk}


def test_the_copy_leaves_the_gil_to_other_threads():
    """A large extend is a numpy copy, which releases the GIL: a thread that needs the
    GIL in short bursts (as an event loop does) keeps running meanwhile."""
    data = np.ones(256 << 20, np.uint8)
    stop = threading.Event()
    ticks = [0]

    def loop():
        while not stop.is_set():
            ticks[0] += 1
            time.sleep(0)

    t = threading.Thread(target=loop)
    t.start()
    try:
        p = PendingBytes()
        t0 = time.perf_counter()
        before = ticks[0]
        p.extend(memoryview(data))
        during = ticks[0] - before
        took = time.perf_counter() - t0
    finally:
        stop.set()
        t.join()
    assert len(p) == data.size
    # a copy holding the GIL gives the other thread at most a switch interval or so
    assert during > 20, (during, took)
