"""Mutants of the fuzz seeds through the compiled kernels and the numpy path: equal?

``python -m fuzz.kernel_mutants COUNT [SEED]`` decodes COUNT mutation chains of the fuzz
seeds (:func:`decodecheck.mutants`: 1-3 mutations each, strict and lenient in turn) both
ways and checks every value, diagnostic, verdict and error equal
(:func:`decodecheck.assert_same`). ``.ci/sanitize-kernels`` runs it against the builds with
AddressSanitizer and UBSan, where coverage-guided fuzzing does not work (atheris loses its
coverage feedback under the sanitizer runtime's preload): any out-of-bounds access or
undefined behaviour on the way aborts the run.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))

from decodecheck import assert_same, everything, mutants

from c3dlazy import _accel


def compare(count: int, seed: int) -> int:
    """Decode ``count`` mutants both ways and check them equal (AssertionError if not);
    returns how many decode points. The path in use before is selected again afterwards."""
    with_points = 0
    previous = _accel.kernels() is not None
    try:
        for data, mode in mutants(count, seed):
            _accel.use_kernels(False)
            reference = everything(data, mode)
            _accel.use_kernels(True)
            assert_same(reference, everything(data, mode))
            with_points += reference[0] != "error" and reference[0][0].size > 0
    finally:
        _accel.use_kernels(previous)
    return with_points


def main(argv: list[str]) -> int:
    count = int(argv[0]) if argv else 3000
    seed = int(argv[1]) if len(argv) > 1 else 99
    if not _accel.available():
        print("c3dlazy._kernels is not built: nothing to compare")
        return 1
    t0 = time.monotonic()
    with_points = compare(count, seed)
    print(f"{count} mutants (seed {seed}), {with_points} decoding points: the kernels equal "
          f"the numpy path ({time.monotonic() - t0:.0f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
