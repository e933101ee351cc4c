"""The fuzz engine: run a target over N seeded inputs, classify every outcome, keep failing examples.

More in ``docs/modules.md`` (section ``tools.fuzzing.engine``).
"""

from __future__ import annotations

import random
import shutil
import signal
import tempfile
import threading
import time
import traceback
from collections import Counter
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from tools.fuzzing import known as known_issues


class Violation(AssertionError):
    """A parser answered, but broke its contract (wrong value, impossible answer)."""


class Inherent(Exception):  # noqa: N818 - an outcome, not an error of the code under test
    """The input defeats the protocol itself (e.g. a CRC collision); raised by a target's check."""


class _Timeout(BaseException):
    """Raised by the alarm handler inside a case that ran too long (a BaseException: not swallowed)."""


class Target:
    """One parser under fuzz. Subclasses set ``name``, ``allowed`` and implement ``generate``/``run``.

    ``generate(rng)`` returns one input (any object with a useful ``repr``); ``run(case)`` feeds it to
    the parser and returns a short label of what was accepted, or raises: one of ``allowed``
    (documented refusal), :class:`Inherent`, or :class:`Violation`. ``close()`` releases resources.
    """

    name: str = "target"
    group: str = "wire"
    description: str = ""
    allowed: tuple[type[BaseException], ...] = ()
    min_timeout_s: float = 0.0  # the per-input time limit is at least this (for inputs that run long on purpose)

    def generate(self, rng: random.Random) -> Any:
        raise NotImplementedError

    def run(self, case: Any) -> str:
        raise NotImplementedError

    def describe(self, case: Any) -> str:
        text = repr(case)
        return text if len(text) <= 400 else text[:400] + "..."

    def close(self) -> None:
        pass


class FileTarget(Target):
    """A target that parses files: each instance works in a temporary folder of its own."""

    group = "file"

    def __init__(self) -> None:
        self.tmp = Path(tempfile.mkdtemp(prefix=f"fuzz-{self.name}-"))

    def close(self) -> None:
        shutil.rmtree(self.tmp, ignore_errors=True)


def write_bytes(path: Path, data: bytes) -> None:
    path.write_bytes(data)


@dataclass
class Failure:
    outcome: str
    case: str
    detail: str


@dataclass
class TargetResult:
    name: str
    group: str
    description: str
    inputs: int = 0
    seconds: float = 0.0
    outcomes: Counter = field(default_factory=Counter)
    failures: list[Failure] = field(default_factory=list)
    known: dict[str, known_issues.KnownIssue] = field(default_factory=dict)
    setup_error: str | None = None

    def count(self, kind: str) -> int:
        return sum(n for label, n in self.outcomes.items() if label.split(":", 1)[0].split(" ", 1)[0] == kind)

    @property
    def n_failures(self) -> int:
        return self.count("VIOLATION") + self.count("CRASH") + self.count("HANG")

    def ok(self, strict: bool = False) -> bool:
        return self.setup_error is None and self.n_failures == 0 and (not strict or self.count("known") == 0)

    def to_dict(self) -> dict:
        return {
            "name": self.name,
            "group": self.group,
            "description": self.description,
            "inputs": self.inputs,
            "seconds": round(self.seconds, 3),
            "outcomes": dict(sorted(self.outcomes.items())),
            "failures": [f.__dict__ for f in self.failures],
            "known": sorted(self.known),
            "setup_error": self.setup_error,
        }


def _exc_where(exc: BaseException) -> str:
    """``file:line`` of the innermost frame of the traceback (where the exception was raised)."""
    tb = traceback.extract_tb(exc.__traceback__)
    if not tb:
        return "?"
    fr = tb[-1]
    path = fr.filename
    for marker in ("/site-packages/", "/work/main/"):
        if marker in path:
            path = path.split(marker, 1)[1]
    return f"{path}:{fr.lineno}"


def _on_alarm(signum, frame) -> None:  # noqa: ARG001 - signal handler signature
    raise _Timeout()


