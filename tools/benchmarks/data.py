"""``bench data``: how few reference points a robot needs: active placement, pretraining, Ray shards.

Each section is a module ``tools.benchmarks.data_<section>`` exposing ``add_arguments(parser)``,
``run(args) -> dict`` and ``summary_rows(result) -> list``; ``--sections`` picks which run.
"""

from __future__ import annotations

import argparse
import importlib
import logging
from types import ModuleType

NAME = "data"
HELP = "reference points needed: active vs coverage placement, pretrained transfer, sim to real, Ray shards"
SECTIONS = ("active", "transfer", "real", "ray")

log = logging.getLogger(__name__)


def _sections() -> dict[str, ModuleType]:
    mods = {}
    for name in SECTIONS:
        try:
            mods[name] = importlib.import_module(f"tools.benchmarks.data_{name}")
        except ModuleNotFoundError as exc:
            if exc.name != f"tools.benchmarks.data_{name}":
                raise
    return mods


def add_arguments(parser: argparse.ArgumentParser) -> None:
    mods = _sections()
    parser.add_argument("--sections", default=",".join(mods),
                        help=f"comma-separated sections to run (default all built: {', '.join(mods)})")
    for mod in mods.values():
        mod.add_arguments(parser)


def run(args: argparse.Namespace) -> dict:
    mods = _sections()
    wanted = [s.strip() for s in str(args.sections).split(",") if s.strip()]
    unknown = [s for s in wanted if s not in SECTIONS]
    if unknown:
        raise SystemExit(f"bench data: unknown section(s) {unknown}; choose from {', '.join(SECTIONS)}")
    result: dict = {"sections": wanted}
    for name in wanted:
        if name not in mods:
            log.warning("bench data: section %r is not built in this tree", name)
            result[name] = {"not_built": True}
            continue
        log.info("bench data: section %s", name)
        result[name] = mods[name].run(args)
    return result


def summary_rows(result: dict) -> list[tuple[str, object, object, str]]:
    rows: list[tuple[str, object, object, str]] = []
    for name, mod in _sections().items():
        if isinstance(result.get(name), dict) and not result[name].get("not_built"):
            rows.extend(mod.summary_rows(result[name]))
    return rows
