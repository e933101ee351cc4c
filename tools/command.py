"""How a learning command starts and fails: logging set up, arguments parsed, and bad input (a dataset,
a model file, a value, a path) reported as one line naming the problem instead of a traceback."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable
from typing import TypeVar

from calibrationless.dataset import DatasetError
from calibrationless.modelfile import ModelFileError
from tools.logsetup import init_logging

R = TypeVar("R")
INPUT_ERRORS: tuple[type[Exception], ...] = (DatasetError, ModelFileError, ValueError, OSError)


def parse_and_run(prog: str, parser: argparse.ArgumentParser, run: Callable[[argparse.Namespace], R],
                  argv: list[str] | None = None) -> R | None:
    """``run(args)``, or None after printing ``prog: <error>`` on stderr when the input is bad."""
    init_logging()
    args = parser.parse_args(argv)
    try:
        return run(args)
    except INPUT_ERRORS as exc:
        print(f"{prog}: {exc}", file=sys.stderr)
        return None
