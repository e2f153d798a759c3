"""Everything a file decodes to, for tests that compare two ways of decoding it (threads,
compiled kernels): values bit for bit, diagnostics in order, verdicts and errors."""

from __future__ import annotations

import random
from collections.abc import Iterator

import numpy as np

import c3dlazy


def everything(source, mode: str) -> tuple:
    """Every decoded array and the diagnostics of one file, or the error it raises."""
    try:
        with c3dlazy.open(source, mode=mode) as f:
            arrays = [np.asarray(getattr(f, name)) for name in
                      ("points", "residuals", "camera_masks", "analogs")]
            window = [f.points[f.frame_count // 3:], f.analogs[:, ::2]]
            chunks = [(c.start, c.points, c.analogs) for c in f.iter_chunks(frames=7)]
            verdict = f.all_points_invalid() if f.point_count else None
            diags = [(d.code, d.severity, d.where, d.message) for d in f.diagnostics]
        return arrays, window, chunks, verdict, diags
    except c3dlazy.C3DError as exc:
        return ("error", exc.code, str(exc))


def assert_same(a, b) -> None:
    """Two results of :func:`everything` are the same, bit for bit (NaN payloads too)."""
    if isinstance(a, tuple) and a and a[0] == "error":
        assert a == b
        return
    arrays_a, window_a, chunks_a, verdict_a, diags_a = a
    arrays_b, window_b, chunks_b, verdict_b, diags_b = b
    for x, y in zip(arrays_a + window_a, arrays_b + window_b, strict=True):
        assert x.dtype == y.dtype and x.shape == y.shape
        assert x.tobytes() == y.tobytes()        # bit for bit, NaN payloads included
    assert len(chunks_a) == len(chunks_b)
    for (s1, p1, a1), (s2, p2, a2) in zip(chunks_a, chunks_b, strict=True):
        assert s1 == s2 and p1.tobytes() == p2.tobytes() and a1.tobytes() == a2.tobytes()
    assert verdict_a == verdict_b
    assert diags_a == diags_b                    # the same reports, in the same order


def open_facts(data: bytes, mode: str) -> tuple:
    """What an open decides (layout, interpretation, every diagnostic with its raw and
    chosen values and offset) and :func:`everything` it decodes to, or its error."""
    try:
        with c3dlazy.open(data, mode=mode) as f:
            opened = (repr(f.layout), repr(f.interpretation),
                      [(d.code, d.severity, d.where, d.message, d.raw, d.chosen, d.offset)
                       for d in f.diagnostics])
    except c3dlazy.C3DError as exc:
        return ("error", exc.code, str(exc))
    return opened, everything(data, mode)


def assert_same_opens(sources: list[tuple[str, bytes, str]], before: list[tuple]) -> None:
    """The :func:`open_facts` of ``(name, data, mode)`` now equal ``before`` (taken
    another way, e.g. before a monkeypatch)."""
    for (name, data, mode), got in zip(sources, before, strict=True):
        ref = open_facts(data, mode)
        if got[0] == "error" or ref[0] == "error":
            assert got == ref, name
            continue
        assert got[0] == ref[0], name
        assert_same(got[1], ref[1])


def mutants(count: int, seed: int) -> Iterator[tuple[bytes, str]]:
    """``count`` mutation chains (1-3 mutations) of the fuzz seeds, with the mode to read
    each in (strict and lenient in turn)."""
    from fuzz import mutate, seeds
    bases = seeds.generated()
    names = sorted(bases)
    rng = random.Random(seed)
    for i in range(count):
        data = bases[names[i % len(names)]]
        for _ in range(rng.randint(1, 3)):
            data, _ = mutate.mutate(data, rng)
        yield data, "strict" if i % 2 else "lenient"
