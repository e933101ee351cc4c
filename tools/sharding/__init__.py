"""Datasets across many simulated robots, rendered in shards (instance x seed) in this process or on Ray.

``plan`` (the shards and their seeds), ``render`` (one shard, in whichever process runs it), ``executors``
(serial, or Ray through ``ray_executor`` when the ``ray`` extra is installed), ``job`` (run, keep, merge).
"""

from __future__ import annotations

from tools.sharding.executors import SerialExecutor, ShardExecutor, make_executor, ray_installed
from tools.sharding.job import INSTANCE_COLUMN, INSTANCES_DIR, SHARD_COLUMN, ShardedReport, instance_file, run_sharded
from tools.sharding.plan import Shard, draw_instance_seeds, parse_seed_spec, plan_shards, shard_seed
from tools.sharding.render import ShardPart, render_shard

__all__ = [
    "INSTANCES_DIR",
    "INSTANCE_COLUMN",
    "SHARD_COLUMN",
    "SerialExecutor",
    "Shard",
    "ShardExecutor",
    "ShardPart",
    "ShardedReport",
    "draw_instance_seeds",
    "instance_file",
    "make_executor",
    "parse_seed_spec",
    "plan_shards",
    "ray_installed",
    "render_shard",
    "run_sharded",
    "shard_seed",
]
