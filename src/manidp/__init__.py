"""ManiDP: manipulability-aware diffusion policy for posture-dependent bimanual manipulation."""

import os

# offscreen rendering without a display; set before mujoco is first imported (users may override)
os.environ.setdefault("MUJOCO_GL", "egl")

from manidp.errors import InvalidInputError, ManidpError, NotSPDError, ShapeError

__version__ = "0.1.0"

__all__ = ["InvalidInputError", "ManidpError", "NotSPDError", "ShapeError", "__version__"]
