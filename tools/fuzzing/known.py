"""Defects the fuzz targets found, each with the change that fixes it.

An entry matches a failure by target, exception type and where it was raised (or its message). The
engine then counts the input as ``known <id>`` instead of a crash, so a run stays readable while the
fix is pending; ``tests/fuzz/test_known_issues.py`` keeps one strict-xfail reproduction per entry, so
the entry must be deleted (and the test un-marked) once the fix lands.
"""

from __future__ import annotations

import re
from dataclasses import dataclass


@dataclass(frozen=True)
class KnownIssue:
    id: str
    targets: tuple[str, ...]  # target names (or prefixes ending in '.')
    exc_types: tuple[str, ...]  # exception class names
    summary: str
    fix: str
    where: str | None = None  # substring of "file:line" of the raising frame
    message: str | None = None  # regex searched in str(exc)
    refused: bool = False  # matches a documented refusal (e.g. a library's error the driver must absorb)

    def matches(self, target: str, exc: BaseException, where: str, refused: bool) -> bool:
        if refused != self.refused:
            return False
        if not any(target == t or (t.endswith(".") and target.startswith(t)) for t in self.targets):
            return False
        if type(exc).__name__ not in self.exc_types:
            return False
        if self.where is not None and self.where not in where:
            return False
        return self.message is None or re.search(self.message, str(exc)) is not None


# Every defect found so far is fixed; its reproduction in tests/fuzz/test_known_issues.py now passes
# as a regression test. A new entry: KnownIssue(id=..., targets=(...), exc_types=(...), summary=..., fix=...).
ISSUES: tuple[KnownIssue, ...] = ()


def match(target: str, exc: BaseException, where: str, refused: bool = False) -> KnownIssue | None:
    for issue in ISSUES:
        if issue.matches(target, exc, where, refused):
            return issue
    return None


def by_id(issue_id: str) -> KnownIssue:
    for issue in ISSUES:
        if issue.id == issue_id:
            return issue
    raise KeyError(issue_id)
