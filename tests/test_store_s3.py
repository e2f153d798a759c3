"""The store with its objects on S3 (issue 24, "past one machine"): ``moto[server]`` as a
process on 127.0.0.1, the index in SQLite or in a throwaway PostgreSQL cluster.

Shown here: put/get/open/find/delete/check on ``s3://bucket/prefix`` (objects at
``prefix/objects/ab/cd/<hex>``, ``open`` lazy by ranges); a body past one part goes up as a
multipart upload with memory bounded by a part; the conditional put makes a concurrent
duplicate harmless (one object, one row; created once); a process killed between the
object's PUT and the row's commit (or in the middle of a multipart upload) leaves no
visible capture, and ``check(repair=True)`` sweeps what it left; ``c3dlazy store check``
on the URL. The service over S3 is in tests/test_store_s3_service.py.
"""

from __future__ import annotations

import hashlib
import itertools
import os
import signal
import subprocess
import sys
import textwrap
import threading
import tracemalloc

import numpy as np
import pytest

pytest.importorskip("moto")
s3fs = pytest.importorskip("s3fs")

from s3kit import MotoServer  # noqa: E402
from serverkit import REPO  # noqa: E402
from storekit import make_capture  # noqa: E402

import c3dlazy  # noqa: E402
from c3dlazy.store import FsspecObjects, Store  # noqa: E402
from c3dlazy.store.fsobjects import MIN_PART_BYTES  # noqa: E402

MiB = 1 << 20
_BUCKETS = itertools.count(1)


@pytest.fixture(scope="module")
def moto():
    server = MotoServer()
    yield server
    server.stop()


@pytest.fixture
def s3(moto):
    """(storage options, an s3fs filesystem, ``s3://<new bucket>/pre``)."""
    options = moto.options()
    fs = s3fs.S3FileSystem(skip_instance_cache=True, use_listings_cache=False, **options)
    bucket = f"store-{os.getpid()}-{next(_BUCKETS)}"
    fs.call_s3("create_bucket", Bucket=bucket)
    return options, fs, f"s3://{bucket}/pre"


@pytest.fixture(params=["sqlite", "postgresql"])
def database(request, tmp_path):
    """The index: a SQLite file here, or a new database of the throwaway PostgreSQL
    cluster (skips, saying why, where PostgreSQL cannot run)."""
    if request.param == "sqlite":
        return str(tmp_path / "index.sqlite3")
    return request.getfixturevalue("postgres_cluster").database()


def key_path(url: str, cid: str) -> str:
    hexd = cid.removeprefix("sha256:")
    return f"{url.removeprefix('s3://')}/objects/{hexd[:2]}/{hexd[2:4]}/{hexd}"


def objects_under(fs, url: str) -> list[str]:
    return sorted(fs.find(url.removeprefix("s3://") + "/objects"))


def spooled(spool) -> list[str]:
    return sorted(str(p) for p in spool.rglob("*") if p.is_file() and p.name != ".lock")


def test_put_get_open_find_delete_check(s3, database, tmp_path):
    options, fs, url = s3
    data = make_capture(["HEEL", "TOE"], frames=20_000, analog_labels=("F1", "F2"), seed=1)
    local = tmp_path / "capture.c3d"
    local.write_bytes(data)
    spool = tmp_path / "spool"
    with Store(url, database, storage_options=options, spool=spool) as store:
        put = store.put(data, name="walk.c3d")
        assert put.created and put.id == "sha256:" + hashlib.sha256(data).hexdigest()
        assert objects_under(fs, url) == [key_path(url, put.id)]
        assert fs.cat_file(key_path(url, put.id)) == data
        assert spooled(spool) == []                     # the spool did its work
        assert store.put(data, name="again.c3d").created is False
        assert store.get(put.id)["size"] == len(data)
        assert store.get("sha256:" + "0" * 64) is None
        assert [c["id"] for c in store.find(label="TOE").captures] == [put.id]
        assert store.find(label="NOSE").captures == []
        with store.open(put.id) as f, c3dlazy.open(local) as ref:
            src = f._source
            assert f.frame_count == 20_000 and src.requests == 1    # one ranged GET opens it
            np.testing.assert_array_equal(f.points[5000:5100], ref.points[5000:5100])
            np.testing.assert_array_equal(f.analogs[20000:20400], ref.analogs[20000:20400])
            assert src.bytes_fetched < len(data) / 4                # lazy: no full download
        assert store.check().lines()[-1].endswith(": clean")
    with Store(url, database, storage_options=options, spool=spool) as again:
        assert again.get(put.id)["name"] == "walk.c3d"            # a new store sees it
        assert again.delete(put.id) is True
        assert again.get(put.id) is None and objects_under(fs, url) == []
        assert again.delete(put.id) is False
        report = again.check()
        assert report.clean and report.captures == report.objects == 0


