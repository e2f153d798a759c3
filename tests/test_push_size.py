"""``PushReader(size=N)``: an input whose total size is known before its end (an HTTP
Content-Length) is read as the file of that size would be (C3D-FORMAT.md 1.4, 5.6, 5.7,
6.3: the size settles header/parameter conflicts), with the checks that need the final
block (block padding, trailing bytes) run when the input ends."""

from __future__ import annotations

import json
import random
import re

import numpy as np
import pytest
from conftest import corpus_files, corpus_id, requires_corpus
from test_block_padding import _file

import c3dlazy
from c3dlazy import verdict


def pushed_record(data: bytes, mode: str, *, size: int | None, seed: int = 0) -> dict:
    """The validation record of ``data`` fed in random pieces (1 byte .. 64 KiB)."""
    rng = random.Random(seed)
    r = c3dlazy.PushReader(mode=mode, size=size)
    frames, error = 0, None
    try:
        i = 0
        while i < len(data):
            n = rng.choice([1, 7, 512, 4096, 65536])
            for ch in r.feed(data[i:i + n]):
                frames = ch.stop
            i += n
        for ch in r.close():
            frames = ch.stop
    except c3dlazy.C3DError as exc:
        error = verdict.refusal_record(exc)
    return verdict.validation_record("x", mode, r if r.ready else None, frames, error, 0.0)


def comparable(rec: dict) -> dict:
    """Without file/seconds; diagnostics as a multiset (a pushed input reports the end of
    the input after the analog calibration's diagnostics, a file before them)."""
    out = {k: v for k, v in rec.items() if k not in ("file", "seconds")}
    out["diagnostics"] = sorted(json.dumps(d, sort_keys=True) for d in out["diagnostics"])
    return out


@requires_corpus
@pytest.mark.parametrize("mode", ["lenient", "strict"])
def test_every_corpus_file_with_its_size_gives_the_record_of_the_file(mode: str) -> None:
    mismatched = []
    for p in corpus_files():
        data = p.read_bytes()
        want = comparable(verdict.validate(str(p), mode=mode))
        got = comparable(pushed_record(data, mode, size=len(data), seed=len(data)))
        if got != want:
            mismatched.append(corpus_id(p))
    assert mismatched == []


@requires_corpus
def test_without_the_size_the_files_settled_by_it_read_as_streams() -> None:
    """The size hint is what makes the difference: without it these files answer as a
    stream of unknown size does (the reason the service passes its Content-Length)."""
    differ = []
    for rel in ("c3d.org/sample_13/Dance.c3d", "misc/short-copy.c3d"):
        p = next((q for q in corpus_files() if corpus_id(q) == rel), None)
        if p is None:
            pytest.skip(f"{rel} not in the corpus")
        data = p.read_bytes()
        want = comparable(verdict.validate(str(p), mode="lenient"))
        if comparable(pushed_record(data, "lenient", size=None)) != want:
            differ.append(rel)
        assert comparable(pushed_record(data, "lenient", size=len(data))) == want
    assert differ == ["c3d.org/sample_13/Dance.c3d", "misc/short-copy.c3d"]


@pytest.mark.parametrize("n, fb", [(65535, 32), (65536, 8), (70000, 600)])
def test_padding_of_a_count_from_the_size_is_settled_at_the_end(n: int, fb: int) -> None:
    """ezc3d's saturated encoding (POINT:FRAMES = -1, header 1..65535): the count comes from
    the size, and the zero frames of the final block are padding, not frames; the
    diagnostics are the file's, messages included."""
    raw = _file(n, fb)
    with c3dlazy.open(raw, mode="lenient") as f:
        assert f.frame_count == n
        assert sum(len(c) for c in f.iter_chunks(frames=4096)) == n
        file_diags = sorted((d.code, d.severity, d.message, repr(d.raw), repr(d.chosen))
                            for d in f.diagnostics)
    r = c3dlazy.PushReader(mode="lenient", size=len(raw), chunk_frames=4096)
    chunks = []
    for i in range(0, len(raw), 50_000):
        chunks += r.feed(raw[i:i + 50_000])
    chunks += r.close()
    assert sum(len(c) for c in chunks) == n == r.frame_count
    # the count's report states the count the end settles, as the file's does
    assert sorted((d.code, d.severity, d.message, repr(d.raw), repr(d.chosen))
                  for d in r.diagnostics) == file_diags
    codes = [d.code for d in r.diagnostics]
    assert ("BLOCK_PADDING" in codes) == (fb <= 512)   # a 600-byte frame cannot be padding
    assert "TRUNCATED" not in codes


