"""The options every command spells the same way: ``--devices NAME|FILE`` and ``--instance-seed``.

Old spellings stay accepted as hidden aliases that store into the same option and print a one-line warning, so
scripts written against them keep working while they are moved over.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from typing import Any


class DeprecatedAlias(argparse.Action):
    """An old spelling of an option: stores into the new option's ``dest`` and warns once per use on stderr."""

    def __init__(self, option_strings: Sequence[str], dest: str, new: str = "", **kwargs: Any) -> None:
        self.new = new
        super().__init__(option_strings, dest, **kwargs)

    def __call__(self, parser: argparse.ArgumentParser, namespace: argparse.Namespace, values: Any,
                 option_string: str | None = None) -> None:
        print(f"{parser.prog}: warning: {option_string} is deprecated, use {self.new}", file=sys.stderr)
        setattr(namespace, self.dest, values)


def add_devices_argument(parser: argparse.ArgumentParser | Any, default: str | None = "sim",
                         old: Sequence[str] = ()) -> None:
    """``--devices NAME|FILE``: a built-in device profile or a profile TOML file; ``old`` spellings are hidden."""
    shown = "sim" if default is None else default
    parser.add_argument("--devices", default=default, metavar="NAME|FILE",
                        help=f"device profile: a built-in name (sim, sim-dxl, ...) or a .toml file (default {shown})")
    for spelling in old:
        parser.add_argument(spelling, dest="devices", action=DeprecatedAlias, new="--devices", help=argparse.SUPPRESS)


def add_instance_seed_argument(parser: argparse.ArgumentParser | Any, default: int | None, help: str,
                               old: Sequence[str] = ()) -> None:
    """``--instance-seed N``: which simulated robot instance; ``old`` spellings are hidden deprecated aliases."""
    parser.add_argument("--instance-seed", type=int, default=default, metavar="N", help=help)
    for spelling in old:
        parser.add_argument(spelling, dest="instance_seed", type=int, action=DeprecatedAlias, new="--instance-seed",
                            help=argparse.SUPPRESS)
