"""Exceptions raised by magchain.

``InputError`` is raised by the validated data classes (robots, scenes) when a value is wrong; it
names the offending key. ``SceneError`` is the same failure seen from a scene file: it also names
the file. The command line turns both into a one-line message and exit status 2.
"""

from __future__ import annotations

__all__ = ["InputError", "MagchainError", "SceneError", "SolverError"]


class MagchainError(Exception):
    """Base class of every error magchain raises on purpose."""


class InputError(MagchainError, ValueError):
    """A value given to magchain is missing, of the wrong type or out of range.

    Parameters
    ----------
    key : str
        Dotted name of the offending key, e.g. ``"robot.sphere_diameter"``.
    message : str
        What is wrong, e.g. ``"must be > 0; instead received -1.0"``.
    """

    def __init__(self, key: str, message: str) -> None:
        self.key = key
        self.message = message
        super().__init__(f"{key}: {message}" if key else message)

    def within(self, prefix: str) -> InputError:
        """The same error with ``prefix.`` put in front of its key."""
        key = f"{prefix}.{self.key}" if self.key else prefix
        return InputError(key, self.message)

    def in_file(self, path: str) -> SceneError:
        """The same error found in the file ``path``."""
        return SceneError(path, self.key, self.message)


class SceneError(InputError):
    """An ``InputError`` found in a scene file; the message names the file and the key."""

    def __init__(self, path: str, key: str, message: str) -> None:
        self.path = path
        InputError.__init__(self, key, message)
        Exception.__init__(self, f"{path}: {key}: {message}" if key else f"{path}: {message}")

    def in_file(self, path: str) -> SceneError:
        """This error: it already names the file it was found in."""
        return self


class SolverError(MagchainError):
    """A solver could not be built or run (not: did not converge, which is a result)."""