def test_a_store_on_a_url_needs_a_database(s3):
    options, _, url = s3
    with pytest.raises(ValueError, match="database"):
        Store(url, storage_options=options)


def test_a_body_past_one_part_is_a_multipart_upload_in_bounded_memory(s3, tmp_path):
    options, fs, url = s3
    data = make_capture([f"M{i}" for i in range(8)], frames=150_000, seed=2)   # ~19 MB
    assert len(data) > 3 * MIN_PART_BYTES
    objects = FsspecObjects(url, options, spool=tmp_path / "spool", part_bytes=MIN_PART_BYTES)
    with Store(url, str(tmp_path / "i.sqlite3"), objects=objects) as store:
        tracemalloc.start()
        try:
            with open_bytes(tmp_path, data) as fh:
                put = store.put(fh)
            peak = tracemalloc.get_traced_memory()[1]
        finally:
            tracemalloc.stop()
        # a part and the client's copy of it; never the whole body (19 MB)
        assert peak < 3 * MIN_PART_BYTES < len(data), f"peak {peak} bytes, {len(data)} sent"
        info = fs.info(key_path(url, put.id))
        assert info["size"] == len(data)
        parts = -(-len(data) // MIN_PART_BYTES)
        assert info["ETag"].strip('"').endswith(f"-{parts}")      # a multipart upload's ETag
        assert hashlib.sha256(fs.cat_file(key_path(url, put.id))).hexdigest() == put.id[7:]
        assert store.check().clean


def open_bytes(tmp_path, data: bytes):
    path = tmp_path / "upload.c3d"
    path.write_bytes(data)
    return open(path, "rb")


def _conflict(method: str) -> OSError:
    """What s3fs raises for S3's 409 ``ConditionalRequestConflict`` on ``method``."""
    from botocore.exceptions import ClientError
    from s3fs.errors import translate_boto_error
    return translate_boto_error(ClientError(
        {"Error": {"Code": "ConditionalRequestConflict",
                   "Message": "A conflicting conditional operation is currently in progress "
                              "against this resource. Try again."},
         "ResponseMetadata": {"HTTPStatusCode": 409}}, method))


@pytest.mark.parametrize("size", ["one PUT", "multipart"])
def test_a_conditional_write_answered_409_is_tried_again(s3, tmp_path, monkeypatch, size):
    """S3 answers 409 to a conditional write while another one of the same key is in
    progress ("try again"): the write is sent again (here after two 409s) and the object
    stored once; a conflict that never ends is an error, nothing stored."""
    import c3dlazy.store.fsobjects as fsobjects
    monkeypatch.setattr(fsobjects, "CONFLICT_PAUSE_S", 0.001)
    options, fs, url = s3
    labels = [f"M{i}" for i in range(8)]
    frames = 150_000 if size == "multipart" else 500            # ~19 MB: 4 parts
    data = make_capture(labels, frames=frames, seed=40)
    final = "complete_multipart_upload" if size == "multipart" else "put_object"
    objects = FsspecObjects(url, options, spool=tmp_path / "spool", part_bytes=MIN_PART_BYTES)
    real = objects.fs.call_s3
    refusals = {"left": 2, "seen": 0}

    def call_s3(method, *args, **kwargs):
        if method == final and refusals["left"]:
            refusals["left"] -= 1
            refusals["seen"] += 1
            raise _conflict(method)
        return real(method, *args, **kwargs)

    monkeypatch.setattr(objects.fs, "call_s3", call_s3)
    with Store(url, str(tmp_path / "i.sqlite3"), objects=objects) as store:
        put = store.put(data)
        assert put.created and refusals["seen"] == 2
        assert hashlib.sha256(fs.cat_file(key_path(url, put.id))).hexdigest() == put.id[7:]
        assert store.check().clean

        refusals["left"] = fsobjects.CONFLICT_TRIES        # never ends
        other = make_capture(labels, frames=frames, seed=41)
        with pytest.raises(OSError):
            store.put(other)
        assert [c["id"] for c in store.find().captures] == [put.id]
        assert store.check().clean


@pytest.mark.parametrize("size", ["one PUT", "multipart"])
def test_the_conditional_put_makes_a_concurrent_duplicate_harmless(s3, tmp_path, size):
    """Two writers that hold no common lock place the same key, both uploads in flight at
    once (every part sent); their final writes reach the store one after the other (moto
    checks the condition and writes in two steps, so two final writes at the same instant
    could both pass there; S3 itself decides them atomically). The second is refused
    (412): it answers False, its multipart upload is aborted, the object is written once."""
    options, fs, url = s3
    frames = 150_000 if size == "multipart" else 2000
    final = "complete_multipart_upload" if size == "multipart" else "put_object"
    data = make_capture([f"M{i}" for i in range(8)], frames=frames, seed=3)
    key = hashlib.sha256(data).hexdigest()
    writers = [FsspecObjects(url, {**options, "skip_instance_cache": True},   # own clients
                             spool=tmp_path / "spool", part_bytes=MIN_PART_BYTES)
               for _ in range(2)]
    in_flight = threading.Barrier(2)
    turn = [threading.Event(), threading.Event()]
    turn[0].set()
    placed: dict[int, bool] = {}
    finals: list[tuple[int, dict]] = []

    def place(i: int) -> None:
        objects = writers[i]
        call = objects.fs.call_s3

        def ordered(method: str, *args, **kwargs):
            if method != final:
                return call(method, *args, **kwargs)
            in_flight.wait(60)               # both writers got this far: both in flight
            turn[i].wait(60)
            finals.append((i, kwargs))
            try:
                return call(method, *args, **kwargs)
            finally:
                turn[1 - i].set()

        objects.fs.call_s3 = ordered
        staged = objects.stage()
        staged.write(data)
        staged.seal()
        placed[i] = objects.put_if_absent(key, staged)

    threads = [threading.Thread(target=place, args=(i,)) for i in range(2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(120)
    assert placed == {0: True, 1: False}
    assert [i for i, _ in finals] == [0, 1] and all(
        kw.get("IfNoneMatch") == "*" for _, kw in finals)
    assert objects_under(fs, url) == [key_path(url, "sha256:" + key)]
    assert fs.cat_file(key_path(url, "sha256:" + key)) == data
    assert list(writers[0]._list_uploads()) == []       # the loser's upload was aborted
    for w in writers:
        w.close()


def test_two_stores_putting_the_same_bytes_at_once(s3, database, tmp_path):
    options, fs, url = s3
    data = make_capture(["A", "B"], frames=3000, seed=4)
    stores = [Store(url, database, storage_options=options, spool=tmp_path / "spool")
              for _ in range(2)]
    barrier = threading.Barrier(2)
    results: list = []

    def put(store: Store) -> None:
        barrier.wait(30)
        results.append(store.put(data))

    threads = [threading.Thread(target=put, args=(s,)) for s in stores]
    try:
        for t in threads:
            t.start()
        for t in threads:
            t.join(120)
        assert sorted(r.created for r in results) == [False, True]
        assert len({r.id for r in results}) == 1
        assert results[0].record["size"] == results[1].record["size"] == len(data)
        assert list(stores[0].ids()) == [results[0].id]
        assert objects_under(fs, url) == [key_path(url, results[0].id)]
        assert sorted(u["outcome"] for u in stores[0].uploads()) == ["created", "exists"]
    finally:
        for s in stores:
            s.close()


_CRASHING_PUT = textwrap.dedent("""
    import json, sys
    from c3dlazy.store import FsspecObjects, Store
    url, database, spool, options, path = sys.argv[1:6]
    objects = FsspecObjects(url, json.loads(options), spool=spool, part_bytes=5 << 20)
    store = Store(url, database, objects=objects)
    store.put(open(path, "rb"))
    print("not killed")
""")


def crash_put(url: str, database: str, spool, options: dict, data: bytes, tmp_path,
              point: str) -> None:
    """``Store.put(data)`` in a subprocess that SIGKILLs itself at ``point``."""
    import json
    path = tmp_path / "crash.c3d"
    path.write_bytes(data)
    env = dict(os.environ, C3DLAZY_STORE_CRASH=point,
               PYTHONPATH=str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    proc = subprocess.run([sys.executable, "-c", _CRASHING_PUT, url, database, str(spool),
                           json.dumps(options), str(path)], env=env, cwd=REPO,
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == -signal.SIGKILL, proc.stdout + proc.stderr


@pytest.mark.parametrize("point", ["after_rename", "before_commit"])
def test_a_crash_between_the_put_and_the_commit(s3, database, tmp_path, point):
    options, fs, url = s3
    data = make_capture(["A", "B"], frames=3000, seed=5)
    cid = "sha256:" + hashlib.sha256(data).hexdigest()
    spool = tmp_path / "spool"
    crash_put(url, database, spool, options, data, tmp_path, point)
    assert objects_under(fs, url) == [key_path(url, cid)]        # the PUT had happened
    with Store(url, database, storage_options=options, spool=spool, recover=False) as store:
        assert store.get(cid) is None and store.find().captures == []   # no capture
        with pytest.raises(KeyError):
            store.open(cid)
        found = store.check()
        assert f"{cid}: object without a row" in found.problems and not found.clean
        repaired = store.check(repair=True)
        assert repaired.clean and f"{cid}: object removed" in repaired.repaired
        assert objects_under(fs, url) == []
        assert store.check().problems == []
        assert store.put(data).created is True                  # the retry stores it
    assert spooled(spool) == []


def test_a_crash_in_the_middle_of_a_multipart_upload(s3, tmp_path):
    """The writer dies after its first part: no object, an upload in flight that no writer
    holds; ``check`` names it and the spool it left, ``repair`` aborts and removes them."""
    options, fs, url = s3
    data = make_capture([f"M{i}" for i in range(8)], frames=150_000, seed=6)
    cid = "sha256:" + hashlib.sha256(data).hexdigest()
    spool = tmp_path / "spool"
    database = str(tmp_path / "i.sqlite3")
    crash_put(url, database, spool, options, data, tmp_path, "during_upload")
    bucket = url.removeprefix("s3://").split("/", 1)[0]
    uploads = fs.call_s3("list_multipart_uploads", Bucket=bucket).get("Uploads", [])
    assert [u["Key"] for u in uploads] == [key_path(url, cid).split("/", 1)[1]]
    assert objects_under(fs, url) == [] and len(spooled(spool)) == 1
    with Store(url, database, storage_options=options, spool=spool, recover=False) as store:
        found = store.check()
        assert sorted(p.split(":")[0] for p in found.problems) == [
            "temporary left behind", "temporary left behind"], found.problems
        assert any(f"multipart upload {uploads[0]['UploadId']}" in p for p in found.problems)
        assert store.check(repair=True).clean
        assert fs.call_s3("list_multipart_uploads", Bucket=bucket).get("Uploads", []) == []
        assert spooled(spool) == [] and store.check().problems == []
        assert store.get(cid) is None


def test_the_start_of_a_store_sweeps_what_a_crash_left(s3, tmp_path):
    options, fs, url = s3
    data = make_capture(["A", "B"], frames=3000, seed=7)
    database = str(tmp_path / "i.sqlite3")
    crash_put(url, database, tmp_path / "spool", options, data, tmp_path, "after_rename")
    assert len(objects_under(fs, url)) == 1
    with Store(url, database, storage_options=options, spool=tmp_path / "spool") as store:
        assert objects_under(fs, url) == []
        assert store.check().problems == []


def test_store_check_command_on_a_url(s3, tmp_path, capsys):
    from c3dlazy import cli
    options, fs, url = s3
    database = str(tmp_path / "i.sqlite3")
    data = make_capture(["A", "B"], frames=3000, seed=8)
    crash_put(url, database, tmp_path / "spool", options, data, tmp_path, "after_rename")
    endpoint = options["client_kwargs"]["endpoint_url"]
    flags = ["--database", database,
             "--storage-option", f"client_kwargs.endpoint_url={endpoint}",
             "--storage-option", "client_kwargs.region_name=us-east-1",
             "--storage-option", "key=testing", "--storage-option", "secret=testing"]
    assert cli.main(["store", "check", url, *flags]) == 1
    assert "object without a row" in capsys.readouterr().out
    assert cli.main(["store", "check", url, *flags, "--repair"]) == 0
    assert cli.main(["store", "check", "--store", url, *flags]) == 0   # as serve names it
    assert capsys.readouterr().out.strip().endswith(": clean")
    assert objects_under(fs, url) == []
    assert cli.main(["store", "check", url]) == 2                  # no --database
    assert "needs --database" in capsys.readouterr().err
    with pytest.raises(SystemExit):                                # both, or neither
        cli.main(["store", "check", url, "--store", url, *flags])
