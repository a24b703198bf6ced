"""Choose MuJoCo's OpenGL backend before ``mujoco`` is first imported (pictures are optional).

MuJoCo reads ``MUJOCO_GL`` once, at import, and ``import mujoco`` itself fails when the backend it
names cannot load (``osmesa`` without libOSMesa raises ``AttributeError``). So the package picks
one that loads: a user's ``MUJOCO_GL`` always wins; else ``egl`` when libEGL and an OpenGL library
load, then ``osmesa`` when libOSMesa loads; else ``disable``, with which MuJoCo imports and simulates
normally and every command skips its pictures and says so (ray-cast depth needs no GL).
"""

from __future__ import annotations

import ctypes
import ctypes.util
from collections.abc import Callable, MutableMapping

# shared libraries each backend needs, by soname, with a fallback looked up by ctypes.util
_NEEDS = {
    "egl": (("libEGL.so.1", "EGL"), ("libOpenGL.so.0", "OpenGL", "libGL.so.1", "GL")),
    "osmesa": (("libOSMesa.so.8", "libOSMesa.so", "OSMesa"),),
}
PREFERENCE = ("egl", "osmesa")


def _loads(*names: str) -> bool:
    """True when one of the sonames (or ``ctypes.util`` library names) can be loaded."""
    for name in names:
        path = name if ".so" in name else ctypes.util.find_library(name)
        if not path:
            continue
        try:
            ctypes.CDLL(path)
        except OSError:
            continue
        return True
    return False


def backend_loads(backend: str) -> bool:
    """Whether the shared libraries that MuJoCo's ``backend`` needs load on this machine."""
    return all(_loads(*alternatives) for alternatives in _NEEDS[backend])


NOTE: list[str] = []
"""Why pictures are off, when the user's ``MUJOCO_GL`` named a backend that does not load here."""


def choose_gl_backend(environ: MutableMapping[str, str], loads: Callable[[str], bool] = backend_loads) -> str:
    """Set ``environ["MUJOCO_GL"]`` and return the backend in force.

    A user's value is kept, except an ``egl`` or ``osmesa`` whose libraries do not load: that would
    make ``import mujoco`` fail, so it becomes ``disable`` (and :data:`NOTE` says why)."""
    user = environ.get("MUJOCO_GL", "").strip().lower()
    if user:
        if user in _NEEDS and not loads(user):
            NOTE.append(f"MUJOCO_GL={user} was asked for, but its GL library does not load here")
            environ["MUJOCO_GL"] = "disable"
        return environ["MUJOCO_GL"]
    chosen = next((b for b in PREFERENCE if loads(b)), "disable")
    environ["MUJOCO_GL"] = chosen
    if chosen == "egl":
        environ.setdefault("PYOPENGL_PLATFORM", "egl")
    elif chosen == "osmesa":
        environ.setdefault("PYOPENGL_PLATFORM", "osmesa")
    return chosen
