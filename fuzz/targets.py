"""atheris harnesses, one per entry point.

``python -m fuzz.targets NAME [libFuzzer args] [CORPUS...]``

``full``    ``c3dlazy.open(bytes)`` and a mapped file, strict and lenient, then the
            full read of :func:`fuzz.promise.check` (header, parameters, labels,
            interpretation, every array, ``iter_chunks``)
``stream``  the same from a non-seekable stream (header buffered, frames read forward)
``push``    the input fed to a ``c3dlazy.PushReader`` in a split fixed per input (one byte
            at a time, short or long pieces, blocks), then the metadata read from it;
            equal to the stream backend (chunks, diagnostics, errors) and to the buffer
            read where the buffer chose the same layout
``params``  the parameter walk alone: ``walk_records`` + ``ParameterIndex`` + every
            value (:func:`fuzz.promise.check_params`; byte 0 selects format and mode)
``copy``    lenient open, ``c3dlazy.copy()`` to a buffer, re-open, compare everything
            (:func:`fuzz.copy_promise.check_copy`, issue 15): an identical copy or a
            named ``C3DError``, never another exception

``--structured`` (default for ``full`` and ``stream``) installs the structure-aware
custom mutator of :mod:`fuzz.mutate`, which keeps the key, the parameter pointer and
the processor byte valid most of the time so inputs reach the walk, the layout and
the data decoders. ``--plain`` turns it off.

``full``, ``stream`` and ``push`` also check the allocation bound (tracemalloc peak of
each pass <= 64 MiB + 4 x input size, issue 9 item 1).

A broken promise raises :class:`fuzz.promise.PromiseBroken` out of the harness,
which libFuzzer records as a crash (``crash-*`` under ``-artifact_prefix``).
"""

from __future__ import annotations

import dataclasses
import os
import sys

import atheris

with atheris.instrument_imports(include=["c3dlazy"]):
    import c3dlazy
    import c3dlazy.parameters

from fuzz import copy_promise, mutate, promise

#: the full-file targets use the default (auto) read cap with a small constant: 64 MiB plus
#: READ_EXPANSION x the data bytes present. Arrays never legitimately need more for inputs of
#: -max_len bytes, and an overrun shows as LIMIT_READ_BYTES, not as a huge RSS
LIMITS = c3dlazy.Limits(read_bytes_base=64 * 1024 * 1024)
#: a stream knows its size when it ends inside the 255-block parameter window (130 KB):
#: with -max_len inputs that would be always. A small window for two inputs in three lets
#: the stream and push targets reach the "size unknown" paths (open-ended counts,
#: truncation found at the end, padding at the end of a stream)
SMALL_WINDOW = dataclasses.replace(LIMITS, max_parameter_blocks=6)


def _stream_limits(data: bytes) -> c3dlazy.Limits:
    return LIMITS if len(data) % 3 == 0 else SMALL_WINDOW


def target_full(data: bytes) -> None:
    promise.check(data, sources=("bytes", "mmap"), limits=LIMITS, memory=True)


def target_stream(data: bytes) -> None:
    promise.check(data, sources=("stream",), limits=_stream_limits(data), memory=True)


def target_push(data: bytes) -> None:
    promise.check(data, sources=("push",), limits=_stream_limits(data), memory=True)


def target_params(data: bytes) -> None:
    promise.check_params(data)


def target_copy(data: bytes) -> None:
    copy_promise.check_copy(data, limits=LIMITS)


TARGETS = {"full": target_full, "stream": target_stream, "params": target_params,
           "copy": target_copy, "push": target_push}
STRUCTURED_DEFAULT = {"full": True, "stream": True, "params": False, "copy": True,
                      "push": True}


def _custom_mutator(data: bytes, max_size: int, seed: int) -> bytes:
    return mutate.custom_mutator(data, max_size, seed, fuzz_mutate=atheris.Mutate)


def main(argv: list[str] | None = None) -> None:
    argv = list(sys.argv if argv is None else argv)
    if len(argv) < 2 or argv[1] not in TARGETS:
        sys.stderr.write(f"usage: python -m fuzz.targets {{{','.join(TARGETS)}}} "
                         "[--structured|--plain] [libFuzzer args] [CORPUS...]\n")
        raise SystemExit(2)
    name = argv.pop(1)
    structured = STRUCTURED_DEFAULT[name]
    for flag, value in (("--structured", True), ("--plain", False)):
        if flag in argv:
            argv.remove(flag)
            structured = value
    kw = {"custom_mutator": _custom_mutator} if structured else {}
    os.environ.setdefault("PYTHONWARNINGS", "ignore")
    import warnings
    warnings.simplefilter("ignore")       # numpy RuntimeWarnings on hostile reals: not findings
    atheris.Setup(argv, TARGETS[name], **kw)
    atheris.Fuzz()


if __name__ == "__main__":
    main()
