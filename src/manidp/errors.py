"""Exceptions raised by manidp. Each message names the bad input and what was expected."""


class ManidpError(Exception):
    """Base class of every error manidp raises on purpose."""


class InvalidInputError(ManidpError, ValueError):
    """An input has a bad value (NaN, inf, out of range, inconsistent with another input)."""


class ShapeError(InvalidInputError):
    """An array has the wrong number of dimensions or the wrong size."""


class NotSPDError(InvalidInputError):
    """A matrix that must be symmetric positive-definite is not (or holds NaN/inf)."""


class NotFittedError(ManidpError, RuntimeError):
    """A model was used before `fit` (or `load`)."""


class FileFormatError(ManidpError, ValueError):
    """A file does not hold what the reader expects (wrong format, missing keys)."""


class FileAccessError(ManidpError, OSError):
    """A path cannot be read or written (missing, a file where a folder is expected, no permission)."""


class ResumeError(InvalidInputError):
    """An output folder holds work that does not match this run (other settings, another task)."""
