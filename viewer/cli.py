"""The ``--viewer`` / ``--rrd FILE`` options every tool shares, and the logger they open.

``add_viewer_arguments(parser)`` adds both; ``open_viewer(args, ...)`` returns a
:class:`viewer.rerun_logger.RerunLogger` (or ``None`` when neither was given). Any tool that drives
the robots (collection, reaching, camera calibration) passes the logger to the controller as its
observer.
"""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np


def add_viewer_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--viewer", action="store_true", help="show the run live in a rerun viewer (spawned)")
    parser.add_argument("--rrd", type=Path, default=None, metavar="FILE",
                        help="record the run for the rerun viewer to FILE (.rrd; open it with `rerun FILE`)")


def check_viewer_arguments(args: argparse.Namespace) -> None:
    """Refuse an unusable --rrd or a missing SDK before any device is opened (ValueError, one line)."""
    if not (getattr(args, "viewer", False) or getattr(args, "rrd", None) is not None):
        return
    from viewer.rerun_logger import _rr

    _rr()
    if getattr(args, "viewer", False) and sys.platform.startswith("linux") and not (
            os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        raise ValueError("--viewer needs a display (none here: DISPLAY and WAYLAND_DISPLAY are unset); record with "
                         "--rrd FILE and open it elsewhere with `rerun FILE`")
    rrd = getattr(args, "rrd", None)
    if rrd is not None:
        if rrd.exists() and rrd.is_dir():
            raise ValueError(f"--rrd {rrd}: is a folder, expected a file name")
        if not rrd.parent.exists():
            raise ValueError(f"--rrd {rrd}: folder {rrd.parent} does not exist")


def open_viewer(args: argparse.Namespace, application: str, model: Any = None,
                sim_truth: Callable[[], np.ndarray] | None = None) -> Any | None:
    from viewer.rerun_logger import RerunLogger

    if getattr(args, "rrd", None) is not None:
        logger = RerunLogger.recording(args.rrd, application=application, model=model, sim_truth=sim_truth)
        if getattr(args, "viewer", False):
            logger.rec.spawn()  # also show it live
        return logger
    if getattr(args, "viewer", False):
        return RerunLogger.spawned(application=application, model=model, sim_truth=sim_truth)
    return None
