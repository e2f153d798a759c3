"""``import c3dlazy.dask``: Dask arrays and bags (the ``[dask]`` extra).

An edge module: ``import c3dlazy`` does not import it (nor Dask). Everything
lives in :mod:`c3dlazy.integrations.dask`; see there.
"""

from .integrations.dask import (
    analogs,
    camera_masks,
    points,
    read_block,
    residuals,
    summarise,
    validate,
)

__all__ = ["analogs", "camera_masks", "points", "read_block", "residuals", "summarise",
           "validate"]
