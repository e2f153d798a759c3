"""``c3dlazy validate --jobs N --timeout S --max-memory MB``: worker processes, inputs that
exceed their time or memory, every input answered, and many small files."""

from __future__ import annotations

import json
import os
import random
import shutil
import time
from pathlib import Path

import numpy as np
import pytest
from clitools import run
from conftest import CORPUS, requires_corpus

import c3dlazy
from c3dlazy.sample import SAMPLE_PATH

CORPUS_PICK = ["c3d.org/sample_01/Eb015pi.c3d", "c3d.org/sample_02/dec_real.c3d",
               "c3d.org/sample_13/Dance.c3d", "c3d.org/sample_18/bad_parameter_section.c3d",
               "misc/short-copy.c3d", "c3d.org/sample_22/BKINtechnologies.c3d"]


def mutants(src: bytes, count: int, seed: int) -> list[bytes]:
    """Truncations and random byte overwrites of ``src`` (fixed seed)."""
    rng = random.Random(seed)
    out = [src[: len(src) // 2], src[:600], src[:512]]
    while len(out) < count:
        b = bytearray(src)
        for _ in range(rng.randint(1, 16)):
            b[rng.randrange(len(b))] = rng.randrange(256)
        out.append(bytes(b))
    return out


def records(out: str) -> list[dict]:
    return [json.loads(line) for line in out.splitlines()]


@requires_corpus
def test_batch_with_workers_timeout_and_every_file_answered(tmp_path) -> None:
    batch = tmp_path / "batch"
    (batch / "corpus").mkdir(parents=True)
    (batch / "mutants").mkdir()
    for rel in CORPUS_PICK:
        shutil.copy(CORPUS / rel, batch / "corpus" / rel.replace("/", "_"))
    for i, data in enumerate(mutants((CORPUS / CORPUS_PICK[0]).read_bytes(), 20, seed=10)):
        (batch / "mutants" / f"m{i:02d}.c3d").write_bytes(data)
    # the test's slow inputs: FIFOs that no one ever writes, so open() blocks for good; two
    # of them, sorted first, so that both first workers hang and their replacements finish
    never = [batch / "00-never-a.c3d", batch / "00-never-b.c3d"]
    for fifo in never:
        os.mkfifo(fifo)
    expected = sorted(str(p) for p in batch.rglob("*.c3d"))
    assert len(expected) == len(CORPUS_PICK) + 20 + 2

    start = time.monotonic()
    proc = run("validate", "--json", "--jobs", "2", "--timeout", "5", batch, timeout=120)
    elapsed = time.monotonic() - start
    recs = records(proc.out)
    assert proc.returncode == 2
    assert sorted(r["file"] for r in recs) == expected           # each exactly once
    by_file = {r["file"]: r for r in recs}
    for fifo in never:
        rec = by_file[str(fifo)]
        assert rec["verdict"] == "invalid" and rec["error"]["code"] == "WORKER_TIMEOUT"
        assert rec["seconds"] >= 5
    assert elapsed < 60
    # the workers' verdicts are the in-process ones (same files, no workers, no FIFOs)
    for fifo in never:
        fifo.unlink()
    alone = {r["file"]: r for r in records(run("validate", "--json", batch).out)}
    for name, rec in alone.items():
        assert by_file[name]["verdict"] == rec["verdict"], name
        assert by_file[name]["error"] == rec["error"], name
        assert by_file[name]["frames_read"] == rec["frames_read"], name


def test_worker_out_of_memory_is_invalid_and_the_batch_goes_on(tmp_path) -> None:
    big = tmp_path / "big.c3d"
    frames = 40_000                                # 40k frames x 1 KiB
    t = np.arange(frames, dtype=np.float32)[:, None, None]
    c3dlazy.write(big, np.broadcast_to(t, (frames, 64, 3)), point_rate=100.0)
    proc = run("validate", "--json", "--jobs", "1", "--max-memory", "6", big, SAMPLE_PATH)
    recs = {Path(r["file"]).name: r for r in records(proc.out)}
    assert proc.returncode == 2
    assert recs["big.c3d"]["error"]["code"] == "WORKER_MEMORY"
    assert recs["sample.c3d"]["verdict"] == "valid"       # answered after the failure
    roomy = run("validate", "--json", "--jobs", "1", "--max-memory", "512", big)
    assert records(roomy.out)[0]["verdict"] == "valid"     # the limit, not the file


def test_standard_input_in_a_worker() -> None:
    data = SAMPLE_PATH.read_bytes()
    proc = run("validate", "--json", "--jobs", "2", "--timeout", "30", "-", SAMPLE_PATH,
               input=data)
    recs = {r["file"]: r for r in records(proc.out)}
    assert proc.returncode == 0
    assert recs["-"]["frames_read"] == 200 and recs["-"]["verdict"] == "valid"


@pytest.mark.parametrize("jobs", [None, "2"])
def test_many_small_files(tmp_path, jobs) -> None:
    """Ten thousand hard links of a small file: all answered, at a practical rate."""
    for i in range(10_000):
        os.link(SAMPLE_PATH, tmp_path / f"f{i:05d}.c3d")
    args = ("--jobs", jobs) if jobs else ()
    start = time.monotonic()
    proc = run("validate", "--json", *args, tmp_path, timeout=600)
    rate = 10_000 / (time.monotonic() - start)
    recs = records(proc.out)
    assert proc.returncode == 0 and len(recs) == 10_000
    assert len({r["file"] for r in recs}) == 10_000
    print(f"\n10,000 files, jobs={jobs or 'in-process'}: {rate:,.0f} files/s")
    assert rate > 100              # minutes at worst on a loaded 2-core machine, not hours
