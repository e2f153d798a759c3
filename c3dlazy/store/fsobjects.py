"""Objects on any fsspec URL (``s3://bucket/prefix``): the object layer past one machine.

:class:`FsspecObjects` keeps the objects at ``<url>/objects/ab/cd/<hex>``, as a local
store does in its directory. Object storage has no rename, so the write protocol is:

1. the upload streams into a spool file on this machine while the ``PushReader``
   validates it and sha256 hashes it (memory: one piece); the spool directory holds one
   subdirectory per live store, as local temporaries do, so what a crashed service
   spooled is removed by the next start on this machine;
2. :meth:`FsspecObjects.put_if_absent` sends the spool to the final content-addressed key
   in one atomic step, conditional on the key being absent (``If-None-Match: *``): one
   ``PutObject`` up to ``part_bytes``, else a multipart upload of ``part_bytes`` parts
   read from the spool one at a time, completed at the end (the object appears whole at
   the completion, or not at all). A key already there is not written again: the store
   answers 412, the call False. A 409 ``ConditionalRequestConflict`` (another
   conditional write of the key in progress) is tried again, a few times, with a pause;
3. the :class:`~c3dlazy.store.Store` commits the row.

A crash before (3) leaves at most a whole object without a row (the start-up sweep and
``check`` list the prefix and remove it), a spool file, or a multipart upload that was
never completed (no object; aborted at start and by ``check --repair`` once its key's lock
shows that no writer holds it: the writer died).

Reads go through :class:`~c3dlazy.remote.RangeSource`: :meth:`FsspecObjects.open` is lazy
(one ranged GET opens the file, a window costs one request for its bytes) and
:meth:`FsspecObjects.read_range` asks for the range only. On another fsspec filesystem
(``gs://``, ``az://``, ``memory://``) step 2 is ``put_file`` after an existence check
under the key's lock: as atomic as that filesystem's upload is (GCS and Azure Blob: an
object appears whole at the end); a leftover of another size at the key is replaced.
"""

from __future__ import annotations

import contextlib
import errno
import os
import random
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Any

from ..limits import Limits
from ..remote.fetch import fetcher_for
from ..remote.open import resolve
from ..remote.source import RangeSource
from .hooks import crash_point
from .objects import KEY_PATTERN, KeyLock, LocalStaged, ObjectStore, Staged, Temporaries

if TYPE_CHECKING:
    from ..file import C3DFile

__all__ = ["MIN_PART_BYTES", "PART_BYTES", "FsspecObjects", "default_spool"]

#: attempts of a conditional write S3 answers 409 ``ConditionalRequestConflict``
CONFLICT_TRIES = 6
#: the first pause between them (doubling, with jitter)
CONFLICT_PAUSE_S = 0.05


def _is_conflict(exc: OSError) -> bool:
    """Whether ``exc`` (s3fs's translation of a ``ClientError``) is S3's 409."""
    response = getattr(exc.__cause__, "response", None) or {}
    code = response.get("Error", {}).get("Code")
    status = response.get("ResponseMetadata", {}).get("HTTPStatusCode")
    return code in ("ConditionalRequestConflict", "409") or status == 409 \
        or exc.errno == errno.EBUSY

MiB = 1 << 20
#: bytes of a single ``PutObject``, and of each part of a multipart upload
PART_BYTES = 8 * MiB
#: the smallest part S3 takes (every part but the last)
MIN_PART_BYTES = 5 * MiB
_S3 = ("s3", "s3a")
_READ = 1 << 20
#: how :meth:`FsspecObjects.read_range` reads: requests, and bytes in flight ahead
_RANGE_REQUEST = 4 * MiB
_RANGE_AHEAD = 8 * MiB


def default_spool() -> Path:
    """Where uploads are spooled by default: ``c3dlazy-spool`` in the temporary directory."""
    return Path(tempfile.gettempdir()) / "c3dlazy-spool"


