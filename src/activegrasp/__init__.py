"""activegrasp: multi-fingered active grasp learning in MuJoCo simulation.

Re-builds "Multi-Fingered Active Grasp Learning" (Lu, Van der Merwe, Hermans, IROS 2020).
"""

import os as _os

from activegrasp._gl import choose_gl_backend as _choose_gl_backend

# MuJoCo picks its OpenGL backend when it is first imported: choose one that loads (or none).
GL_BACKEND = _choose_gl_backend(_os.environ)

__version__ = "0.2.0"
