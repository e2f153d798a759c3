"""Settings of the ingestion service and the command-line options that set them.

No web framework is imported here, so the ``c3dlazy serve`` command can build its
argument parser without loading Starlette or uvicorn.
"""

from __future__ import annotations

import argparse
import os
from dataclasses import dataclass, field
from typing import Any

from ..limits import Limits

__all__ = ["ACCEPT", "ServerConfig", "StoreSettings", "add_arguments", "config_from_args",
           "is_loopback"]

MiB = 1024 * 1024
#: the verdicts ``--accept`` may name: the worst one kept
ACCEPT = ("valid", "warnings")


@dataclass(frozen=True)
class StoreSettings:
    """The ingestion store a service keeps accepted uploads in (``serve --store DIR``).

    Attributes
    ----------
    root:
        The store's directory (objects, temporaries, the SQLite index by default), or a
        URL for its objects (``s3://bucket/prefix``; then ``database`` is needed).
    database:
        None (SQLite in ``root``), a SQLite path, or a ``postgresql://`` URL.
    storage_options:
        For a URL ``root``: its fsspec filesystem's options (``--storage-option``).
    max_bytes:
        The quota (``--max-store``): bytes of objects kept; an upload that would pass it
        is answered 507. None: no quota.
    accept:
        The worst verdict kept: ``warnings`` (default) or ``valid``.
    tokens:
        A file of ``TOKEN ROLE`` lines (roles ``ingest``, ``read``, ``admin``); None: the
        store endpoints are open (and the service must listen on loopback only, unless
        ``no_auth``).
    no_auth:
        Allow a non-loopback address without tokens.
    max_window:
        Bytes of decoded data one ``/frames`` answer may hold (400 past it).
    """

    root: str
    database: str | None = None
    max_bytes: int | None = None
    accept: str = "warnings"
    tokens: str | None = None
    no_auth: bool = False
    max_window: int = 64 * MiB
    storage_options: dict[str, Any] | None = field(default=None, hash=False)

    def __post_init__(self) -> None:
        if self.accept not in ACCEPT:
            raise ValueError(f"--accept must be one of {ACCEPT}, not {self.accept!r}")
        if self.max_window < 1:
            raise ValueError("--max-window must be positive")


