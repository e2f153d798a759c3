"""``python -m c3dlazy.cli``: the same as the ``c3dlazy`` command."""

import sys

from . import entry

sys.exit(entry())