def run_target(
    target: Target,
    n: int,
    seed: int = 0,
    *,
    timeout_s: float = 5.0,
    max_seconds: float | None = None,
    keep_failures: int = 5,
    progress: Callable[[int], None] | None = None,
) -> TargetResult:
    """Feed ``n`` inputs (fewer if ``max_seconds`` runs out) to ``target``; classify each outcome."""
    res = TargetResult(target.name, target.group, target.description)
    rng = random.Random(f"{target.name}/{seed}")
    # a target whose inputs may legitimately run long (a whole command in a subprocess) says so
    timeout_s = max(timeout_s, float(getattr(target, "min_timeout_s", 0.0))) if timeout_s > 0 else timeout_s
    use_alarm = threading.current_thread() is threading.main_thread() and timeout_s > 0
    old_handler = None
    old_timer = (0.0, 0.0)
    if use_alarm:
        old_timer = signal.setitimer(signal.ITIMER_REAL, 0)
        old_handler = signal.signal(signal.SIGALRM, _on_alarm)
    t_start = time.perf_counter()
    try:
        for i in range(n):
            if max_seconds is not None and time.perf_counter() - t_start > max_seconds:
                break
            try:
                case = target.generate(rng)
            except Exception as exc:  # a broken generator is a bug of the target, reported as such
                res.setup_error = f"generator failed: {type(exc).__name__}: {exc}"
                break
            label, detail = _one(target, case, use_alarm, timeout_s, res)
            res.inputs += 1
            res.outcomes[label] += 1
            if detail is not None and len(res.failures) < keep_failures:
                res.failures.append(Failure(label, target.describe(case), detail))
            if progress is not None:
                progress(i)
    finally:
        if use_alarm:
            signal.setitimer(signal.ITIMER_REAL, 0)
            signal.signal(signal.SIGALRM, old_handler)
            if old_timer[0] > 0:
                remaining = max(0.001, old_timer[0] - (time.perf_counter() - t_start))
                signal.setitimer(signal.ITIMER_REAL, remaining, old_timer[1])
        res.seconds = time.perf_counter() - t_start
    return res


def _one(target: Target, case: Any, use_alarm: bool, timeout_s: float, res: TargetResult) -> tuple[str, str | None]:
    """(outcome label, failure detail or None) for one input."""
    try:
        if use_alarm:
            signal.setitimer(signal.ITIMER_REAL, timeout_s)
        try:
            label = target.run(case)
        finally:
            if use_alarm:
                signal.setitimer(signal.ITIMER_REAL, 0)
        return f"accepted: {label}", None
    except _Timeout:
        return "HANG", f"no answer within {timeout_s} s"
    except Inherent as exc:
        return f"inherent: {exc}", None
    except Violation as exc:
        issue = known_issues.match(target.name, exc, _exc_where(exc))
        if issue is not None:
            res.known[issue.id] = issue
            return f"known {issue.id}: {type(exc).__name__}", None
        return f"VIOLATION: {_first_line(exc)}", f"{exc}"
    except target.allowed as exc:
        issue = known_issues.match(target.name, exc, _exc_where(exc), refused=True)
        if issue is not None:
            res.known[issue.id] = issue
            return f"known {issue.id}: {type(exc).__name__}", None
        return f"refused: {type(exc).__name__}", None
    except Exception as exc:
        where = _exc_where(exc)
        issue = known_issues.match(target.name, exc, where)
        if issue is not None:
            res.known[issue.id] = issue
            return f"known {issue.id}: {type(exc).__name__}", None
        detail = "".join(traceback.format_exception(type(exc), exc, exc.__traceback__)[-6:])
        return f"CRASH: {type(exc).__name__} at {where}", detail


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    line = text[0] if text else type(exc).__name__
    return line if len(line) <= 90 else line[:87] + "..."


# ---------------------------------------------------------------------------------------------
# reporting


def summary_table(results: Iterable[TargetResult]) -> str:
    """One line per target: inputs tried and the count of each outcome class."""
    rows = [("target", "inputs", "accepted", "refused", "inherent", "known", "failures", "s")]
    for r in results:
        rows.append((
            r.name if r.setup_error is None else f"{r.name} (SETUP FAILED)",
            str(r.inputs), str(r.count("accepted")), str(r.count("refused")), str(r.count("inherent")),
            str(r.count("known")), str(r.n_failures), f"{r.seconds:.1f}",
        ))
    return _format(rows, right=range(1, 8))


def outcome_table(results: Iterable[TargetResult], max_rows_per_target: int = 12) -> str:
    """Every outcome label per target with its count (the most frequent first)."""
    rows = [("target", "outcome", "count")]
    for r in results:
        items = r.outcomes.most_common()
        shown = items[:max_rows_per_target]
        for label, count in shown:
            rows.append((r.name, label, str(count)))
        if len(items) > len(shown):
            rest = sum(c for _, c in items[len(shown):])
            rows.append((r.name, f"({len(items) - len(shown)} more outcome labels)", str(rest)))
    return _format(rows, right=(2,))


def _format(rows: list[tuple[str, ...]], right: Iterable[int]) -> str:
    right = set(right)
    widths = [max(len(row[i]) for row in rows) for i in range(len(rows[0]))]
    out = []
    for k, row in enumerate(rows):
        cells = [c.rjust(w) if i in right else c.ljust(w) for i, (c, w) in enumerate(zip(row, widths, strict=True))]
        out.append("  ".join(cells).rstrip())
        if k == 0:
            out.append("  ".join("-" * w for w in widths))
    return "\n".join(out)
