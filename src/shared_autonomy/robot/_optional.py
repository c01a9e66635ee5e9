"""Import the optional ``robot`` extra (mujoco, ruckig, dm-control) only when it is used."""

from __future__ import annotations

import importlib
from types import ModuleType

from shared_autonomy.errors import DependencyNotInstalled

ROBOT_EXTRA = ("mujoco", "ruckig", "dm_control")
"""Import names of the packages the MuJoCo backend needs."""


def require(module: str) -> ModuleType:
    """Import ``module`` from the ``robot`` extra, or explain how to install it.

    Raises:
        DependencyNotInstalled: the package is not installed (the message names the extra).
    """
    try:
        return importlib.import_module(module)
    except ImportError as error:
        raise DependencyNotInstalled(
            f"the optional package {module!r} (backend 'mujoco')", "robot", detail=str(error)
        ) from None