class FsspecObjects(ObjectStore):
    """Objects under ``url`` on its fsspec filesystem (see the module docstring).

    Parameters
    ----------
    url:
        ``s3://bucket/prefix`` (or any URL fsspec knows); the bucket must exist.
    storage_options:
        The filesystem's options (credentials, ``client_kwargs.endpoint_url``, ...).
    spool:
        A local directory for uploads on their way (default :func:`default_spool`).
    part_bytes:
        Bytes of a single ``PutObject`` and of each multipart part (at least 5 MiB);
        memory holds one of them per upload being placed.
    conditional:
        Send ``If-None-Match: *`` with the final write (S3). ``False`` for a store that
        refuses conditional writes: the key is then checked first (under its lock), and a
        writer outside this index that races it overwrites the key with the same bytes.
    """

    def __init__(self, url: str, storage_options: dict[str, Any] | None = None, *,
                 spool: str | os.PathLike[str] | None = None, part_bytes: int = PART_BYTES,
                 conditional: bool = True) -> None:
        if part_bytes < MIN_PART_BYTES:
            raise ValueError(f"part_bytes must be at least {MIN_PART_BYTES} (S3's smallest "
                             f"part), not {part_bytes}")
        options = dict(storage_options or {})
        if url.split("://", 1)[0].lower() in _S3:
            options.setdefault("use_listings_cache", False)   # every listing asks the store
        self.fs, root = resolve(url, storage_options=options)
        self.root = str(root).rstrip("/")
        self.url = str(self.fs.unstrip_protocol(self.root))
        self.is_s3 = hasattr(self.fs, "call_s3") and hasattr(self.fs, "split_path")
        self.part_bytes = part_bytes
        self.conditional = conditional
        self._key_lock: KeyLock | None = None
        self._check_bucket()
        spool_dir = Path(spool) if spool is not None else default_spool()
        self._spool = Temporaries(spool_dir, spool_dir.parent, sync=False)

    def __repr__(self) -> str:
        return f"<FsspecObjects {self.url!r}>"

    def _check_bucket(self) -> None:
        if not self.is_s3:
            return
        bucket = self.fs.split_path(self.root)[0]
        try:
            self.fs.call_s3("head_bucket", Bucket=bucket)
        except (FileNotFoundError, PermissionError) as exc:
            raise FileNotFoundError(f"{self.url}: no bucket {bucket!r}, or no access to it "
                                    f"({exc})") from None

    def path(self, key: str) -> str:
        """The filesystem path of ``key`` (``ValueError`` for anything but 64 hex digits)."""
        if not KEY_PATTERN.fullmatch(key):
            raise ValueError(f"not an object key: {key!r}")
        return f"{self.root}/objects/{key[:2]}/{key[2:4]}/{key}"

    def attach(self, key_lock: KeyLock) -> None:
        """Take the store's per-key lock (the sweep of dead writers' uploads needs it)."""
        self._key_lock = key_lock

    # ----------------------------------------------------------------------- writing
    def stage(self) -> Staged:
        """A new spool file (local, under a locked subdirectory of the spool)."""
        return self._spool.new()

    def put_if_absent(self, key: str, staged: Staged) -> bool:
        """Upload the spooled bytes to ``key``'s object unless it exists (True): on S3 one
        conditional PUT or multipart upload; False when the key was already there. The
        spool file goes either way."""
        assert isinstance(staged, LocalStaged)
        try:
            return self._put_s3(key, staged) if self.is_s3 else self._put_file(key, staged)
        finally:
            staged.discard()            # the spool has done its work either way

    def _put_s3(self, key: str, staged: LocalStaged) -> bool:
        bucket, name, _ = self.fs.split_path(self.path(key))
        if not self.conditional and self.exists(key):
            return False
        cond = {"IfNoneMatch": "*"} if self.conditional else {}
        try:
            if staged.size <= self.part_bytes:
                self._until_no_conflict("put_object", Bucket=bucket, Key=name,
                                        Body=staged.path.read_bytes(), **cond)
            else:
                self._multipart(bucket, name, staged.path, cond)
        except FileExistsError:         # 412: the key is there; nothing was written
            return False
        return True

    def _until_no_conflict(self, method: str, **kwargs: Any) -> Any:
        """``call_s3(method, ...)``, again while S3 answers 409
        ``ConditionalRequestConflict`` (a conditional write of the same key by another
        writer is in progress: "try again"), at most ``CONFLICT_TRIES`` times with a
        growing pause; the retry then finds the key (412) or writes it."""
        for attempt in range(CONFLICT_TRIES - 1):
            try:
                return self.fs.call_s3(method, **kwargs)
            except OSError as exc:
                if not _is_conflict(exc):
                    raise
            time.sleep(CONFLICT_PAUSE_S * (2 ** attempt) * (0.5 + random.random()))
        return self.fs.call_s3(method, **kwargs)

    def _multipart(self, bucket: str, name: str, path: Path, cond: dict[str, str]) -> None:
        """One multipart upload of ``path`` to ``name``, parts read one at a time; aborted
        on any failure (a crash leaves it for :meth:`remove_temporaries`)."""
        call = self.fs.call_s3
        upload = call("create_multipart_upload", Bucket=bucket, Key=name)["UploadId"]
        try:
            parts: list[dict[str, Any]] = []
            with open(path, "rb") as fh:
                while chunk := fh.read(self.part_bytes):
                    n = len(parts) + 1
                    r = call("upload_part", Bucket=bucket, Key=name, UploadId=upload,
                             PartNumber=n, Body=chunk)
                    parts.append({"PartNumber": n, "ETag": r["ETag"]})
                    crash_point("during_upload")
            self._until_no_conflict("complete_multipart_upload", Bucket=bucket, Key=name,
                                    UploadId=upload, MultipartUpload={"Parts": parts}, **cond)
        except BaseException:
            with contextlib.suppress(Exception):
                call("abort_multipart_upload", Bucket=bucket, Key=name, UploadId=upload)
            raise

    def _put_file(self, key: str, staged: LocalStaged) -> bool:
        final = self.path(key)
        with contextlib.suppress(FileNotFoundError):
            if self.size(key) == staged.size:
                return False
            # another size: a write cut short where writes are not atomic; replaced
        self.fs.makedirs(final.rsplit("/", 1)[0], exist_ok=True)
        self.fs.put_file(str(staged.path), final)
        return True

    # ----------------------------------------------------------------------- reading
    def exists(self, key: str) -> bool:
        """Whether ``key``'s object exists (a file at its path)."""
        try:
            return self.fs.info(self.path(key)).get("type", "file") == "file"
        except FileNotFoundError:
            return False

    def size(self, key: str) -> int:
        """The bytes of ``key``'s object (``FileNotFoundError`` if absent)."""
        info = self.fs.info(self.path(key))
        if info.get("type", "file") != "file":
            raise FileNotFoundError(self.path(key))
        return int(info["size"])

    def read_range(self, key: str, start: int, stop: int, piece: int = _READ) -> Iterator[bytes]:
        """Bytes ``[start, stop)`` of ``key``'s object in pieces, fetched by ranges ahead."""
        # the source's first request is the range's first piece when it starts at 0, a
        # 1-byte read otherwise (it gives the ETag every later request is pinned to)
        head = max(1, min(piece, stop - start)) if start == 0 else 1
        limits = Limits(remote_head_bytes=head, remote_cache_bytes=max(head, piece),
                        remote_request_bytes=max(piece, _RANGE_REQUEST),
                        remote_readahead_bytes=max(piece, _RANGE_AHEAD))
        source = RangeSource(fetcher_for(self.fs, self.path(key),
                                         float(limits.remote_timeout_s)), limits)
        return _ranges(source, start, stop, piece)

    def local_path(self, key: str) -> str | None:
        """None: objects on a URL have no local path (open them with :meth:`open`)."""
        return None

    def open(self, key: str, mode: str, limits: Limits) -> C3DFile:
        """``key`` read lazily by ranges (:class:`~c3dlazy.remote.RangeSource`)."""
        from ..file import open as c3d_open
        return c3d_open(self.path(key), mode=mode, limits=limits, fs=self.fs)

    def delete(self, key: str) -> bool:
        """Remove ``key``'s object; False if it was not there."""
        if not self.exists(key):
            return False
        self.fs.rm_file(self.path(key))
        return True

    # ------------------------------------------------------------------ housekeeping
    def _object_paths(self) -> list[str]:
        try:
            return sorted(self.fs.find(f"{self.root}/objects"))
        except FileNotFoundError:
            return []

    def _is_key_path(self, p: str) -> bool:
        name = p.rsplit("/", 1)[-1]
        return bool(KEY_PATTERN.fullmatch(name)) and p == self.path(name)

    def iter_keys(self) -> Iterator[str]:
        """The key of every object under the prefix (listed)."""
        for p in self._object_paths():
            if self._is_key_path(p):
                yield p.rsplit("/", 1)[-1]

    def strays(self) -> list[str]:
        """Names under ``objects/`` that are not an object's path."""
        return [p[len(self.root) + 1:] for p in self._object_paths() if not self._is_key_path(p)]

    def remove_stray(self, name: str) -> None:
        """Remove one stray (a name :meth:`strays` gave, under ``objects/``)."""
        if not name.startswith("objects/") or ".." in name.split("/"):
            raise ValueError(f"not under the objects: {name!r}")
        self.fs.rm_file(f"{self.root}/{name}")

    def temporaries(self) -> tuple[list[str], int]:
        """(stale spool files and dead writers' multipart uploads, the count of live ones)."""
        stale, live = self._spool.temporaries()
        uploads, in_flight = self._uploads(abort=False)
        return stale + uploads, live + in_flight

    def remove_temporaries(self) -> int:
        """Remove stale spool files and abort dead writers' multipart uploads; how many."""
        return self._spool.remove_temporaries() + len(self._uploads(abort=True)[0])

    def _uploads(self, abort: bool) -> tuple[list[str], int]:
        """(multipart uploads under the objects no writer holds, count of those a writer
        was placing). Each is looked at under its key's lock: a live writer holds it
        until its upload is completed or aborted, so an upload that is still there once
        the lock is ours was left by a writer that died (``abort``: it is aborted)."""
        if not self.is_s3:
            return [], 0
        stale: list[str] = []
        live = 0
        for name, upload in self._list_uploads():
            key = name.rsplit("/", 1)[-1]
            lock: contextlib.AbstractContextManager[None]
            if not (KEY_PATTERN.fullmatch(key) and name == self._key_name(key)):
                lock = contextlib.nullcontext()     # no writer of a store makes one there
            elif self._key_lock is None:
                live += 1                           # no lock to tell by: left alone
                continue
            else:
                lock = self._key_lock(key)
            with lock:
                if upload not in self._upload_ids(name):
                    live += 1                       # completed or aborted by its writer
                    continue
                stale.append(f"multipart upload {upload} of {name[len(self._prefix()):]}")
                if abort:
                    self._abort(name, upload)
        return stale, live

    def _prefix(self) -> str:
        """The key prefix of the store in its bucket (``prefix/``)."""
        _, key, _ = self.fs.split_path(self.root)
        return f"{key}/" if key else ""

    def _key_name(self, key: str) -> str:
        return str(self.fs.split_path(self.path(key))[1])

    def _bucket(self) -> str:
        return str(self.fs.split_path(self.root)[0])

    def _list_uploads(self, prefix: str | None = None) -> Iterator[tuple[str, str]]:
        """(key, upload id) of every multipart upload in flight under ``prefix``."""
        kw: dict[str, Any] = {"Bucket": self._bucket(),
                              "Prefix": prefix if prefix is not None else self._prefix()
                              + "objects/"}
        while True:
            page = self.fs.call_s3("list_multipart_uploads", **kw)
            for u in page.get("Uploads", []):
                yield u["Key"], u["UploadId"]
            if not page.get("IsTruncated"):
                return
            kw["KeyMarker"] = page["NextKeyMarker"]
            kw["UploadIdMarker"] = page["NextUploadIdMarker"]

    def _upload_ids(self, name: str) -> set[str]:
        return {u for k, u in self._list_uploads(name) if k == name}

    def _abort(self, name: str, upload: str) -> None:
        with contextlib.suppress(FileNotFoundError):     # NoSuchUpload: gone meanwhile
            self.fs.call_s3("abort_multipart_upload", Bucket=self._bucket(), Key=name,
                            UploadId=upload)

    def close(self) -> None:
        """Release the spool's lock (its live subdirectory goes)."""
        self._spool.close()


def _ranges(source: RangeSource, start: int, stop: int, piece: int) -> Iterator[bytes]:
    """Bytes ``[start, stop)`` of ``source`` in pieces, fetched ahead; closes it after."""
    try:
        pieces = [(o, min(piece, stop - o)) for o in range(start, stop, piece)]
        source.plan(pieces)
        for o, n in pieces:
            yield source.read(o, n)
            source.release(o, n)
    finally:
        source.close()
