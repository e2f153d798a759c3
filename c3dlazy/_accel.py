"""Which loops run: the compiled kernels (``c3dlazy._kernels``) or the numpy path.

The kernels are optional (built at install where a C compiler is found) and give bit for
bit what the numpy path gives (and the parameter walk what the Python walk gives); the
numpy / Python path is the reference and runs wherever the kernels are absent, disabled
with ``C3DLAZY_KERNELS=numpy`` or by :func:`use_kernels`.
"""

from __future__ import annotations

import os
from types import ModuleType

__all__ = ["available", "kernels", "use_kernels"]

try:
    from . import _kernels as _compiled  # type: ignore[attr-defined]
except ImportError:                          # not built here: the numpy path
    _compiled = None

_active: ModuleType | None = (
    None if os.environ.get("C3DLAZY_KERNELS", "").strip().lower() in ("numpy", "0", "off")
    else _compiled)


def available() -> bool:
    """Whether the compiled kernels were built for this install."""
    return _compiled is not None


def kernels() -> ModuleType | None:
    """The kernels module the decode uses now, or None for the numpy path."""
    return _active


def use_kernels(enabled: bool) -> bool:
    """Switch between the compiled kernels and the numpy path (process-wide); returns the
    previous setting. Asking for the kernels where they are not built raises
    ``RuntimeError``."""
    global _active
    previous = _active is not None
    if enabled and _compiled is None:
        raise RuntimeError("c3dlazy._kernels is not built in this install (no C compiler "
                           "at install time?); the numpy path is in use")
    _active = _compiled if enabled else None
    return previous
