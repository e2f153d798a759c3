"""Running the INSTALLED ``c3dlazy`` console script in a subprocess (CLI tests).

The script is looked up next to ``sys.executable`` (a venv's bin/), then on PATH. It must run
this checkout's code: a script installed from another checkout fails the test with the
command that installs the right one.
"""

from __future__ import annotations

import functools
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
INSTALL = ("python -m venv --system-site-packages .venv && .venv/bin/pip install -q --no-deps "
           "-e . && .venv/bin/python -m pytest ...")


@functools.cache
def script() -> str:
    """Path of the installed ``c3dlazy`` entry point (fails clearly when it is missing)."""
    here = Path(sys.executable).parent / "c3dlazy"
    found = str(here) if here.is_file() else shutil.which("c3dlazy")
    if not found:
        pytest.fail(f"the c3dlazy console script is not installed for {sys.executable}; "
                    f"install it: {INSTALL}")
    shebang = Path(found).read_text(errors="replace").splitlines()[0]
    python = shebang[2:].strip() if shebang.startswith("#!") else sys.executable
    where = subprocess.run([python, "-c", "import c3dlazy, os; print(os.path.dirname("
                            "os.path.realpath(c3dlazy.__file__)))"],
                           capture_output=True, text=True, cwd="/").stdout.strip()
    if Path(where) != (REPO / "c3dlazy").resolve():
        pytest.fail(f"{found} runs c3dlazy from {where!r}, not this checkout; {INSTALL}")
    return found


def run(*args: str | os.PathLike[str], input: bytes | None = None, stdin=None, stdout=None,
        timeout: float = 120, env: dict[str, str] | None = None,
        prefix: tuple[str, ...] = ()) -> subprocess.CompletedProcess:
    """Run ``c3dlazy ARGS...``; assert that stderr holds no traceback."""
    full_env = {**os.environ, **(env or {})}
    full_env.pop("C3DLAZY_TRACEBACK", None)
    kwargs = {"input": input} if input is not None else {"stdin": stdin}
    proc = subprocess.run([*prefix, script(), *map(str, args)], capture_output=stdout is None,
                          stdout=stdout, stderr=subprocess.PIPE if stdout is not None else None,
                          timeout=timeout, env=full_env, **kwargs)
    err = proc.stderr.decode(errors="replace") if proc.stderr else ""
    assert "Traceback" not in err, err
    proc.err = err                                     # type: ignore[attr-defined]
    proc.out = proc.stdout.decode(errors="replace") if proc.stdout else ""  # type: ignore
    return proc


def one_line_error(proc: subprocess.CompletedProcess, name: str, reason: str) -> None:
    """Status 2 and exactly one line on stderr naming ``name`` and holding ``reason``."""
    lines = proc.err.strip().splitlines()          # type: ignore[attr-defined]
    assert proc.returncode == 2, (proc.returncode, proc.err)   # type: ignore[attr-defined]
    assert len(lines) == 1, lines
    assert lines[0].startswith(f"c3dlazy: {name}: "), lines[0]
    assert reason.lower() in lines[0].lower(), lines[0]
