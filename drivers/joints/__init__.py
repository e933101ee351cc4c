"""The joints interface every joint bus presents, and the base that holds its bus-independent part.

``Joints`` is the protocol (what a controller may call); ``JointsBase`` holds the reading cache and
staleness, the limit policy, speed/target resolution and waiting, so a driver keeps only its transport.
"""

from drivers.joints.base import JointsBase
from drivers.joints.protocol import JointLimitsLike, Joints, Listener

__all__ = ["JointLimitsLike", "Joints", "JointsBase", "Listener"]
