"""Shards as Ray tasks: a local Ray instance of N CPUs, or a running cluster by its address.

Each shard is one task of one CPU; a task whose worker process dies is rerun by Ray (``max_retries``), and a small
actor counts every attempt, so the run can tell which shards were rerun. Imported only when Ray is installed.
"""

from __future__ import annotations

import logging
import os
from collections.abc import Collection, Iterator, Sequence

import ray
from ray.exceptions import RayError, RayTaskError

from tools.sampling import SamplerError
from tools.sharding.plan import Shard
from tools.sharding.render import ShardPart, render_shard

log = logging.getLogger(__name__)

OBJECT_STORE_BYTES = 128 * 2**20  # parts are a few MB at most: a small store keeps the local instance light


@ray.remote(num_cpus=0)
class AttemptLog:
    """How many times each shard was started (a task rerun after its worker died starts again)."""

    def __init__(self) -> None:
        self._attempts: dict[int, int] = {}

    def begin(self, shard: int) -> int:
        self._attempts[shard] = self._attempts.get(shard, 0) + 1
        return self._attempts[shard]

    def attempts(self) -> dict[int, int]:
        return dict(self._attempts)


def _render_task(shard: Shard, job: str, attempts, kill: bool) -> ShardPart:
    attempt = ray.get(attempts.begin.remote(shard.index))
    return render_shard(shard, job, attempt=attempt, kill=kill and attempt == 1)


class RayExecutor:
    """Shards on Ray; ``workers``: start a local instance of that many CPUs, else join ``address``."""

    def __init__(self, workers: int | None, address: str | None = None, retries: int = 3) -> None:
        os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")  # no usage report sent home
        self._started = not ray.is_initialized()
        if self._started:
            if address:
                ray.init(address=address, log_to_driver=False, logging_level=logging.ERROR)
            else:
                ray.init(num_cpus=int(workers or 1), include_dashboard=False, log_to_driver=False,
                         object_store_memory=OBJECT_STORE_BYTES, logging_level=logging.ERROR)
        cpus = int(ray.cluster_resources().get("CPU", 0))
        where = f"Ray cluster at {address}" if address else "a local Ray instance"
        self.description = f"Ray tasks on {where} ({cpus} CPUs, {retries} retries a shard)"
        self._task = ray.remote(num_cpus=1, max_retries=int(retries))(_render_task)
        self.attempts: dict[int, int] = {}

    def run(self, shards: Sequence[Shard], job: str, kill_first_attempt: Collection[int] = ()) -> Iterator[ShardPart]:
        kill = set(kill_first_attempt)
        log_actor = AttemptLog.remote()
        pending = {self._task.remote(s, job, log_actor, s.index in kill): s for s in shards}
        try:
            while pending:
                done, _ = ray.wait(list(pending), num_returns=1)
                for ref in done:
                    shard = pending.pop(ref)
                    try:
                        part = ray.get(ref)
                    except RayTaskError as exc:  # the shard itself failed: its own message
                        raise SamplerError(f"{shard.name} (instance {shard.instance_seed}): {exc.cause}") from None
                    except RayError as exc:
                        raise SamplerError(f"{shard.name} (instance {shard.instance_seed}): "
                                           f"{type(exc).__name__}: {str(exc).splitlines()[0]}") from None
                    yield part
        finally:
            for ref in pending:
                ray.cancel(ref, force=True)
            self.attempts = ray.get(log_actor.attempts.remote())
            ray.kill(log_actor)

    def close(self) -> None:
        if self._started and ray.is_initialized():
            ray.shutdown()