def test_more_bytes_than_the_size_are_refused() -> None:
    raw = _file(100, 16, frames_param=100, last=100)
    r = c3dlazy.PushReader(size=len(raw) - 1)
    with pytest.raises(c3dlazy.C3DError) as e:
        r.feed(raw)
    assert e.value.code == "SIZE_MISMATCH"
    with pytest.raises(c3dlazy.C3DError):
        r.close()


@pytest.mark.parametrize("mode", ["lenient", "strict"])
def test_fewer_bytes_than_the_size_are_a_truncation(mode: str) -> None:
    raw = _file(2000, 16, frames_param=2000, last=2000)
    cut = raw[: len(raw) - 5000]
    r = c3dlazy.PushReader(mode=mode, size=len(raw))
    got = list(r.feed(cut))
    if mode == "strict":
        with pytest.raises(c3dlazy.TruncatedError):
            r.close()
        return
    got += r.close()
    codes = [d.code for d in r.diagnostics]
    assert "SIZE_MISMATCH" in codes and "TRUNCATED" in codes
    assert sum(len(c) for c in got) == r.frame_count < 2000


def test_size_must_be_a_non_negative_int() -> None:
    for bad in (-1, 1.5, True, "10"):
        with pytest.raises(ValueError):
            c3dlazy.PushReader(size=bad)  # type: ignore[arg-type]


@pytest.mark.parametrize("case", ["plain", "bytes after", "non-zero padding", "cut"])
@pytest.mark.parametrize("mode", ["lenient", "strict"])
def test_rotation_section_after_the_frames_gives_the_record_of_the_file(
        tmp_path, case: str, mode: str) -> None:
    """With its size, a pushed input whose rotation section follows the frames reports
    its end (trailing bytes, padding) as the file does."""
    from test_rotations import rotation_case
    data, raws = rotation_case(tmp_path, case)
    path = tmp_path / f"{case}.c3d"
    path.write_bytes(data)
    want = comparable(verdict.validate(str(path), mode=mode))
    assert comparable(pushed_record(data, mode, size=len(data), seed=len(data))) == want
    # a record's diagnostic has no raw value: its message leads with the byte count
    trailing = [json.loads(d)["message"] for d in want["diagnostics"]
                if json.loads(d)["code"] == "TRAILING_BYTES"]
    assert [int(re.search(r"\d+", m).group()) for m in trailing] == raws, trailing


def _without_messages(rec: dict) -> dict:
    """A record whose diagnostics are compared by code, severity and field only (not by
    message or byte offset: a truncated count's TRUNCATED names the claimed end there)."""
    out = comparable(rec)
    out["diagnostics"] = sorted(
        json.dumps({k: v for k, v in json.loads(d).items() if k not in ("message", "offset")})
        for d in out["diagnostics"])
    out["error"] = out["error"] and out["error"]["code"]
    return out


@pytest.mark.parametrize("how", ["saturated", "truncated", "none stated"])
@pytest.mark.parametrize("mode", ["lenient", "strict"])
def test_rotation_section_ends_a_count_from_the_size(tmp_path, how: str, mode: str) -> None:
    """With its size, a pushed input whose count comes from the size ends its frames at
    the rotation section as the file does: the same count, frames and diagnostics, their
    messages included (the count's report waits for the end of the input). Not the
    messages (nor the TRUNCATED offset) of a truncated count: its TRUNCATED report (an
    error strict mode raises at once) and FRAMES_EXCEEDS_FILE are written before the
    section's bytes arrive."""
    from test_rotations import LONG_F, _long_capture, count_from_size_case
    data, _ = count_from_size_case(tmp_path, how)
    path = tmp_path / f"{how}.c3d"
    path.write_bytes(data)
    want = verdict.validate(str(path), mode=mode)
    got = pushed_record(data, mode, size=len(data), seed=len(data))
    assert _without_messages(got) == _without_messages(want)
    if how != "truncated":
        assert comparable(got) == comparable(want)
    if mode == "strict" and how == "truncated":
        assert want["error"]["code"] == "TRUNCATED"
        return
    assert got["frames"] == got["frames_read"] == LONG_F
    r = c3dlazy.PushReader(mode=mode, size=len(data), chunk_frames=700)
    chunks = [*r.feed(data[:len(data) // 2]), *r.feed(data[len(data) // 2:]), *r.close()]
    points = np.concatenate([c.points for c in chunks])
    np.testing.assert_array_equal(points, _long_capture()[1].astype(np.float32))
