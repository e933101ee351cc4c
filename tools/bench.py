"""``bench``: every benchmark of the toolkit, one subcommand each, printing a table and writing JSON.

``bench all`` runs them all and prints one table; ``bench --quick`` is ``bench all --quick``.

Each benchmark is a module in ``tools.benchmarks`` exposing ``NAME``, ``HELP``,
``add_arguments(parser)`` and ``run(args) -> dict``; the dict is written to ``OUT/<NAME>.json``.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import sys
from pathlib import Path

from tools.benchmarks.results import write_json
from tools.logsetup import init_logging

BENCHMARKS = ("learning", "sim", "drivers", "collect", "reach", "peers", "data")


def _load(name: str):
    return importlib.import_module(f"tools.benchmarks.{name}")


def available() -> dict:
    mods = {}
    for name in BENCHMARKS:
        try:
            mods[name] = _load(name)
        except ModuleNotFoundError as exc:
            if exc.name and exc.name.startswith("tools.benchmarks"):
                continue
            raise
    return mods


def main(argv: list[str] | None = None) -> int:
    init_logging()
    mods = available()
    parser = argparse.ArgumentParser(prog="bench", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    for name, mod in mods.items():
        p = sub.add_parser(name, help=mod.HELP)
        p.add_argument("--out", type=Path, default=Path("out/bench"), help="folder for the JSON (default out/bench)")
        p.add_argument("--quick", action="store_true", help="a shorter run (fewer repeats)")
        mod.add_arguments(p)
    if "all" not in mods:
        p = sub.add_parser("all", help="every benchmark, one table")
        p.add_argument("--out", type=Path, default=Path("out/bench"))
        p.add_argument("--quick", action="store_true")
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv and (argv[0] in ("--quick", "--out") or argv[0].startswith("--out=")):
        argv = ["all", *argv]  # `bench --quick`: every benchmark, shortened
    args = parser.parse_args(argv)
    if args.command == "all":
        from tools.benchmarks import summary

        return summary.run_all(args, mods)
    mod = mods[args.command]
    result = mod.run(args)
    path = write_json(args.out, mod.NAME, result)
    logging.getLogger("bench").info("wrote %s", path)
    return 0


if __name__ == "__main__":
    sys.exit(main())
