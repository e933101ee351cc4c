"""Model-based identification of the robot from reference points: the classical peer of learning.

``identify`` fits the nominal description's usual errors (joint zeros, cameras, mounting, the
placer-to-humanoid transform) by reprojection; ``Calibration`` is its file; ``IdentifiedLocaliser``
triangulates through it.
"""

from calibrationless.identify.calibration import Calibration, CalibrationFileError, calibration_from
from calibrationless.identify.fit import Identification, IdentificationError, IdentifyConfig, identify
from calibrationless.identify.localiser import IdentifiedLocaliser
from calibrationless.identify.model import DEFAULT_FREE, PARAMETER_NAMES, ModelError, select_free

__all__ = [
    "DEFAULT_FREE",
    "PARAMETER_NAMES",
    "Calibration",
    "CalibrationFileError",
    "IdentificationError",
    "Identification",
    "IdentifiedLocaliser",
    "IdentifyConfig",
    "ModelError",
    "calibration_from",
    "identify",
    "select_free",
]
