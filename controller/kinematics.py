"""Re-exports of the batched kinematics and collision geometry, which live in :mod:`drivers.description` now."""

from drivers.description import *  # noqa: F403
