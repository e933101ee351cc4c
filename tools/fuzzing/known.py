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


ISSUES: tuple[KnownIssue, ...] = (
    KnownIssue(
        id="PC-1",
        targets=("slcan.host",),
        exc_types=("SlcanWedged",),
        summary="python-can 4.6.1 slcan: one non-UTF-8 byte from the adapter wedges the receive path for good "
        "(every later recv raises CanOperationError); a JointBus over SLCAN then faults and recover() cannot succeed",
        fix="drivers/can_joints/bus.py JointBus._recover(): if the bus reported receive errors since the fault "
        "(stats['receive_errors'] grew), reopen the python-can bus before waiting for fresh data: "
        "`self._shutdown_bus(); self._bus = None; self._open_bus()` where _open_bus() is the can.Bus(...) + "
        "Notifier part of _open(). Upstream (python-can slcanBus._read): clear self._buffer before decoding, "
        "e.g. `string = self._buffer.decode(errors='replace'); self._buffer.clear()`.",
    ),
)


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
