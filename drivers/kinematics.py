"""Re-exports of the nominal robot description, which lives in :mod:`drivers.description` now."""

from drivers.description import *  # noqa: F403
