"""Problems found in a user's dataset files, collected instead of raised.

Dataset tools walk thousands of files; one bad label line must not stop the run. Readers therefore
return the good part of a file together with a list of :class:`Issue` (file, line, what is wrong),
the run goes on, and the command's exit code says whether anything was skipped.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

from cropline.errors import InputError

#: Severity of an issue: an ``error`` means data was skipped or is wrong; a ``warning`` is legal but suspicious
#: (an image without a label file is a background image to YOLO, but usually a forgotten label).
ERROR = "error"
WARNING = "warning"


@dataclass(frozen=True)
class Issue:
    """One problem in one file.

    Attributes:
        kind: short stable code, e.g. ``"field-count"``, ``"negative-size"``, ``"truncated-image"``.
        message: what is wrong and, where it helps, what was expected.
        path: the file the problem is in.
        line: 1-based line in that file, ``None`` when the problem is the whole file.
        severity: :data:`ERROR` or :data:`WARNING`.
    """

    kind: str
    message: str
    path: str
    line: int | None = None
    severity: str = ERROR

    def __str__(self) -> str:
        where = self.path if self.line is None else f"{self.path}:{self.line}"
        return f"{where}: {self.severity}: {self.message} [{self.kind}]"

    def to_error(self) -> InputError:
        """The same problem as an exception, for callers that want the strict behaviour."""
        return InputError(f"{self.message} [{self.kind}]", path=self.path, line=self.line)


def make_issue(kind: str, message: str, path: str | Path, line: int | None = None,
               severity: str = ERROR) -> Issue:
    return Issue(kind=kind, message=message, path=str(path), line=line, severity=severity)


def count_errors(issues: Iterable[Issue]) -> int:
    return sum(1 for issue in issues if issue.severity == ERROR)


def raise_first(issues: Iterable[Issue]) -> None:
    """Raise the first error-level issue as an :class:`~cropline.errors.InputError`, if there is one."""
    for issue in issues:
        if issue.severity == ERROR:
            raise issue.to_error()
