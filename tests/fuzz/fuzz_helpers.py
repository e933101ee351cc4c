"""Helpers for the fuzz tests: run a target at CI size and report what went wrong in one message.

(A plain module, not a conftest: ``from conftest import ...`` would be ambiguous with the suite's own.)"""

from __future__ import annotations

import logging

from tools.fuzzing import engine


def run_ci(target_cls, n: int, seed: int = 0, timeout_s: float = 20.0, **attrs) -> engine.TargetResult:
    for k, v in attrs.items():
        setattr(target_cls, k, v)
    target = target_cls()
    previous = logging.root.manager.disable
    logging.disable(logging.CRITICAL)  # refusals are logged by the parsers; thousands of lines help nobody
    try:
        return engine.run_target(target, n, seed, timeout_s=timeout_s)
    finally:
        logging.disable(previous)
        target.close()


def explain(r: engine.TargetResult) -> str:
    lines = [f"{r.name}: {r.inputs} inputs, outcomes {dict(r.outcomes)}"]
    if r.setup_error:
        lines.append(f"setup: {r.setup_error}")
    for f in r.failures:
        lines.append(f"{f.outcome}\n  input: {f.case}\n  {f.detail}")
    return "\n".join(lines)
