"""Where shards run: in this process one after another, or as Ray tasks (a local instance or a cluster).

Both hand back each shard's rendered part as it completes; which one to use follows from ``--workers`` and
``--ray-address`` and from whether Ray (the ``ray`` extra) is installed.
"""

from __future__ import annotations

import importlib.util
import logging
from collections.abc import Collection, Iterator, Sequence
from typing import Protocol

from tools.sampling import SamplerError
from tools.sharding.plan import Shard
from tools.sharding.render import ShardPart, render_shard

log = logging.getLogger(__name__)

RAY_EXTRA = "pip install 'calibrationless[ray]'"


class ShardExecutor(Protocol):
    description: str

    def run(self, shards: Sequence[Shard], job: str, kill_first_attempt: Collection[int] = ()) -> Iterator[ShardPart]:
        """Render ``shards``, yielding each part once as it completes (in any order)."""
        ...

    def close(self) -> None: ...


def ray_installed() -> bool:
    return importlib.util.find_spec("ray") is not None


class SerialExecutor:
    """Every shard in this process, in shard order."""

    def __init__(self, reason: str = "") -> None:
        self.description = "serial, in this process" + (f" ({reason})" if reason else "")

    def run(self, shards: Sequence[Shard], job: str, kill_first_attempt: Collection[int] = ()) -> Iterator[ShardPart]:
        if kill_first_attempt:
            raise SamplerError("killing a shard's worker needs Ray workers (--workers 2 or more, or --ray-address): "
                               "in a serial run it would end this command")
        for shard in shards:
            yield render_shard(shard, job)

    def close(self) -> None:
        pass


def make_executor(workers: int, ray_address: str | None = None, retries: int = 3) -> ShardExecutor:
    """The executor for ``--workers`` / ``--ray-address``: Ray when asked for and installed, else serial.

    Raises SamplerError (one line naming the ``ray`` extra) when Ray is asked for but not installed.
    """
    if workers < 1:
        raise SamplerError(f"workers must be >= 1 (got {workers})")
    if retries < 0:
        raise SamplerError(f"shard retries must be >= 0 (got {retries})")
    if ray_address is None and workers == 1:
        reason = "--workers 1" if ray_installed() else "Ray is not installed (the 'ray' extra)"
        return SerialExecutor(reason)
    if not ray_installed():
        asked = f"--ray-address {ray_address}" if ray_address else f"--workers {workers}"
        raise SamplerError(f"{asked} needs Ray, which is not installed (the 'ray' extra: {RAY_EXTRA})")
    from tools.sharding.ray_executor import RayExecutor

    return RayExecutor(workers=None if ray_address else workers, address=ray_address, retries=retries)