@dataclass(frozen=True)
class ServerConfig:
    """What one service instance accepts and how it spends its resources.

    Attributes
    ----------
    max_upload:
        Bytes one request body may have; the request is answered 413 as soon as
        more arrive (or at once when ``Content-Length`` says so).
    read_timeout:
        Seconds a request may spend waiting for its body in total; a client
        slower than that is answered 408 (the slow-loris defence).
    idle_timeout:
        Seconds allowed between two body chunks (``None``: ``read_timeout``).
    header_timeout:
        Seconds a connection may take to send a complete request head, from its
        opening and again from the end of each response it keeps alive; then it is
        answered 408 ``HEADER_TIMEOUT`` and closed (slow loris on the headers).
    concurrency:
        Uploads in flight; one more is answered 503 with ``Retry-After``.
    max_seconds:
        CPU seconds of decoding one upload may use; then its record says
        ``invalid`` with code ``TIME_LIMIT`` and the rest is not read.
    workers:
        Threads decoding large uploads (numpy releases the GIL while converting).
    inline_bytes, slice_bytes:
        The first ``inline_bytes`` of a request are parsed on the event loop itself,
        in slices of at most ``slice_bytes`` (a tiny or junk upload never pays a
        thread hop); everything after them, and the final flush, runs on the
        worker pool. With 32 uploads in flight the loop's stalls add up across
        requests, so the inline budget is small.
    worker_bytes:
        The largest piece one parse step takes.
    hop_bytes:
        Bytes one thread hop parses at most before it yields the worker to other uploads.
    hop_linger:
        Seconds a hop that finds the queue empty waits for the next piece before it ends.
    pending_bytes:
        Body bytes one upload may have received and not yet parsed; then the server
        waits before reading more from its connection.
    read_bytes:
        The pieces a ``Content-Length`` body is read into from the socket while it
        streams into its parser (under :func:`~c3dlazy.server.serve`: each piece filled
        by successive reads, no copy by the HTTP parser; asyncio's own reads are at
        most 256 KiB, each a new ``bytes``).
    chunk_frames:
        Frames per decoded chunk (as ``c3dlazy validate --chunk``).
    retry_after:
        Seconds announced in the ``Retry-After`` header of a 503.
    linger_bytes, linger_seconds:
        After an answer given before the body ended, how much of the rest is read
        and discarded (at most) before the connection closes, so that a client
        that writes its whole body before reading still gets the answer; 0 closes
        at once; ``linger_bytes`` defaults to ``max_upload`` (a body at most twice the
        limit still gets its answer) and ``linger_seconds`` to ``read_timeout`` (the
        time the body could have taken anyway). Never parsed, never kept.
    limits:
        The reader's :class:`~c3dlazy.Limits`.
    store:
        Where accepted uploads of ``POST /v1/captures`` are kept (:class:`StoreSettings`);
        None: no store endpoints.
    """

    max_upload: int = 64 * MiB
    read_timeout: float = 30.0
    idle_timeout: float | None = None
    header_timeout: float = 10.0
    concurrency: int = 16
    max_seconds: float = 10.0
    workers: int = field(default_factory=lambda: max(1, min(8, os.cpu_count() or 1)))
    inline_bytes: int = 16 * 1024
    slice_bytes: int = 16 * 1024
    worker_bytes: int = MiB
    hop_bytes: int = 16 * MiB
    hop_linger: float = 0.002
    pending_bytes: int = 4 * MiB
    read_bytes: int = MiB
    chunk_frames: int = 4096
    retry_after: int = 1
    linger_bytes: int | None = None
    linger_seconds: float | None = None
    limits: Limits = field(default_factory=Limits)
    store: StoreSettings | None = None

    def __post_init__(self) -> None:
        for name in ("max_upload", "concurrency", "workers", "slice_bytes", "worker_bytes",
                     "chunk_frames", "hop_bytes", "pending_bytes", "read_bytes"):
            value = getattr(self, name)
            if not isinstance(value, int) or isinstance(value, bool) or value < 1:
                raise ValueError(f"ServerConfig.{name} must be a positive int, not {value!r}")
        for name in ("inline_bytes", "retry_after"):
            value = getattr(self, name)
            if not isinstance(value, int) or isinstance(value, bool) or value < 0:
                raise ValueError(f"ServerConfig.{name} must be a non-negative int, not {value!r}")
        for name in ("read_timeout", "max_seconds", "header_timeout"):
            value = getattr(self, name)
            if not isinstance(value, (int, float)) or isinstance(value, bool) or not value > 0:
                raise ValueError(f"ServerConfig.{name} must be a positive number, not {value!r}")
        if self.linger_bytes is not None and (isinstance(self.linger_bytes, bool) or not
                                              isinstance(self.linger_bytes, int) or
                                              self.linger_bytes < 0):
            raise ValueError(
                f"ServerConfig.linger_bytes must be a non-negative int, not {self.linger_bytes!r}")
        if self.linger_seconds is not None and not self.linger_seconds >= 0:
            raise ValueError(
                f"ServerConfig.linger_seconds must be >= 0, not {self.linger_seconds!r}")
        if self.idle_timeout is not None and not self.idle_timeout > 0:
            raise ValueError(
                f"ServerConfig.idle_timeout must be positive, not {self.idle_timeout!r}")

    @property
    def linger_limit(self) -> int:
        """Bytes an early answer discards at most while the rest of the body drains."""
        return self.max_upload if self.linger_bytes is None else self.linger_bytes

    @property
    def linger_time(self) -> float:
        """Seconds an early answer waits for the rest of the body to drain."""
        return self.read_timeout if self.linger_seconds is None else self.linger_seconds

    @property
    def gap_timeout(self) -> float:
        """Seconds allowed between two body chunks."""
        return self.read_timeout if self.idle_timeout is None else min(self.idle_timeout,
                                                                       self.read_timeout)


def _megabytes(text: str) -> int:
    value = float(text)
    if not value > 0:
        raise argparse.ArgumentTypeError(f"must be a positive number of MB, not {text!r}")
    return max(1, int(value * MiB))


def _non_negative_megabytes(text: str) -> int:
    value = float(text)
    if not value >= 0:
        raise argparse.ArgumentTypeError(f"must be a non-negative number of MB, not {text!r}")
    return int(value * MiB)


