"""``bench all``: every benchmark subcommand, then ONE table and ``bench.json``.

More in ``docs/modules.md`` (section ``tools.benchmarks.summary``).
"""

from __future__ import annotations

import argparse
import json
import math
import re
import time
import traceback
from pathlib import Path

from tools.benchmarks.results import write_json

# lighter settings of the slowest benchmarks for `bench all --quick` (applied when the option exists)
QUICK: dict[str, dict[str, object]] = {
    "learning": {"paper_runs": 3, "best_seeds": 1},
    "sim": {"sizes": "250", "test_samples": 100, "render_pairs": 2, "paper_runs": 1},
    "drivers": {"can_duration": 3.0, "pairs": 500},
    "collect": {"samples": 60, "seeds": "1"},
    "reach": {"trials": 2, "samples": 250, "moving_trials": 0, "unreachable_trials": 0},
    "peers": {"instances": 2},
}

_BARE = re.compile(r"^\s*[-+]?\d+(\.\d+)?\s*$")
_CLAUSE = re.compile(r"(<=|>=|==|<|>)\s*([-+]?\d+(?:\.\d+)?(?:[eE][-+]?\d+)?)\s*(x\b)?")


def goal_met(goal: str, ours: object, baseline: object) -> bool | None:
    """True / False when the goal text has a checkable clause, else None."""
    if not isinstance(goal, str) or not _is_num(ours):
        return None
    verdicts = []
    for clause in goal.split(","):
        m = _CLAUSE.search(clause)
        if not m and _BARE.match(clause):  # a bare number ("0") is the value expected
            m = _CLAUSE.search("== " + clause.strip())
        if not m:
            continue
        op, num, is_ratio = m.group(1), float(m.group(2)), bool(m.group(3))
        if is_ratio:
            if not (_is_num(baseline) and baseline):
                continue
            value = float(ours) / float(baseline)
        else:
            value = float(ours)
        verdicts.append({"<=": value <= num, ">=": value >= num, "==": value == num, "<": value < num,
                         ">": value > num}[op])
    return all(verdicts) if verdicts else None


def _is_num(v: object) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def _sub_args(name: str, mod, args: argparse.Namespace) -> argparse.Namespace:
    parser = argparse.ArgumentParser(prog=f"bench {name}")
    mod.add_arguments(parser)
    sub = parser.parse_args([])  # every option has a usable default (e.g. learning's --data)
    sub.out = args.out
    sub.quick = args.quick
    if args.quick:
        for key, value in QUICK.get(name, {}).items():
            if hasattr(sub, key):
                setattr(sub, key, value)
    return sub


def geometric_latency_us(reps: int = 300) -> dict:
    """Per-estimate cost of the nominal triangulation (``GeometricLocaliser``), one vector at a time."""
    import numpy as np

    from calibrationless.features import PRESETS
    from calibrationless.geometry import GeometricLocaliser

    loc = GeometricLocaliser.nominal()
    s = PRESETS["paper"]
    lo, hi = np.array(s.feature_min), np.array(s.feature_max)
    one = (lo + 0.5 * (hi - lo))[None, :]
    loc.predict(one)
    best = math.inf
    for _ in range(5):
        t0 = time.perf_counter()
        for _ in range(reps):
            loc.predict(one)
        best = min(best, (time.perf_counter() - t0) / reps)
    batch = np.repeat(one, 10_000, axis=0)
    t0 = time.perf_counter()
    loc.predict(batch)
    batch_s = time.perf_counter() - t0
    return {"geometric_us_per_estimate": best * 1e6, "geometric_batch_10k_ms": batch_s * 1e3}


def _rows_for(name: str, mod, result: dict, extra: dict) -> list[tuple]:
    if isinstance(result.get("skipped"), str):  # the benchmark could not run here (e.g. no dataset)
        return [(f"{name}", "skipped", "-", result["skipped"])]
    rows = list(getattr(mod, "summary_rows", lambda r: [])(result))
    if name == "learning" and "geometric_us_per_estimate" in extra:
        out = []
        for row in rows:
            fig, ours, base, goal = row[:4]
            if fig.startswith("runtime per estimate"):
                fig = f"{fig} vs triangulation"
                base = extra["geometric_us_per_estimate"]
            out.append((fig, ours, base, goal))
        rows = out
    return rows


