"""The ``--set key=value`` option of the commands that take ``--devices``: profile overrides.

``--set joints.head.bitrate=500000`` (repeatable) changes one field of the device profile before it is
validated; values are read as TOML (``true``, ``0.05``, ``[1, 2]``), anything else as a string.
"""

from __future__ import annotations

import argparse
from typing import Any

from drivers.profile_overrides import OverrideError, parse_assignments


def add_set_option(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--set", dest="set_overrides", action="append", default=[], metavar="KEY=VALUE",
                        help="override one profile field, e.g. --set joints.head.bitrate=500000 (repeatable)")


def profile_overrides(args: argparse.Namespace) -> dict[str, Any]:
    """The overrides ``--set`` collected (``{}`` without any); a malformed one is a usage error."""
    try:
        return parse_assignments(getattr(args, "set_overrides", None) or [])
    except OverrideError as exc:
        raise SystemExit(f"error: {exc}") from None
