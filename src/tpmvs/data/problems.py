"""What a scene check finds: :class:`Problem` records and the reporter that either
collects them (``validate_scene``) or raises the first error (``load_scene``).

One reader serves both, so that ``tpmvs validate`` and ``load_scene`` can never
disagree about what a valid scene is.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from tpmvs.errors import SceneError

ERROR = "error"
WARNING = "warning"


@dataclass(frozen=True)
class Problem:
    """One fault of a scene folder.

    Attributes:
        path: the offending file or folder.
        fault: what is wrong, as a sentence fragment.
        severity: ``"error"`` (the scene cannot be used) or ``"warning"``
            (usable, but probably not what was meant).
    """

    path: Path
    fault: str
    severity: str = ERROR

    def __str__(self) -> str:
        return f"{self.path}: {self.fault}"


class Reporter:
    """Collects problems, or raises :class:`~tpmvs.errors.SceneError` at the first
    error when ``strict``.

    Readers call :meth:`error` and carry on with what they can still read, so in
    collecting mode one pass finds every problem of a folder.
    """

    def __init__(self, strict: bool) -> None:
        self.strict = strict
        self.problems: list[Problem] = []

    def error(self, path: str | Path, fault: str) -> None:
        if self.strict:
            raise SceneError(path, fault)
        self.problems.append(Problem(Path(path), fault, ERROR))

    def warn(self, path: str | Path, fault: str) -> None:
        self.problems.append(Problem(Path(path), fault, WARNING))

    @property
    def n_errors(self) -> int:
        return sum(p.severity == ERROR for p in self.problems)
