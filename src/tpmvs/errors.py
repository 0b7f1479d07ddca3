"""Exceptions that tpmvs raises for bad input.

Every user-facing error says *what* is wrong and *where* (argument name or file
path), so that a user never has to read a traceback from inside NumPy.
"""

from __future__ import annotations

from pathlib import Path


class TpmvsError(Exception):
    """Base class of every error tpmvs raises on purpose."""


class InputError(TpmvsError, ValueError):
    """An argument has the wrong shape, type or value.

    Args:
        name: the argument's name, e.g. ``"angles_rad"``.
        fault: what is wrong with it, as a sentence fragment.
    """

    def __init__(self, name: str, fault: str) -> None:
        self.name = name
        self.fault = fault
        super().__init__(f"{name}: {fault}")


class SceneError(TpmvsError):
    """A file of a scene or capture folder is missing or malformed.

    Args:
        path: the offending file (or folder).
        fault: what is wrong with it.
    """

    def __init__(self, path: str | Path, fault: str) -> None:
        self.path = Path(path)
        self.fault = fault
        super().__init__(f"{self.path}: {fault}")


class WriteError(SceneError, OSError):
    """A file or folder could not be written (a full disk, a file-size limit).

    A :class:`SceneError` naming the destination, and an :class:`OSError` too,
    so that code catching operating-system faults still catches it.
    """
