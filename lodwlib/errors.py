"""Exception hierarchy of lodwlib.

Every error raised on purpose by lodwlib derives from :class:`LodwError`, so a
caller can catch the library's errors in one place.  Invalid arguments raise
:class:`InvalidInputError`, which is also a :class:`ValueError`.  Results that
are returned but deserve attention (a library query clamped to its grid)
also emit a :class:`LodwWarning`.
"""

from __future__ import annotations

__all__ = ["BuildError", "InvalidInputError", "LibraryError", "LodwError", "LodwWarning"]


class LodwError(Exception):
    """Base class of all lodwlib errors."""


class InvalidInputError(LodwError, ValueError):
    """An argument is malformed (shape, NaN/inf) or outside its accepted range.

    The message names the argument and the accepted range.
    """


class LibraryError(LodwError):
    """A LODW library file is missing, unreadable or inconsistent."""


class BuildError(LodwError):
    """A library build stopped (a cell raised, a worker died, or an output would be overwritten).

    Cells finished before the stop are kept as checkpoints for ``--resume``.
    """


class LodwWarning(UserWarning):
    """A result was returned but is doubtful (e.g. a library query clamped to its grid, or waypoints below
    the ground).  Filter it with ``warnings.simplefilter("ignore", LodwWarning)``."""