def run_all(args: argparse.Namespace, mods: dict) -> int:
    t_all = time.perf_counter()
    results: dict[str, dict] = {}
    seconds: dict[str, float] = {}
    errors: dict[str, str] = {}
    for name, mod in mods.items():
        t0 = time.perf_counter()
        print(f"==== bench {name}{' --quick' if args.quick else ''}", flush=True)
        try:
            results[name] = mod.run(_sub_args(name, mod, args))
            write_json(args.out, mod.NAME, results[name])
        except Exception as exc:  # one broken benchmark must not hide the others
            errors[name] = f"{type(exc).__name__}: {exc}"
            print(f"bench {name} failed: {errors[name]}\n{traceback.format_exc(limit=3)}", flush=True)
        seconds[name] = time.perf_counter() - t0
    extra: dict = {}
    try:
        extra.update(geometric_latency_us())
    except Exception as exc:  # the baseline is a figure like the others: report it missing
        errors["geometric baseline"] = f"{type(exc).__name__}: {exc}"

    table = []
    for name, mod in mods.items():
        if name in errors:
            table.append({"benchmark": name, "figure": f"{name} benchmark", "ours": "FAILED", "baseline": None,
                          "ratio": None, "goal": errors[name], "met": False})
            continue
        try:
            rows = _rows_for(name, mod, results[name], extra)
        except Exception as exc:
            rows = [(f"{name} summary", "FAILED", None, f"{type(exc).__name__}: {exc}")]
            errors[f"{name} summary"] = rows[0][3]
        for fig, ours, base, goal in (tuple(r[:4]) for r in rows):
            ratio = float(ours) / float(base) if _is_num(ours) and _is_num(base) and base else None
            table.append({"benchmark": name, "figure": fig, "ours": ours, "baseline": base, "ratio": ratio,
                          "goal": goal, "met": goal_met(goal, ours, base)})
    if "geometric_us_per_estimate" in extra:
        table.append({"benchmark": "summary", "figure": "triangulation per estimate (us)",
                      "ours": extra["geometric_us_per_estimate"], "baseline": None, "ratio": None,
                      "goal": "baseline of the runtime latency", "met": None})
    wall = time.perf_counter() - t_all
    print()
    print(format_table(table))
    print()
    print("wall time: " + ", ".join(f"{k} {v:.0f} s" for k, v in seconds.items()) + f"; total {wall:.0f} s"
          + (" (goal for --quick: < 300 s)" if args.quick else ""))
    n_met = sum(1 for r in table if r["met"] is True)
    n_failed = sum(1 for r in table if r["met"] is False)
    print(f"goals met {n_met}, not met {n_failed}, for reference {sum(1 for r in table if r['met'] is None)}")
    path = write_json(Path(args.out), "bench", {
        "quick": bool(args.quick), "table": table, "results": results, "extra": extra, "seconds": seconds,
        "wall_seconds": wall, "errors": errors,
        "missing_benchmarks": [b for b in ("learning", "sim", "drivers", "collect", "reach") if b not in mods],
    })
    print(json.dumps({"written": str(path)}))
    return 1 if errors else 0


def _fmt(v: object) -> str:
    if v is None:
        return "-"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if not math.isfinite(v):
            return str(v)
        a = abs(v)
        return f"{v:.3g}" if a and (a < 0.01 or a >= 1e5) else f"{v:.2f}"
    return str(v)


def format_table(table: list[dict]) -> str:
    head = ("figure", "ours", "baseline", "ratio", "goal", "met")
    rows = [head]
    for r in table:
        met = {True: "PASS", False: "FAIL", None: "-"}[r["met"]]
        rows.append((str(r["figure"]), _fmt(r["ours"]), _fmt(r["baseline"]), _fmt(r["ratio"]), str(r["goal"]), met))
    widths = [max(len(row[i]) for row in rows) for i in range(len(head))]
    widths[4] = min(widths[4], 40)
    out = []
    for k, row in enumerate(rows):
        cells = []
        for i, (c, w) in enumerate(zip(row, widths, strict=True)):
            c = c if len(c) <= w else c[: w - 1] + "~"
            cells.append(c.rjust(w) if i in (1, 2, 3) else c.ljust(w))
        out.append("  ".join(cells).rstrip())
        if k == 0:
            out.append("  ".join("-" * w for w in widths))
    return "\n".join(out)
