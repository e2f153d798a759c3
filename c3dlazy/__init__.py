"""c3dlazy — lazy, memory-mapped, hardened reading of C3D motion-capture files.

>>> import c3dlazy
>>> with c3dlazy.open("trial.c3d") as f:          # doctest: +SKIP
...     xyz = f.points[100:200]                   # reads only those frames
"""

from .errors import (
                     C3DError,
                     Diagnostic,
                     InvalidDataError,
                     InvalidHeaderError,
                     InvalidParameterError,
                     LimitExceededError,
                     NotC3DError,
                     Severity,
                     TruncatedError,
                     UnrepresentableError,
)
from .file import C3DFile, open
from .header import Header, HeaderEvent
from .layout import FrameLayout
from .limits import Limits
from .parallel import decode_threads, set_decode_threads
from .parameters import Group, Parameter, ParameterNotFound
from .push import PushReader
from .repair import Fix, RepairReport, repair  # c3dlazy.repair is the function
from .writer import ParamSpec, Writer, copy, write

__version__ = "0.1.0"

__all__ = [
                     "C3DError",
                     "C3DFile",
                     "Diagnostic",
                     "Fix",
                     "FrameLayout",
                     "Group",
                     "Header",
                     "HeaderEvent",
                     "InvalidDataError",
                     "InvalidHeaderError",
                     "InvalidParameterError",
                     "LimitExceededError",
                     "Limits",
                     "NotC3DError",
                     "ParamSpec",
                     "Parameter",
                     "ParameterNotFound",
                     "PushReader",
                     "RepairReport",
                     "Severity",
                     "TruncatedError",
                     "UnrepresentableError",
                     "Writer",
                     "__version__",
                     "copy",
                     "decode_threads",
                     "open",
                     "repair",
                     "set_decode_threads",
                     "write",
]
