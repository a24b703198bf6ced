"""activegrasp: multi-fingered active grasp learning in MuJoCo simulation.

Re-builds "Multi-Fingered Active Grasp Learning" (Lu, Van der Merwe, Hermans, IROS 2020).
"""

import os as _os

# MuJoCo picks its OpenGL backend when it is first imported; pictures are optional and headless.
_os.environ.setdefault("MUJOCO_GL", "egl" if _os.path.exists("/dev/nvidia0") else "osmesa")

__version__ = "0.1.0"
