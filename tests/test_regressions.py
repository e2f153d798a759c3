"""Issue 6: replay every input that ever broke a promise (fuzz/regressions/*.bin).

Each file is run through the shared promise checker (:mod:`fuzz.promise`): open from
bytes, a mapped file, positioned reads and a non-seekable stream, strict and lenient,
then read every header field, parameter, label, array and chunk. Only C3DError may
escape, never with code INTERNAL; nothing may be allocated beyond the input's size;
each pass has a 10 s budget. ``params-*.bin`` files are parameter sections for the
walk-only harness (byte 0 selects format and mode).
"""

from __future__ import annotations

import sys
import warnings
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
try:
    from fuzz import promise
except ImportError:  # pytest started without the repo root on sys.path
    sys.path.insert(0, str(REPO))
    from fuzz import promise

REGRESSIONS = REPO / "fuzz" / "regressions"
FILES = sorted(REGRESSIONS.glob("*.bin"))


def test_regression_corpus_is_present() -> None:
    assert FILES, f"no saved inputs under {REGRESSIONS}"


@pytest.mark.parametrize("path", FILES, ids=[p.stem for p in FILES])
def test_regression(path: Path) -> None:
    warnings.simplefilter("ignore")    # numpy overflow warnings on hostile reals are fine
    promise.replay(path)               # raises promise.PromiseBroken on any broken promise
