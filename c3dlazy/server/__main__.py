"""``python -m c3dlazy.server``: run the ingestion service (as ``c3dlazy serve``)."""

import sys

from . import main

sys.exit(main())
