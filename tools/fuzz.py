"""``fuzz``: bad input tried in bulk on every parser, with the count of inputs and a table of outcomes.

More in ``docs/modules.md`` (section ``tools.fuzz``).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from tools.logsetup import init_logging


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="fuzz", description=__doc__.splitlines()[0])
    p.add_argument("--n", type=int, default=10_000, help="inputs per target (default 10000)")
    p.add_argument("--seed", type=int, default=0, help="seed of the input streams (default 0)")
    p.add_argument("--targets", default=None, help="comma-separated target names or group prefixes (default all)")
    p.add_argument("--timeout-s", type=float, default=10.0, help="per-input time limit before a HANG (default 10)")
    p.add_argument("--max-seconds", type=float, default=None, help="stop a target after this long (s)")
    p.add_argument("--json", type=Path, default=None, help="also write the results as JSON")
    p.add_argument("--strict", action="store_true", help="known defects count as failures")
    p.add_argument("--list", action="store_true", help="list the targets and exit")
    p.add_argument("--examples", type=int, default=3, help="failing examples printed per target (default 3)")
    return p


def main(argv: list[str] | None = None) -> int:
    init_logging()
    args = build_parser().parse_args(argv)
    if args.n < 1:
        print("fuzz: --n must be >= 1", file=sys.stderr)
        return 2
    if args.timeout_s <= 0:
        print("fuzz: --timeout-s must be > 0", file=sys.stderr)
        return 2
    import logging

    from tools.fuzzing import engine, registry

    # the parsers log every refusal at debug/warning level; a bulk run wants the table only
    logging.getLogger().setLevel(logging.CRITICAL)
    try:
        chosen = registry.select([t.strip() for t in args.targets.split(",") if t.strip()] if args.targets else None)
    except KeyError as exc:
        print(f"fuzz: {exc.args[0]}", file=sys.stderr)
        return 2
    if args.list:
        for name, cls in chosen.items():
            print(f"{name:22s} {cls.description}")
        return 0
    results = []
    t0 = time.perf_counter()
    for name, cls in chosen.items():
        try:
            target = cls()
        except Exception as exc:  # a target that cannot start is reported, the others still run
            r = engine.TargetResult(name, cls.group, cls.description, setup_error=f"{type(exc).__name__}: {exc}")
            results.append(r)
            print(f"{name}: cannot start ({r.setup_error})", file=sys.stderr)
            continue
        try:
            r = engine.run_target(target, args.n, args.seed, timeout_s=args.timeout_s, max_seconds=args.max_seconds)
        finally:
            target.close()
        results.append(r)
        print(f"{name:22s} {r.inputs:>8d} inputs  {r.n_failures:>4d} failures  {r.seconds:7.1f} s", file=sys.stderr)
    print(engine.summary_table(results))
    print()
    print(engine.outcome_table(results))
    known = {}
    for r in results:
        known.update(r.known)
    if known:
        print()
        print("known defects hit (see tools/fuzzing/known.py for the fix of each):")
        for issue in known.values():
            print(f"  {issue.id}: {issue.summary}")
    failing = [r for r in results if r.failures]
    if failing:
        print()
        print("failing examples:")
        for r in failing:
            for f in r.failures[: args.examples]:
                print(f"  [{r.name}] {f.outcome}\n    input: {f.case}\n    " + f.detail.strip().replace("\n", "\n    "))
    total = sum(r.inputs for r in results)
    print()
    print(f"{total} inputs over {len(results)} targets in {time.perf_counter() - t0:.1f} s")
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps({"seed": args.seed, "n": args.n, "targets": [r.to_dict() for r in results]},
                                        indent=2))
    return 0 if all(r.ok(args.strict) for r in results) else 1


if __name__ == "__main__":
    sys.exit(main())