def _positive(text: str) -> float:
    value = float(text)
    if not value > 0:
        raise argparse.ArgumentTypeError(f"must be positive, not {text!r}")
    return value


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The options of ``c3dlazy serve`` (and ``python -m c3dlazy.server``)."""
    d = ServerConfig()
    parser.add_argument("--host", default="127.0.0.1", help="address to listen on")
    parser.add_argument("--port", type=int, default=8000, help="TCP port")
    parser.add_argument("--max-upload", type=_megabytes, default=d.max_upload, metavar="MB",
                        help=f"largest request body in MiB (default {d.max_upload // MiB})")
    parser.add_argument("--read-timeout", type=_positive, default=d.read_timeout, metavar="S",
                        help="seconds a request may wait for its whole body "
                             f"(default {d.read_timeout:g})")
    parser.add_argument("--idle-timeout", type=_positive, default=None, metavar="S",
                        help="seconds allowed between two body chunks (default: --read-timeout)")
    parser.add_argument("--header-timeout", type=_positive, default=d.header_timeout,
                        metavar="S", help="seconds a connection may take to send a request "
                        f"head (default {d.header_timeout:g})")
    parser.add_argument("--concurrency", type=int, default=d.concurrency, metavar="N",
                        help=f"uploads in flight before 503 (default {d.concurrency})")
    parser.add_argument("--max-seconds", type=_positive, default=d.max_seconds, metavar="S",
                        help=f"CPU seconds of decoding per upload (default {d.max_seconds:g})")
    parser.add_argument("--workers", type=int, default=d.workers, metavar="N",
                        help=f"decoding threads (default {d.workers})")
    parser.add_argument("--chunk", type=int, default=d.chunk_frames, metavar="FRAMES",
                        help=f"frames per decoded chunk (default {d.chunk_frames})")
    parser.add_argument("--linger", type=_non_negative_megabytes, default=None,
                        metavar="MB", help="after an early answer, MiB of the remaining body "
                        "discarded before closing (default: --max-upload; 0: close at once)")
    parser.add_argument("--access-log", default="-", metavar="PATH",
                        help="file for the JSON access log, '-' for standard error")
    g = parser.add_argument_group("store", "keep accepted uploads (POST /v1/captures) and "
                                  "serve them back")
    from ..cli.common import storage_option
    g.add_argument("--store", metavar="DIR|URL", help="the store's directory, or a URL for "
                   "its objects (s3://bucket/prefix, with --database); enables the "
                   "/v1/captures and /v1/changes endpoints")
    g.add_argument("--database", metavar="URL", help="the index: a SQLite path or a "
                   "postgresql:// URL (default: DIR/index.sqlite3)")
    g.add_argument("--storage-option", action="append", type=storage_option,
                   metavar="KEY=VALUE", help="for a --store URL: an option of its fsspec "
                   "filesystem, repeatable; KEY may be dotted "
                   "(client_kwargs.endpoint_url=http://...), VALUE is JSON or text")
    g.add_argument("--max-store", type=_megabytes, metavar="MB",
                   help="quota: MiB the stored objects may take (507 past it)")
    g.add_argument("--accept", choices=ACCEPT, default="warnings",
                   help="the worst verdict kept (default warnings; invalid never is)")
    g.add_argument("--tokens", metavar="FILE", help="lines of 'TOKEN ROLE' (roles ingest, "
                   "read, admin): the store endpoints then need 'Authorization: Bearer "
                   "TOKEN'; re-read on SIGHUP")
    g.add_argument("--no-auth", action="store_true", help="serve the store without --tokens "
                   "on a non-loopback --host (a warning is printed)")
    g.add_argument("--max-window", type=_megabytes, default=64 * MiB, metavar="MB",
                   help="decoded MiB one /frames answer may hold (default 64)")


def is_loopback(host: str) -> bool:
    """Whether ``host`` names a loopback address only (``localhost``, 127.0.0.0/8, ::1)."""
    import ipaddress
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host.strip("[]")).is_loopback
    except ValueError:
        return False


def _store_settings(args: argparse.Namespace) -> StoreSettings | None:
    store = getattr(args, "store", None)
    if not store:
        for option in ("database", "max_store", "tokens", "storage_option"):
            if getattr(args, option, None) is not None:
                raise ValueError(f"--{option.replace('_', '-')} needs --store DIR")
        return None
    from ..source import is_remote
    if is_remote(store) and args.database is None:
        raise ValueError(f"--store {store} needs --database (a postgresql:// URL, or a local "
                         "SQLite path when this machine is the store's only writer)")
    host = getattr(args, "host", "127.0.0.1")
    if args.tokens is None and not is_loopback(host) and not args.no_auth:
        raise ValueError(f"--store without --tokens listens on loopback only; --host {host} "
                         "needs --tokens FILE (or --no-auth)")
    return StoreSettings(root=store, database=args.database, max_bytes=args.max_store,
                         accept=args.accept, tokens=args.tokens, no_auth=args.no_auth,
                         max_window=args.max_window, storage_options=_options(args))


def _options(args: argparse.Namespace) -> dict[str, Any] | None:
    from ..cli.common import CommandError, storage_options
    try:
        return storage_options(args)
    except CommandError as exc:
        raise ValueError(str(exc)) from None


def config_from_args(args: argparse.Namespace) -> ServerConfig:
    """The :class:`ServerConfig` the parsed options describe (``ValueError`` if inconsistent)."""
    return ServerConfig(store=_store_settings(args), max_upload=args.max_upload,
                        read_timeout=args.read_timeout,
                        idle_timeout=args.idle_timeout, header_timeout=args.header_timeout,
                        concurrency=args.concurrency,
                        max_seconds=args.max_seconds, workers=args.workers,
                        chunk_frames=args.chunk, linger_bytes=args.linger)
