"""USD (UsdSkel) for RiggedPointAsset: ``save``, ``load``, ``read`` (asset + warnings), ``validate`` and
the writer's settings.

The package's rooms: ``schema`` (prim and ``rigpapr:`` attribute names, constants and the file
layout; every attribute is listed in ``schemas/usd_namespace.md``), ``stage`` (usd-core import,
its errors as FormatError, opening a stage), ``read``, ``write``, ``settings`` (``UsdWriteSettings``
and its presets) and ``check`` (UsdValidation, structural checks and UsdSkel's own skinning compared
with the project's). Imports run one way: schema/stage <- read <- check, and schema/stage/settings
<- write. USD stores row-vector matrices and ``GfQuatf`` as (x, y, z, w): ``schema`` converts, and
nothing else does.
"""

from .check import UsdValidateSettings, usdskel_skinned_points, validate
from .read import UsdReadResult, load, read
from .schema import USD_SUFFIXES
from .settings import PRESETS, UsdWriteSettings, resolve_settings
from .write import save

__all__ = [
    "UsdWriteSettings",
    "UsdValidateSettings",
    "UsdReadResult",
    "PRESETS",
    "USD_SUFFIXES",
    "resolve_settings",
    "save",
    "load",
    "read",
    "validate",
    "usdskel_skinned_points",
]
