"""The automated reference-point collection: the placer shows the block, the humanoid looks.

``config`` (what decides a collection), ``devices`` (what it may use), ``records`` (what it counts),
``store`` (the dataset folder and its resume), ``loop`` (placements to samples, moving through
:class:`controller.motion.GuardedMotion`). How it works: ``docs/collection.md``.
"""

from controller.collect.config import CollectConfig, CollectError
from controller.collect.devices import CollectionDevices
from controller.collect.loop import Collector, collect
from controller.collect.records import (
    COLLECTION_KIND,
    DIAGNOSTIC_COLUMNS,
    REJECTION_REASONS,
    TIME_KEYS,
    CollectCounts,
    CollectReport,
    Progress,
    Sample,
    SectionTimer,
)
from controller.collect.store import collection_scaling
from controller.motion import MotionError, MoveRefused, SteppedClock
from controller.trajectory import TrajectoryError

__all__ = [
    "COLLECTION_KIND",
    "DIAGNOSTIC_COLUMNS",
    "REJECTION_REASONS",
    "TIME_KEYS",
    "CollectConfig",
    "CollectCounts",
    "CollectError",
    "CollectReport",
    "CollectionDevices",
    "Collector",
    "MotionError",
    "MoveRefused",
    "Progress",
    "Sample",
    "SectionTimer",
    "SteppedClock",
    "TrajectoryError",
    "collect",
    "collection_scaling",
]
