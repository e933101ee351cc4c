"""The errors of the robot description: unknown joint names, angles outside limits, unreachable points."""

from __future__ import annotations


class KinematicsError(ValueError):
    """Base of the errors of this module (bad joint names, angles outside limits)."""


class UnknownJointError(KinematicsError):
    pass


class JointLimitError(KinematicsError):
    pass


class UnreachableError(KinematicsError):
    """No joint solution within the limits places the block there."""
