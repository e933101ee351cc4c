"""The reach's view of the arm chain: the description's ``ArmModel`` (nominal, or a robot's geometry).

Everything in the reach asks it for frames, the palm pose, the shoulder and the task Jacobian.
"""

from __future__ import annotations

from controller.reach.config import ReachError
from drivers.description.arm import ArmModel
from drivers.description.humanoid import HumanoidGeometry

__all__ = ["ArmModel", "arm_model"]


def arm_model(kinematics: ArmModel | HumanoidGeometry | None) -> ArmModel:
    """The model for ``kinematics``: itself, one of a robot's geometry, or the nominal one (None)."""
    if kinematics is None:
        return ArmModel()
    if isinstance(kinematics, ArmModel):
        return kinematics
    if isinstance(kinematics, HumanoidGeometry):
        return ArmModel(kinematics)
    raise ReachError(f"kinematics: expected an ArmModel or a HumanoidGeometry, got {type(kinematics).__name__}")

