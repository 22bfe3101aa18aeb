"""The one exception hierarchy the engine raises for problems a user can fix.

The Blender side catches :class:`FacePersonaError` and turns its message into an
operator report; the CLI prints it and exits non-zero.  Messages name the
problem *and* the fix.
"""

from __future__ import annotations


class FacePersonaError(RuntimeError):
    """Base class: a problem with the user's input or environment, with a fix in the message."""


class InputError(FacePersonaError):
    """An input file or argument is unreadable, malformed or out of range."""


class FormatError(FacePersonaError):
    """A persona, motion, checkpoint or analysis file fails validation on load."""


class NoFaceError(FacePersonaError):
    """No usable face was found where one was required."""


class CancelledError(FacePersonaError):
    """A long job was cancelled by the user; the last good result is kept."""


class MissingDependencyError(FacePersonaError):
    """An optional dependency (torch for training, bpy for .blend output) is absent."""
