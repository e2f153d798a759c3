"""Hostile-input tooling for c3dlazy (issue 6).

``fuzz.promise``   the shared promise checker (open + read everything; only C3DError escapes)
``fuzz.targets``   atheris harnesses (``python -m fuzz.targets NAME [libFuzzer args]``)
``fuzz.mutate``    structure-aware mutations (custom libFuzzer mutator, property tests)
``fuzz.seeds``     builds the seed corpus into ``fuzz/work/`` (git-ignored)
``fuzz.run``       campaign runner (``--smoke`` for CI, ``--minutes N`` for long runs)

This package must not import c3dlazy at import time: the atheris harness has to
import c3dlazy inside ``atheris.instrument_imports()`` to get coverage feedback.
"""
