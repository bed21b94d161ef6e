"""ManiDP: manipulability-aware diffusion policy for posture-dependent bimanual manipulation."""

from manidp.errors import InvalidInputError, ManidpError, NotSPDError, ShapeError

__version__ = "0.1.0"

__all__ = ["InvalidInputError", "ManidpError", "NotSPDError", "ShapeError", "__version__"]
