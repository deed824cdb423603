"""What counts as a user's mistake (exit 2, one line) and what is a bug in usdhand (exit 3).

No heavy imports: the CLI classifies errors with this module whatever was loaded.
"""
from __future__ import annotations


class UsdhandError(ValueError):
    """The base of every error usdhand raises on purpose: a mistake in what the user gave it
    (a file, an argument, where an output goes). The message names the file, prim, attribute
    or option, and the CLI prints it as one line with exit 2."""


class OutputError(UsdhandError):
    """An output that cannot be written: not a regular file, a full disk, a failed save.
    The message names the output."""


class RigError(UsdhandError):
    """A rig that cannot be used; the message names the prim or attribute."""


class TrackingError(UsdhandError):
    """A hand-tracking recording that cannot be used (a bad file, a wrong handedness): the
    message names the file, the frame (its index and time) and the joint."""


def is_user_error(exc: BaseException) -> bool:
    """True for the errors a user can cause: :class:`UsdhandError` (every input error usdhand
    raises: ``UsdInputError``, ``RigError``, ``PoseError``, ``GltfError``, ``CreaseError``,
    ``ConfinementError``, ``OutputError``, ``TrackingError``, each with a message naming the
    input); ``OSError`` (paths, permissions, disks, a missing renderer); ``MemoryError`` after
    the bounds (a job too big for this machine). Anything else (a plain ``ValueError``,
    ``TypeError``, an unmapped ``pxr.Tf.ErrorException``, ...) is a bug in usdhand."""
    return isinstance(exc, (UsdhandError, OSError, MemoryError))
