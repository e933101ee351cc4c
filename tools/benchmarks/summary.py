"""``bench all``: run every benchmark subcommand and print one table of figure, value, baseline, goal."""

from __future__ import annotations

import argparse
import json


def run_all(args: argparse.Namespace, mods: dict) -> int:
    from tools.bench import write_json

    results = {}
    for name, mod in mods.items():
        parser = argparse.ArgumentParser()
        mod.add_arguments(parser)
        sub_args = parser.parse_args([])
        sub_args.out = args.out
        sub_args.quick = args.quick
        results[name] = mod.run(sub_args)
        write_json(args.out, mod.NAME, results[name])
    rows = []
    for name, mod in mods.items():
        rows.extend(getattr(mod, "summary_rows", lambda r: [])(results[name]))
    print(f"{'figure':48s} {'ours':>12s} {'baseline':>12s} {'ratio':>8s}  goal")
    for fig, ours, base, goal in rows:
        numeric = isinstance(ours, (int, float)) and isinstance(base, (int, float)) and base
        ratio = f"{ours / base:8.2f}" if numeric else "       -"
        print(f"{fig:48s} {_fmt(ours)} {_fmt(base)} {ratio}  {goal}")
    write_json(args.out, "bench", {"results": results, "table": rows})
    print(json.dumps({"written": str(args.out / "bench.json")}))
    return 0


def _fmt(v) -> str:
    return f"{v:12.3f}" if isinstance(v, (int, float)) else f"{str(v):>12s}"
