"""Offscreen OpenGL for MuJoCo: the backend choice (EGL when a device works, else OSMesa)
and the renderer that draws frames with it.

MuJoCo reads ``MUJOCO_GL`` when it is first imported, so the choice is made before that
(and re-applied if it was imported earlier). Whether EGL has a usable device is probed
through ``ctypes`` on ``libEGL`` itself, without PyOpenGL: the ``EGL_EXT_device_enumeration``
entry points list the devices, and one that initialises a display is enough.
:class:`OffscreenRenderer` keeps one ``mujoco.Renderer`` and remakes it when the frame size
changes.

>>> import os
>>> os.environ.get("MUJOCO_GL") is None or choose_gl() == os.environ["MUJOCO_GL"]
True
"""

from __future__ import annotations

import ctypes
import ctypes.util
import importlib
import os
import sys
from typing import Any

import numpy as np
from numpy.typing import NDArray

from shared_autonomy.errors import ConfigError

_EGL_PLATFORM_DEVICE_EXT = 0x313F
_MAX_DEVICES = 16


def choose_gl() -> str:
    """Pick MuJoCo's offscreen OpenGL backend: EGL with a working device, else OSMesa.

    An explicit ``MUJOCO_GL`` in the environment is kept. MuJoCo reads the variable when it
    is first imported; if it was imported before the choice (by a test runner, or another
    library), its GL-context module is reloaded so the choice still takes effect. Returns
    the backend chosen.
    """
    choice = os.environ.get("MUJOCO_GL")
    if not choice:
        choice = "egl" if _egl_device_available() else "osmesa"
        os.environ["MUJOCO_GL"] = choice
    loaded = sys.modules.get("mujoco.rendering.classic.gl_context")
    if loaded is not None and getattr(loaded, "_MUJOCO_GL", choice) != choice.lower().strip():
        importlib.reload(loaded)
    return choice


def _egl_device_available() -> bool:
    """True when libEGL loads and initialises a display on some EGL device (no PyOpenGL)."""
    lib = _load_egl()
    if lib is None:
        return False
    extensions = _device_extensions(lib)
    if extensions is None:
        return False
    query, display = extensions
    devices = (ctypes.c_void_p * _MAX_DEVICES)()
    count = ctypes.c_int()
    if not query(_MAX_DEVICES, devices, ctypes.byref(count)):
        return False
    pointer = ctypes.POINTER
    lib.eglInitialize.argtypes = [ctypes.c_void_p, pointer(ctypes.c_int), pointer(ctypes.c_int)]
    lib.eglTerminate.argtypes = [ctypes.c_void_p]
    for device in devices[: count.value]:
        handle = display(_EGL_PLATFORM_DEVICE_EXT, device, None)
        major, minor = ctypes.c_int(), ctypes.c_int()
        if handle and lib.eglInitialize(handle, ctypes.byref(major), ctypes.byref(minor)):
            lib.eglTerminate(handle)
            return True
    return False


def _load_egl() -> ctypes.CDLL | None:
    """The system's libEGL, or ``None`` when there is none that loads."""
    name = ctypes.util.find_library("EGL")
    if name is None:
        return None
    try:
        return ctypes.CDLL(name)
    except OSError:
        return None


def _device_extensions(lib: ctypes.CDLL) -> tuple[Any, Any] | None:
    """``eglQueryDevicesEXT`` and ``eglGetPlatformDisplayEXT``, or ``None`` if either is absent."""
    lookup = lib.eglGetProcAddress
    lookup.restype, lookup.argtypes = ctypes.c_void_p, [ctypes.c_char_p]
    query_address = lookup(b"eglQueryDevicesEXT")
    display_address = lookup(b"eglGetPlatformDisplayEXT")
    if not query_address or not display_address:
        return None
    pointer = ctypes.POINTER
    query = ctypes.CFUNCTYPE(
        ctypes.c_uint, ctypes.c_int, pointer(ctypes.c_void_p), pointer(ctypes.c_int)
    )(query_address)
    display = ctypes.CFUNCTYPE(
        ctypes.c_void_p, ctypes.c_uint, ctypes.c_void_p, pointer(ctypes.c_int)
    )(display_address)
    return query, display


class OffscreenRenderer:
    """Frames of a compiled model from one of its cameras, drawn offscreen.

    Args:
        mj: the ``mujoco`` module.
        model: the compiled ``mujoco.MjModel``.
    """

    def __init__(self, mj: Any, model: Any) -> None:
        self._mj, self.model = mj, model
        self._renderer: Any = None

    def frame(self, data: Any, width: int, height: int, camera: str) -> NDArray[np.uint8]:
        """An RGB frame ``(height, width, 3)`` of ``data`` seen from ``camera``.

        Raises:
            ConfigError: the size exceeds the model's offscreen buffer, or no OpenGL
                backend works with the current ``MUJOCO_GL``.
        """
        limit = self.model.vis.global_
        if not (0 < width <= limit.offwidth and 0 < height <= limit.offheight):
            raise ConfigError(
                f"render({width}, {height}): the offscreen buffer holds at most "
                f"{limit.offwidth}x{limit.offheight}; raise JacoConfig.image_width/height"
            )
        choose_gl()
        renderer = self._renderer
        if renderer is None or (renderer.width, renderer.height) != (width, height):
            self.close()
            try:
                renderer = self._mj.Renderer(self.model, height=height, width=width)
            except Exception as error:  # the GL backend raises several unrelated types
                raise ConfigError(
                    f"offscreen rendering failed with MUJOCO_GL={os.environ.get('MUJOCO_GL')!r}"
                    f" ({error}); install libegl1 or libosmesa6 (Debian), or set MUJOCO_GL"
                ) from None
            self._renderer = renderer
        renderer.update_scene(data, camera=camera)
        return np.asarray(renderer.render(), dtype=np.uint8).copy()

    def close(self) -> None:
        """Free the GL context (a later :meth:`frame` makes a new one)."""
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
