"""Re-exports of the direct sampler, which lives in :mod:`tools.sampling` now."""

from drivers.description.gaze import eye_normalised as target_in_eyes  # noqa: F401
from drivers.description.gaze import look_at  # noqa: F401
from tools.sampling import *  # noqa: F403
