"""The service thread an emulated device runs on while it is started, and its context manager.

An emulator serves its wire from one daemon thread (a pty's bytes, a bus's frames, a realtime
firmware cycle); ``close`` stops it, waiting a bounded time, and ``with device:`` starts and closes.
"""

from __future__ import annotations

import threading
from collections.abc import Callable


class ServiceThread:
    """One daemon thread running ``target`` until :meth:`stop`; ``target`` polls :attr:`stopping`."""

    def __init__(self, target: Callable[[], None], name: str) -> None:
        self._target = target
        self._name = name
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    @property
    def started(self) -> bool:
        return self._thread is not None

    @property
    def stopping(self) -> bool:
        return self._stop.is_set()

    def start(self) -> None:
        if self._thread is None:
            self._thread = threading.Thread(target=self._target, name=self._name, daemon=True)
            self._thread.start()

    def stop(self, timeout_s: float = 2.0) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=timeout_s)
            self._thread = None


class Served:
    """A device that runs between ``start()`` and ``close()``; ``with device:`` does both."""

    def start(self):
        raise NotImplementedError

    def close(self) -> None:
        raise NotImplementedError

    def __enter__(self):
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()
