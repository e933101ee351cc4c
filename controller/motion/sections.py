"""Where a guarded motion's time goes: a section timer callers may plug in ("moving", "bus", ...).

The default does nothing; the collection passes its own per-section wall and clock timer.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from contextlib import AbstractContextManager, contextmanager

Sections = Callable[[str], AbstractContextManager[None]]


@contextmanager
def untimed(_key: str) -> Iterator[None]:
    yield
