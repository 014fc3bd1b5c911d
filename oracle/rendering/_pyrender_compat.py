"""Import pyrender headless on current numpy: pick the OpenGL platform, then patch what numpy 2 removed.

Import pyrender only through :func:`pyrender`; the platform must be chosen
before anything imports ``OpenGL``.

Explicit compatibility measures:

* **Platform.** ``PYOPENGL_PLATFORM`` is honoured when set. Otherwise OSMesa
  (Debian ``libosmesa6``; measured faster) is used when its library loads,
  else EGL (``libegl1 libegl-mesa0 libgl1-mesa-dri``). Without a display,
  pyglet's default would fail with ``NoSuchDisplayException``.
* **PyOpenGL.** pyrender 0.1.45 pins ``PyOpenGL==3.1.0``, whose OSMesa binding
  lacks ``OSMesaCreateContextAttribs``. The toolkit requires PyOpenGL >= 3.1.7
  (3.1.10 measured) and installs pyrender with ``--no-deps``; pip then reports
  the pin conflict, which is harmless.
* **numpy 2.** pyrender's ``Mesh.bounds`` uses ``np.infty``, removed in numpy
  2.0. We restore the alias ``np.infty = np.inf`` when it is missing; it is the
  only removed name pyrender 0.1.45 uses (pyrender/mesh.py).
"""

from __future__ import annotations

import ctypes
import ctypes.util
import os

import numpy as np

__all__ = ["pyrender", "platform", "offscreen_renderer"]

_LIBS = {
    "osmesa": (("libOSMesa.so.8", "libOSMesa.so.6", "libOSMesa.so"), "OSMesa", "libosmesa6"),
    "egl": (("libEGL.so.1", "libEGL.so"), "EGL", "libegl1 libegl-mesa0 libgl1-mesa-dri"),
}

_MODULE = None
_PLATFORM = None


def _loadable(name):
    sonames, short, _ = _LIBS[name]
    found = ctypes.util.find_library(short)
    for so in ((found,) if found else ()) + sonames:
        try:
            ctypes.CDLL(so)
            return True
        except OSError:
            continue
    return False


def _choose_platform():
    env = os.environ.get("PYOPENGL_PLATFORM")
    if env:
        return env
    for name in ("osmesa", "egl"):
        if _loadable(name):
            os.environ["PYOPENGL_PLATFORM"] = name
            return name
    raise RuntimeError(
        "no headless OpenGL platform for pyrender: install OSMesa (Debian package libosmesa6) "
        "or EGL (Debian packages libegl1 libegl-mesa0 libgl1-mesa-dri), or set PYOPENGL_PLATFORM"
    )


def platform():
    """The OpenGL platform pyrender uses in this process ('osmesa', 'egl', or the user's setting)."""
    pyrender()
    return _PLATFORM


def pyrender():
    """Return the ``pyrender`` module, imported headless and patched for numpy 2."""
    global _MODULE, _PLATFORM
    if _MODULE is not None:
        return _MODULE
    _PLATFORM = _choose_platform()
    if not hasattr(np, "infty"):
        # numpy 2 removed the alias; pyrender 0.1.45 still uses it in Mesh.bounds.
        np.infty = np.inf
    try:
        import pyrender as _pr  # deferred: pyrender picks an OpenGL platform on import
    except ImportError as exc:
        pkgs = _LIBS.get(_PLATFORM, (None, None, "libosmesa6 or libegl1 libegl-mesa0 libgl1-mesa-dri"))[2]
        raise RuntimeError(
            f"pyrender cannot start with PYOPENGL_PLATFORM={_PLATFORM}: {exc}. Install pyrender 0.1.45 with "
            f"'pip install --no-deps pyrender==0.1.45' and PyOpenGL>=3.1.7, and the Debian package(s) {pkgs}"
        ) from None
    _MODULE = _pr
    return _pr


def offscreen_renderer(width, height):
    """A pyrender ``OffscreenRenderer``, with a clear error naming the packages when GL cannot start."""
    pr = pyrender()
    try:
        return pr.OffscreenRenderer(int(width), int(height))
    except Exception as exc:  # GL context creation raises many unrelated types
        pkgs = _LIBS.get(_PLATFORM, (None, None, "libosmesa6 or libegl1 libegl-mesa0 libgl1-mesa-dri"))[2]
        raise RuntimeError(
            f"cannot create a headless OpenGL context ({_PLATFORM}): {type(exc).__name__}: {exc}. "
            f"Install the Debian package(s) {pkgs}"
        ) from None
